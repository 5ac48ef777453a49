//! What an update reports: per-phase times and the minibatch means of losses, KL and gradients.

use serde::{Deserialize, Serialize};

/// Seconds spent in each phase of an update.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateTiming {
    /// Gathering and normalizing minibatches, building input tensors.
    pub gather_s: f64,
    /// Forward pass and loss.
    pub forward_s: f64,
    /// `loss.backward()`.
    pub backward_s: f64,
    /// KL, grad-norm clip and Adam.
    pub optimizer_s: f64,
    /// Whole update.
    pub total_s: f64,
}

/// Means over the minibatches of one update.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Value loss.
    pub value_loss: f64,
    /// Surrogate loss.
    pub surrogate_loss: f64,
    /// Entropy.
    pub entropy: f64,
    /// KL (0 with the fixed schedule).
    pub kl: f64,
    /// KL of every minibatch, in order (empty with the fixed schedule).
    pub kls: Vec<f64>,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Mean pairwise cosine between the policy gradients (actor and std) of the first
    /// epoch's minibatches (module doc); NaN during the value warm-up or with one
    /// minibatch.
    pub grad_cosine: f64,
    /// Learning rate after the update.
    pub learning_rate: f64,
    /// Mean importance weight `π_prox / π_behav` after truncation (1 with
    /// `proximal_policy = "behaviour"` or on data of the current policy).
    pub proximal_weight: f64,
    /// Phase times.
    pub timing: UpdateTiming,
}

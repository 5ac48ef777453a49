//! Decoupled PPO's proximal policy over a storage and its truncated importance weights.

use super::{Ppo, PpoError};
use crate::storage::{Minibatch, RolloutStorage};

/// Truncation of the decoupled update's importance weights `π_prox / π_behav` (as
/// V-trace's ρ̄, but at 2: a lag of one or two versions rarely reaches it; the bound
/// keeps a rare tail sample from dominating a minibatch).
pub const PROXIMAL_WEIGHT_MAX: f32 = 2.0;

/// The proximal policy's log-probs, means and stds over a whole storage, and the
/// truncated importance weights of its samples.
pub(super) struct Proximal {
    log_probs: Vec<f32>,
    mu: Vec<f32>,
    sigma: Vec<f32>,
    pub(super) weights: Vec<f32>,
}

impl Proximal {
    /// Replace a gathered minibatch's behaviour log-probs / μ / σ by the proximal
    /// policy's and weight its advantages.
    pub(super) fn apply(&self, idx: &[usize], mb: &mut Minibatch, a: usize) {
        for (k, &i) in idx.iter().enumerate() {
            mb.old_log_probs[k] = self.log_probs[i];
            mb.advantages[k] *= self.weights[i];
            mb.old_mu[k * a..(k + 1) * a].copy_from_slice(&self.mu[i * a..(i + 1) * a]);
            mb.old_sigma[k * a..(k + 1) * a].copy_from_slice(&self.sigma);
        }
    }
}

impl Ppo {
    /// The current policy's log-probs and means of every sample of `storage`, and the
    /// truncated weights `π_prox / π_behav` against its stored behaviour log-probs.
    pub(super) fn proximal(&self, storage: &RolloutStorage) -> Result<Proximal, PpoError> {
        let mu = self.action_means(&storage.obs)?;
        let log_probs = self.log_probs(&mu, &storage.actions)?;
        let weights = log_probs
            .iter()
            .zip(&storage.log_probs)
            .map(|(p, b)| (p - b).exp().min(PROXIMAL_WEIGHT_MAX))
            .collect();
        Ok(Proximal {
            log_probs,
            mu,
            sigma: self.model.std_vec()?,
            weights,
        })
    }
}

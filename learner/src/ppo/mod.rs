//! The PPO update (rsl_rl `algorithms/ppo.py`), with the paper's and rsl_rl's numbers.
//!
//! Per update: one shuffled permutation into 4 minibatches, 5 epochs over them. Per
//! minibatch, with `r = exp(log π(a|s) − log π_old(a|s))`:
//! - surrogate `max(−A·r, −A·clip(r, 1±0.2))`, mean;
//! - value loss `max((V − R)², (V_old + clip(V − V_old, ±0.2) − R)²)`, mean, coef 1.0;
//! - entropy bonus coef 0.01;
//! - adaptive learning rate on `KL(π_old ‖ π)` of this minibatch before the step
//!   (desired 0.01): KL > 0.02 → lr / 1.5 (floor 1e-5); 0 < KL < 0.005 → lr · 1.5 (cap
//!   1e-2);
//! - global gradient-norm clip 1.0, then Adam.
//!
//! Lagged data (the distributed learner's chunks come from policies up to
//! `max_policy_lag` versions old): with `proximal_policy = "current"` the update is
//! decoupled PPO (Hilton et al., "Batch size-invariance for policy optimization", 2022):
//! the ratio is taken to the policy the update starts at (the *proximal* policy), not to
//! the behaviour policy, and each sample's advantage is weighted by
//! `π_prox(a|s) / π_behav(a|s)` (truncated at [`PROXIMAL_WEIGHT_MAX`]), so the clip and
//! the KL-adaptive rate bound this update's own step and nothing pulls the policy back
//! towards the older ones. With data from the current policy the two are the same
//! update.
//!
//! Diagnostic: the mean pairwise cosine between the policy gradients (actor and std) of
//! the first epoch's minibatches, [`UpdateStats::grad_cosine`]. Disjoint minibatches of
//! one batch agree (≈ 1) when the batch has a direction to climb and not at all (≈ 0)
//! when the step is sampling noise — which Adam, normalizing every parameter's step,
//! still takes at full size. Minibatch j's gradient is taken after the steps on
//! 1…j−1, so at a large rate successive steps that partly undo each other read
//! negative; it is the batch's signal-to-noise only at small rates.
//!
//! Actor and critic share one loss and one backward pass; on the CPU in f32 the two
//! networks' passes run side by side outside candle's graph (`fused`, with
//! [`crate::fused_mlp`]), with the same products and results. Optional running
//! observation normalization ([`crate::normalizer`]) is frozen during the update and
//! updated from the batch afterwards. Everything random comes from one seeded ChaCha
//! RNG, so the same seed gives bit-identical results.

mod config;
mod error;
mod fused;
mod grad_cosine;
mod kl;
mod learner;
mod loss;
mod proximal;
mod stats;
mod synthetic;
mod update;

pub use config::{NetworkPass, PpoConfig, ProximalPolicy, Schedule};
pub use error::PpoError;
pub use grad_cosine::mean_pairwise_cosine;
pub use kl::{adapt_learning_rate, kl_mean};
pub use learner::{ActOutput, Ppo};
pub use loss::{ppo_loss, ppo_loss_at, Loss, LossInputs};
pub use proximal::PROXIMAL_WEIGHT_MAX;
pub use stats::{UpdateStats, UpdateTiming};
pub use synthetic::SyntheticRollout;

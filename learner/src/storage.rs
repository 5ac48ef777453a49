//! Rollout storage (rsl_rl `storage/rollout_storage.py`): T steps × N envs in flat f32
//! buffers, GAE, and the shuffled minibatch iterator.
//!
//! Index of (step t, env e) is `t·N + e`. Per sample: raw observation (`obs_dim`),
//! action, its log-prob, the value estimate, the policy's mean and std (for the KL of
//! the adaptive learning rate), reward, `terminated` (a real end: no bootstrap) and
//! `truncated` (a time-out), and for time-outs the observation of the state the episode
//! was cut in (`timeout_obs`), whose value bootstraps the cut return.
//!
//! GAE (γ 0.99, λ 0.95), rsl_rl's convention:
//! - a time-out's reward becomes `r + γ·V(s_timeout)` (rsl_rl `rewards += gamma * values
//!   * time_outs`, here with the value of the actual last state);
//! - both time-outs and terminations end the episode (`done`), so nothing flows across
//!   the reset: `δ_t = r_t + γ(1−done_t)V_{t+1} − V_t`, `A_t = δ_t + γλ(1−done_t)A_{t+1}`;
//! - `returns = advantages + values`; advantages then normalized over the whole batch
//!   (mean 0, unbiased std 1, as `torch.std`).
//!
//! Minibatches: one random permutation of the T·N samples per update (rsl_rl), split into
//! `num_mini_batches` equal parts reused by every epoch, drawn from the caller's seeded RNG.

use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

/// Storage misuse.
#[derive(Debug, Error, PartialEq)]
pub enum StorageError {
    /// A step slice has the wrong length.
    #[error("step field `{field}` has length {got}, expected {expected}")]
    Length {
        /// Field.
        field: &'static str,
        /// Given.
        got: usize,
        /// Needed.
        expected: usize,
    },
    /// More steps than capacity.
    #[error("storage is full ({0} steps)")]
    Full(usize),
    /// Returns requested before the storage is full.
    #[error("storage holds {got} of {expected} steps")]
    NotFull {
        /// Steps stored.
        got: usize,
        /// Capacity.
        expected: usize,
    },
}

/// One environment step for all N envs (every slice is per-env, env-major).
#[derive(Debug, Clone, Copy)]
pub struct Transition<'a> {
    /// Observations `[N, obs_dim]` (raw, before normalization).
    pub obs: &'a [f32],
    /// Actions `[N, A]` (as sampled, before any clipping by the env).
    pub actions: &'a [f32],
    /// Σ log-prob of the actions `[N]`.
    pub log_probs: &'a [f32],
    /// V(obs) `[N]`.
    pub values: &'a [f32],
    /// Policy mean `[N, A]`.
    pub mu: &'a [f32],
    /// Policy std `[N, A]`.
    pub sigma: &'a [f32],
    /// Rewards `[N]`.
    pub rewards: &'a [f32],
    /// Episode ended by failure `[N]`.
    pub terminated: &'a [bool],
    /// Episode cut by the time limit `[N]`.
    pub truncated: &'a [bool],
    /// Observation of the state a time-out happened in `[N, obs_dim]` (read only where
    /// `truncated`).
    pub timeout_obs: &'a [f32],
}

/// T × N rollout buffers.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutStorage {
    /// Steps per env (T).
    pub num_steps: usize,
    /// Envs (N).
    pub num_envs: usize,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub num_actions: usize,
    /// Steps stored so far.
    pub step: usize,
    /// `[T·N, obs_dim]`.
    pub obs: Vec<f32>,
    /// `[T·N, A]`.
    pub actions: Vec<f32>,
    /// `[T·N]`.
    pub log_probs: Vec<f32>,
    /// `[T·N]`.
    pub values: Vec<f32>,
    /// `[T·N, A]`.
    pub mu: Vec<f32>,
    /// `[T·N, A]`.
    pub sigma: Vec<f32>,
    /// `[T·N]`.
    pub rewards: Vec<f32>,
    /// `[T·N]`.
    pub terminated: Vec<bool>,
    /// `[T·N]`.
    pub truncated: Vec<bool>,
    /// `[T·N, obs_dim]`, meaningful where `truncated`.
    pub timeout_obs: Vec<f32>,
    /// `[T·N]` (after [`Self::compute_returns`]).
    pub advantages: Vec<f32>,
    /// `[T·N]` (after [`Self::compute_returns`]).
    pub returns: Vec<f32>,
}

/// A gathered minibatch (contiguous copies).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Minibatch {
    /// Samples.
    pub len: usize,
    /// `[M, obs_dim]` raw observations.
    pub obs: Vec<f32>,
    /// `[M, A]`.
    pub actions: Vec<f32>,
    /// `[M]` old log-probs.
    pub old_log_probs: Vec<f32>,
    /// `[M]` old values (target values of the value clipping).
    pub values: Vec<f32>,
    /// `[M]`.
    pub returns: Vec<f32>,
    /// `[M]` (normalized).
    pub advantages: Vec<f32>,
    /// `[M, A]` old means.
    pub old_mu: Vec<f32>,
    /// `[M, A]` old stds.
    pub old_sigma: Vec<f32>,
}

impl RolloutStorage {
    /// Zeroed storage.
    pub fn new(num_steps: usize, num_envs: usize, obs_dim: usize, num_actions: usize) -> Self {
        let n = num_steps * num_envs;
        Self {
            num_steps,
            num_envs,
            obs_dim,
            num_actions,
            step: 0,
            obs: vec![0.0; n * obs_dim],
            actions: vec![0.0; n * num_actions],
            log_probs: vec![0.0; n],
            values: vec![0.0; n],
            mu: vec![0.0; n * num_actions],
            sigma: vec![0.0; n * num_actions],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            timeout_obs: vec![0.0; n * obs_dim],
            advantages: vec![0.0; n],
            returns: vec![0.0; n],
        }
    }

    /// Total samples T·N.
    pub fn batch_size(&self) -> usize {
        self.num_steps * self.num_envs
    }

    /// Start a new rollout (buffers are overwritten).
    pub fn clear(&mut self) {
        self.step = 0;
    }

    /// Append one step of all envs.
    pub fn add(&mut self, tr: &Transition<'_>) -> Result<(), StorageError> {
        if self.step >= self.num_steps {
            return Err(StorageError::Full(self.num_steps));
        }
        let (n, d, a) = (self.num_envs, self.obs_dim, self.num_actions);
        let check = |field, got: usize, expected| {
            if got == expected {
                Ok(())
            } else {
                Err(StorageError::Length {
                    field,
                    got,
                    expected,
                })
            }
        };
        check("obs", tr.obs.len(), n * d)?;
        check("actions", tr.actions.len(), n * a)?;
        check("log_probs", tr.log_probs.len(), n)?;
        check("values", tr.values.len(), n)?;
        check("mu", tr.mu.len(), n * a)?;
        check("sigma", tr.sigma.len(), n * a)?;
        check("rewards", tr.rewards.len(), n)?;
        check("terminated", tr.terminated.len(), n)?;
        check("truncated", tr.truncated.len(), n)?;
        check("timeout_obs", tr.timeout_obs.len(), n * d)?;
        let t = self.step;
        self.obs[t * n * d..(t + 1) * n * d].copy_from_slice(tr.obs);
        self.timeout_obs[t * n * d..(t + 1) * n * d].copy_from_slice(tr.timeout_obs);
        self.actions[t * n * a..(t + 1) * n * a].copy_from_slice(tr.actions);
        self.mu[t * n * a..(t + 1) * n * a].copy_from_slice(tr.mu);
        self.sigma[t * n * a..(t + 1) * n * a].copy_from_slice(tr.sigma);
        self.log_probs[t * n..(t + 1) * n].copy_from_slice(tr.log_probs);
        self.values[t * n..(t + 1) * n].copy_from_slice(tr.values);
        self.rewards[t * n..(t + 1) * n].copy_from_slice(tr.rewards);
        self.terminated[t * n..(t + 1) * n].copy_from_slice(tr.terminated);
        self.truncated[t * n..(t + 1) * n].copy_from_slice(tr.truncated);
        self.step += 1;
        Ok(())
    }

    /// Indices `t·N + e` of the time-out samples that need `V(s_timeout)` (truncated and
    /// not terminated).
    pub fn timeout_indices(&self) -> Vec<usize> {
        (0..self.batch_size())
            .filter(|&i| self.truncated[i] && !self.terminated[i])
            .collect()
    }

    /// GAE and returns (module doc). `last_values` `[N]` = V of the observation after
    /// the last step; `timeout_values[k]` = V(timeout_obs) of `timeout_indices()[k]`.
    /// Advantages are left unnormalized; see [`Self::normalize_advantages`].
    pub fn compute_returns(
        &mut self,
        last_values: &[f32],
        timeout_values: &[f32],
        gamma: f32,
        lam: f32,
    ) -> Result<(), StorageError> {
        if self.step != self.num_steps {
            return Err(StorageError::NotFull {
                got: self.step,
                expected: self.num_steps,
            });
        }
        let n = self.num_envs;
        if last_values.len() != n {
            return Err(StorageError::Length {
                field: "last_values",
                got: last_values.len(),
                expected: n,
            });
        }
        let idx = self.timeout_indices();
        if timeout_values.len() != idx.len() {
            return Err(StorageError::Length {
                field: "timeout_values",
                got: timeout_values.len(),
                expected: idx.len(),
            });
        }
        let mut rewards = self.rewards.clone();
        for (&i, &v) in idx.iter().zip(timeout_values) {
            rewards[i] += gamma * v;
        }
        let mut adv = vec![0.0f32; n];
        for t in (0..self.num_steps).rev() {
            for e in 0..n {
                let i = t * n + e;
                let next_value = if t + 1 == self.num_steps {
                    last_values[e]
                } else {
                    self.values[i + n]
                };
                let not_done = if self.terminated[i] || self.truncated[i] {
                    0.0
                } else {
                    1.0
                };
                let delta = rewards[i] + not_done * gamma * next_value - self.values[i];
                adv[e] = delta + not_done * gamma * lam * adv[e];
                self.advantages[i] = adv[e];
                self.returns[i] = adv[e] + self.values[i];
            }
        }
        Ok(())
    }

    /// Normalize advantages over the whole batch: `(A − mean)/(std + 1e-8)`, unbiased std.
    pub fn normalize_advantages(&mut self) {
        let n = self.advantages.len();
        if n < 2 {
            return;
        }
        let mean = self.advantages.iter().map(|a| *a as f64).sum::<f64>() / n as f64;
        let var = self
            .advantages
            .iter()
            .map(|a| (*a as f64 - mean).powi(2))
            .sum::<f64>()
            / (n - 1) as f64;
        let std = var.sqrt() + 1e-8;
        for a in &mut self.advantages {
            *a = ((*a as f64 - mean) / std) as f32;
        }
    }

    /// One shuffled permutation split into `num_mini_batches` index sets of equal size
    /// (`batch / num_mini_batches`; a remainder is dropped, as rsl_rl).
    pub fn minibatch_indices(
        &self,
        num_mini_batches: usize,
        rng: &mut ChaCha8Rng,
    ) -> Vec<Vec<usize>> {
        let m = self.batch_size() / num_mini_batches.max(1);
        let mut perm: Vec<usize> = (0..self.batch_size()).collect();
        perm.shuffle(rng);
        perm.chunks_exact(m.max(1))
            .take(num_mini_batches)
            .map(|c| c.to_vec())
            .collect()
    }

    /// Copy the samples `idx` into `mb` (buffers reused).
    pub fn gather(&self, idx: &[usize], mb: &mut Minibatch) {
        let (d, a) = (self.obs_dim, self.num_actions);
        mb.len = idx.len();
        let rows = |src: &[f32], w: usize, dst: &mut Vec<f32>| {
            dst.clear();
            dst.reserve(idx.len() * w);
            for &i in idx {
                dst.extend_from_slice(&src[i * w..(i + 1) * w]);
            }
        };
        rows(&self.obs, d, &mut mb.obs);
        rows(&self.actions, a, &mut mb.actions);
        rows(&self.mu, a, &mut mb.old_mu);
        rows(&self.sigma, a, &mut mb.old_sigma);
        rows(&self.log_probs, 1, &mut mb.old_log_probs);
        rows(&self.values, 1, &mut mb.values);
        rows(&self.returns, 1, &mut mb.returns);
        rows(&self.advantages, 1, &mut mb.advantages);
    }
}

//! A synthetic rollout for benchmarks and tests: random observations, rewards and episode
//! ends from a seeded RNG, actions, log-probabilities and values from the policy, returns
//! from [`Ppo::compute_returns`]. What the update then costs and computes depends only on
//! the shapes and the seed, not on a simulator.

use super::{Ppo, PpoError};
use crate::storage::{RolloutStorage, Transition};
use rand::Rng;
use std::ops::Range;

/// Shape and value ranges of a synthetic rollout.
#[derive(Debug, Clone)]
pub struct SyntheticRollout {
    /// Steps per env.
    pub steps: usize,
    /// Envs per step.
    pub envs: usize,
    /// Width of one observation row (the critic's, for an asymmetric actor-critic).
    pub obs_dim: usize,
    /// Every observation entry is drawn uniformly from here.
    pub obs: Range<f32>,
    /// Every reward is drawn uniformly from here.
    pub reward: Range<f32>,
    /// Probability that an env's episode ends (terminated) at a step.
    pub p_terminated: f64,
    /// Probability of a time-out, drawn after the terminations; `None` draws nothing
    /// (no time-outs, and the RNG stream has no draws for them).
    pub p_truncated: Option<f64>,
}

impl SyntheticRollout {
    /// Fill a [`RolloutStorage`] step by step. Per step the RNG draws, in this order, the
    /// observations, the rewards, the terminations and (if asked) the time-outs; the
    /// policy's own sampling uses `ppo`'s RNG. Returns are computed with the last step's
    /// observations as the bootstrap.
    pub fn collect(&self, ppo: &mut Ppo, rng: &mut impl Rng) -> Result<RolloutStorage, PpoError> {
        let (steps, envs) = (self.steps, self.envs);
        let num_actions = ppo.model.num_actions;
        let mut st = RolloutStorage::new(steps, envs, self.obs_dim, num_actions);
        let mut obs = vec![0.0f32; envs * self.obs_dim];
        let mut rewards = vec![0.0f32; envs];
        let mut terminated = vec![false; envs];
        let mut truncated = vec![false; envs];
        for _ in 0..steps {
            obs.iter_mut()
                .for_each(|o| *o = rng.random_range(self.obs.clone()));
            rewards
                .iter_mut()
                .for_each(|r| *r = rng.random_range(self.reward.clone()));
            terminated
                .iter_mut()
                .for_each(|d| *d = rng.random_bool(self.p_terminated));
            if let Some(p) = self.p_truncated {
                truncated.iter_mut().for_each(|t| *t = rng.random_bool(p));
            }
            let out = ppo.act(&obs)?;
            st.add(&Transition {
                obs: &obs,
                actions: &out.actions,
                log_probs: &out.log_probs,
                values: &out.values,
                mu: &out.mu,
                sigma: &out.sigma,
                rewards: &rewards,
                terminated: &terminated,
                truncated: &truncated,
                timeout_obs: &obs,
            })?;
        }
        ppo.compute_returns(&mut st, &obs)?;
        Ok(st)
    }
}

//! One iteration's rollout and the learning step on it: the critic's values, GAE with
//! time-out bootstrapping, the PPO update, and the iteration's metrics.
//!
//! A [`Batch`] is a time-major T × N rollout (flat index `t·N + n`) in the layout of
//! [`actor::rollout::Chunk`] — the in-process source collects straight into it, the zenoh
//! source concatenates whole chunks along N — plus the behaviour σ of every row (chunks of
//! one batch may come from different policy versions).

use super::{RunnerError, TrainConfig};
use crate::metrics::IterationMetrics;
use crate::ppo::{Ppo, UpdateStats};
use crate::storage::{RolloutStorage, Transition};
use actor::env::EpisodeInfo;
use actor::reward::MAX_TERMS;
use actor::rollout::Chunk;
use deploy::action::NUM_ACTIONS;
use std::collections::BTreeMap;
use std::time::Instant;

/// One iteration's rollout.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// Observations, actions, behaviour log-probs and means μ, rewards, flags, time-out
    /// and bootstrap observations, finished episodes and reward-term sums; `chunk.sigma`
    /// is the σ reported as the iteration's `action_std`.
    pub chunk: Chunk,
    /// Behaviour σ of every row, `[T·N·A]`.
    pub sigma: Vec<f32>,
}

impl Batch {
    /// Samples (T·N).
    pub fn samples(&self) -> usize {
        self.chunk.num_steps * self.chunk.num_envs
    }
}

/// Values, returns and the PPO update on `batch` (`storage` is reused when its shape fits).
pub fn learn(
    ppo: &mut Ppo,
    storage: &mut Option<RolloutStorage>,
    batch: &Batch,
) -> Result<UpdateStats, RunnerError> {
    let c = &batch.chunk;
    let (t_steps, n, d, a) = (c.num_steps, c.num_envs, c.obs_dim, NUM_ACTIONS);
    // Values of every observation with the learner's critic.
    let values = ppo.values(&c.obs)?;
    let fits = storage
        .as_ref()
        .is_some_and(|s| (s.num_steps, s.num_envs, s.obs_dim, s.num_actions) == (t_steps, n, d, a));
    if !fits {
        *storage = None;
    }
    let storage = storage.get_or_insert_with(|| RolloutStorage::new(t_steps, n, d, a));
    storage.clear();
    for t in 0..t_steps {
        let (x, y) = (t * n, (t + 1) * n);
        let terminated: Vec<bool> = c.terminated[x..y].iter().map(|f| *f != 0).collect();
        let truncated: Vec<bool> = c.truncated[x..y].iter().map(|f| *f != 0).collect();
        storage.add(&Transition {
            obs: &c.obs[x * d..y * d],
            actions: &c.actions[x * a..y * a],
            log_probs: &c.log_probs[x..y],
            values: &values[x..y],
            mu: &c.mu[x * a..y * a],
            sigma: &batch.sigma[x * a..y * a],
            rewards: &c.rewards[x..y],
            terminated: &terminated,
            truncated: &truncated,
            timeout_obs: &c.timeout_obs[x * d..y * d],
        })?;
    }
    ppo.compute_returns(storage, &c.bootstrap_obs)?;
    Ok(ppo.update(storage)?)
}

/// The metrics of the iteration that just updated `ppo` on `batch`.
pub fn iteration_metrics(
    ppo: &Ppo,
    stats: &UpdateStats,
    batch: &Batch,
    cfg: &TrainConfig,
    started: Instant,
    collect_s: f64,
    update_s: f64,
) -> IterationMetrics {
    let c = &batch.chunk;
    let samples = batch.samples() as f64;
    let eps = &c.episodes;
    let ne = eps.len() as f64;
    let pdt = cfg.env.policy_dt();
    let mean = |f: &dyn Fn(&EpisodeInfo) -> f64| {
        if eps.is_empty() {
            f64::NAN
        } else {
            eps.iter().map(f).sum::<f64>() / ne
        }
    };
    let mut terms = BTreeMap::new();
    for (k, name) in cfg
        .env
        .reward
        .term_names()
        .iter()
        .enumerate()
        .take(MAX_TERMS)
    {
        terms.insert(name.to_string(), c.term_sums[k] / samples);
    }
    IterationMetrics {
        iteration: ppo.iteration,
        policy_version: ppo.policy_version,
        env_steps: ppo.env_steps,
        wall_s: started.elapsed().as_secs_f64(),
        mean_return: mean(&|e| e.ret),
        mean_episode_s: mean(&|e| e.len as f64 * pdt),
        fall_rate: mean(&|e| e.terminated as u8 as f64),
        episodes: eps.len() as u64,
        mean_reward: c.rewards.iter().map(|r| *r as f64).sum::<f64>() / samples,
        vx_error: mean(&|e| e.vx_error),
        terms,
        kl: stats.kl,
        learning_rate: stats.learning_rate,
        entropy: stats.entropy,
        action_std: c.sigma.iter().map(|s| *s as f64).sum::<f64>() / NUM_ACTIONS as f64,
        value_loss: stats.value_loss,
        surrogate_loss: stats.surrogate_loss,
        grad_cosine: stats.grad_cosine,
        collect_samples_per_s: samples / collect_s.max(1e-9),
        update_samples_per_s: samples / update_s.max(1e-9),
        collect_s,
        update_s,
    }
}

/// The policy's exploration σ per action, kept ≥ 1e-6 (a σ that PPO drove to ≤ 0, or a
/// non-finite one, would make sampling degenerate).
pub fn action_std(ppo: &Ppo) -> Result<[f32; NUM_ACTIONS], RunnerError> {
    let v = ppo.model.std_vec().map_err(crate::ppo::PpoError::from)?;
    let mut s = [0.0f32; NUM_ACTIONS];
    for (d, x) in s.iter_mut().zip(v) {
        *d = if x.is_finite() { x.max(1e-6) } else { 1e-6 };
    }
    Ok(s)
}

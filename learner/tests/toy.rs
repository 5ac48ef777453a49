//! A small continuous-control task and an on-policy runner (rsl_rl
//! `runners/on_policy_runner.py`: collect → returns → update), used by the tests to show
//! that PPO learns and that checkpoints resume bit-identically.
//!
//! **Point mass**: a unit mass on a line must reach a random target and stay there.
//! State (x, v), target g ~ U(−1, 1), start x ~ U(−1, 1), v = 0. Action u (one value),
//! force `F = 2·clip(u, ±1)`; semi-implicit Euler with dt = 0.05 s and damping 0.5 /s.
//! Observation `[x − g, v, x]`. Reward per step `exp(−((x − g)/0.25)²)` ∈ (0, 1].
//! An episode is **terminated** when |x| > 2 (leaving the track forfeits the remaining
//! reward) and **truncated** (time-out) after 100 steps (5 s). The best return is ≈ 88
//! on the seeded evaluation set of the tests (the approach costs ~12 steps on average);
//! an untrained policy scores 12–21 there.

use learner::checkpoint::RngState;
use learner::ppo::{Ppo, PpoError, UpdateStats};
use learner::storage::{RolloutStorage, Transition};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Observation dimension.
pub const OBS_DIM: usize = 3;
/// Action dimension.
pub const NUM_ACTIONS: usize = 1;
/// Episode length (steps).
pub const EPISODE_STEPS: u32 = 100;
const DT: f32 = 0.05;
const FORCE: f32 = 2.0;
const DAMPING: f32 = 0.5;
const BOUND: f32 = 2.0;

/// N point masses with their RNG `R`: the live generator ([`PointMass`]) or its
/// serializable state ([`PointMassState`], for checkpoints).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointMassOf<R> {
    /// Positions.
    pub x: Vec<f32>,
    /// Velocities.
    pub v: Vec<f32>,
    /// Targets.
    pub g: Vec<f32>,
    /// Steps into the episode.
    pub t: Vec<u32>,
    /// Return so far of the running episode.
    pub ep_return: Vec<f32>,
    /// Returns of the episodes finished since the last [`PointMass::take_finished`].
    pub finished: Vec<f32>,
    /// RNG.
    pub rng: R,
}

/// N point masses.
pub type PointMass = PointMassOf<ChaCha8Rng>;

/// Serializable state of [`PointMass`] (for checkpoints).
pub type PointMassState = PointMassOf<RngState>;

impl<R> PointMassOf<R> {
    /// The same point masses with another RNG.
    fn with_rng<S>(&self, rng: S) -> PointMassOf<S> {
        PointMassOf {
            x: self.x.clone(),
            v: self.v.clone(),
            g: self.g.clone(),
            t: self.t.clone(),
            ep_return: self.ep_return.clone(),
            finished: self.finished.clone(),
            rng,
        }
    }
}

impl PointMass {
    /// `n` envs with staggered episode clocks (as rsl_rl's random initial lengths).
    pub fn new(n: usize, seed: u64) -> Self {
        let mut e = Self {
            x: vec![0.0; n],
            v: vec![0.0; n],
            g: vec![0.0; n],
            t: vec![0; n],
            ep_return: vec![0.0; n],
            finished: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        };
        for i in 0..n {
            e.reset(i);
            e.t[i] = e.rng.random_range(0..EPISODE_STEPS);
        }
        e
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    fn reset(&mut self, i: usize) {
        self.x[i] = self.rng.random_range(-1.0..1.0);
        self.g[i] = self.rng.random_range(-1.0..1.0);
        self.v[i] = 0.0;
        self.t[i] = 0;
        self.ep_return[i] = 0.0;
    }

    fn obs_of(&self, i: usize, out: &mut [f32]) {
        out[0] = self.x[i] - self.g[i];
        out[1] = self.v[i];
        out[2] = self.x[i];
    }

    /// Observations `[N, 3]`.
    pub fn observe(&self, out: &mut [f32]) {
        for (i, o) in out.chunks_exact_mut(OBS_DIM).enumerate() {
            self.obs_of(i, o);
        }
    }

    /// Step every env with `actions` `[N]`; fills rewards, flags and, for time-outs, the
    /// observation before the reset. Finished envs are reset.
    pub fn step(
        &mut self,
        actions: &[f32],
        rewards: &mut [f32],
        terminated: &mut [bool],
        truncated: &mut [bool],
        timeout_obs: &mut [f32],
    ) {
        for i in 0..self.len() {
            let u = actions[i].clamp(-1.0, 1.0);
            self.v[i] += (FORCE * u - DAMPING * self.v[i]) * DT;
            self.x[i] += self.v[i] * DT;
            self.t[i] += 1;
            let e = (self.x[i] - self.g[i]) / 0.25;
            rewards[i] = (-e * e).exp();
            self.ep_return[i] += rewards[i];
            terminated[i] = self.x[i].abs() > BOUND;
            truncated[i] = !terminated[i] && self.t[i] >= EPISODE_STEPS;
            let o = &mut timeout_obs[i * OBS_DIM..(i + 1) * OBS_DIM];
            if truncated[i] {
                self.obs_of(i, o);
            } else {
                o.fill(0.0);
            }
            if terminated[i] || truncated[i] {
                self.finished.push(self.ep_return[i]);
                self.reset(i);
            }
        }
    }

    /// Returns of the episodes finished since the last call.
    pub fn take_finished(&mut self) -> Vec<f32> {
        std::mem::take(&mut self.finished)
    }

    /// Snapshot.
    pub fn state(&self) -> PointMassState {
        self.with_rng(RngState::of(&self.rng))
    }

    /// Restore a snapshot.
    pub fn from_state(s: &PointMassState) -> Self {
        s.with_rng(s.rng.to_rng())
    }
}

/// One iteration's summary.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IterationStats {
    /// Mean return of the episodes finished during collection (NaN if none).
    pub mean_episode_return: f32,
    /// Episodes finished.
    pub episodes: usize,
    /// The update's statistics.
    pub update: UpdateStats,
}

/// Collect `storage.num_steps` steps from `env` with the current policy and compute the
/// returns and advantages (no update).
pub fn collect(
    ppo: &mut Ppo,
    env: &mut PointMass,
    storage: &mut RolloutStorage,
) -> Result<(), PpoError> {
    let n = env.len();
    let mut obs = vec![0.0f32; n * OBS_DIM];
    let mut rewards = vec![0.0f32; n];
    let mut terminated = vec![false; n];
    let mut truncated = vec![false; n];
    let mut timeout_obs = vec![0.0f32; n * OBS_DIM];
    storage.clear();
    for _ in 0..storage.num_steps {
        env.observe(&mut obs);
        let out = ppo.act(&obs)?;
        env.step(
            &out.actions,
            &mut rewards,
            &mut terminated,
            &mut truncated,
            &mut timeout_obs,
        );
        storage.add(&Transition {
            obs: &obs,
            actions: &out.actions,
            log_probs: &out.log_probs,
            values: &out.values,
            mu: &out.mu,
            sigma: &out.sigma,
            rewards: &rewards,
            terminated: &terminated,
            truncated: &truncated,
            timeout_obs: &timeout_obs,
        })?;
    }
    env.observe(&mut obs);
    ppo.compute_returns(storage, &obs)?;
    Ok(())
}

/// Collect `storage.num_steps` steps from `env` with the current policy, compute
/// returns and run one PPO update.
pub fn iteration(
    ppo: &mut Ppo,
    env: &mut PointMass,
    storage: &mut RolloutStorage,
) -> Result<IterationStats, PpoError> {
    collect(ppo, env, storage)?;
    let update = ppo.update(storage)?;
    let fin = env.take_finished();
    let mean = if fin.is_empty() {
        f32::NAN
    } else {
        fin.iter().sum::<f32>() / fin.len() as f32
    };
    Ok(IterationStats {
        mean_episode_return: mean,
        episodes: fin.len(),
        update,
    })
}

/// Deterministic evaluation of the current policy (action = mean, computed by the
/// candle actor): mean return over `episodes` full episodes from seeded starts
/// (terminations end an episode early). Does not touch the learner's RNG.
pub fn evaluate(ppo: &Ppo, episodes: usize, seed: u64) -> Result<f32, PpoError> {
    let mut env = PointMass::new(episodes, seed);
    env.t.fill(0);
    let mut done = vec![false; episodes];
    let mut total = 0.0f32;
    let mut obs = vec![0.0f32; episodes * OBS_DIM];
    for _ in 0..EPISODE_STEPS {
        env.observe(&mut obs);
        let mu = ppo.action_means(&obs)?;
        for i in 0..episodes {
            if done[i] {
                continue;
            }
            let u = mu[i].clamp(-1.0, 1.0);
            env.v[i] += (FORCE * u - DAMPING * env.v[i]) * DT;
            env.x[i] += env.v[i] * DT;
            let e = (env.x[i] - env.g[i]) / 0.25;
            total += (-e * e).exp();
            if env.x[i].abs() > BOUND {
                done[i] = true;
            }
        }
    }
    Ok(total / episodes as f32)
}

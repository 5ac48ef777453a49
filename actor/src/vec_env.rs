//! Vectorized environments: N environments split into one [`EnvBatch`] (one rapier world)
//! per thread, stepped in parallel on a dedicated rayon pool, with auto-reset and flat f32
//! output buffers ready for the learner.
//!
//! Determinism: every environment has its own RNG and every batch its own world, so for a
//! given (seed, N, threads) the rollout is bit-identical run to run; the thread *schedule*
//! does not matter because batches never share state.

use crate::config::EnvConfig;
pub use crate::env::StepBuffers;
use crate::env::{EnvBatch, EpisodeInfo, StepOut};
use crate::reward::MAX_TERMS;
use crate::robot::RobotModel;
use deploy::action::NUM_ACTIONS;
use rayon::prelude::*;
use std::sync::Arc;
use thiserror::Error;

/// Errors building a VecEnv.
#[derive(Debug, Error)]
pub enum VecEnvError {
    /// Bad sizes.
    #[error("invalid VecEnv size: {0}")]
    Size(String),
    /// The thread pool could not be built.
    #[error("thread pool: {0}")]
    Pool(#[from] rayon::ThreadPoolBuildError),
    /// The robot model could not be loaded.
    #[error(transparent)]
    Robot(#[from] crate::robot::RobotError),
}

/// N environments across T threads.
pub struct VecEnv {
    batches: Vec<EnvBatch>,
    pool: rayon::ThreadPool,
    n: usize,
    obs_dim: usize,
    /// Output of the last step.
    pub buf: StepBuffers,
    /// Episodes finished during the last step.
    pub episodes: Vec<EpisodeInfo>,
}

impl VecEnv {
    /// Build `n` environments on `threads` threads (one world per thread).
    pub fn new(
        cfg: EnvConfig,
        model: Arc<RobotModel>,
        n: usize,
        threads: usize,
        seed: u64,
    ) -> Result<Self, VecEnvError> {
        if n == 0 || threads == 0 || threads > n {
            return Err(VecEnvError::Size(format!(
                "n = {n}, threads = {threads}: need 1 ≤ threads ≤ n"
            )));
        }
        let cfg = Arc::new(cfg);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("vecenv-{i}"))
            .build()?;
        let mut batches = Vec::with_capacity(threads);
        let mut start = 0;
        for t in 0..threads {
            let k = n / threads + usize::from(t < n % threads);
            batches.push(EnvBatch::new(cfg.clone(), model.clone(), k, start, seed));
            start += k;
        }
        let obs_dim = batches[0].obs_dim();
        let mut v = Self {
            batches,
            pool,
            n,
            obs_dim,
            buf: StepBuffers::new(n, obs_dim),
            episodes: Vec::new(),
        };
        v.observe();
        Ok(v)
    }

    /// Load the robot from the config's URDF and build the VecEnv.
    pub fn from_config(
        cfg: EnvConfig,
        n: usize,
        threads: usize,
        seed: u64,
    ) -> Result<Self, VecEnvError> {
        let model = Arc::new(RobotModel::from_urdf_file(crate::resolve_path(&cfg.urdf))?);
        Self::new(cfg, model, n, threads, seed)
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.n
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The batches (one per thread).
    pub fn batches(&self) -> &[EnvBatch] {
        &self.batches
    }

    /// Mutable batches.
    pub fn batches_mut(&mut self) -> &mut [EnvBatch] {
        &mut self.batches
    }

    /// Stagger episode starts (see [`EnvBatch::stagger_episodes`]).
    pub fn stagger_episodes(&mut self) {
        for b in &mut self.batches {
            b.stagger_episodes();
        }
    }

    /// Refresh `buf.obs` from the current states.
    pub fn observe(&mut self) {
        let d = self.obs_dim;
        let mut rest = &mut self.buf.obs[..];
        for b in &self.batches {
            let (head, tail) = rest.split_at_mut(b.len() * d);
            b.observe_all(head);
            rest = tail;
        }
    }

    /// Step all environments with `actions` (N × 12).
    pub fn step(&mut self, actions: &[f32]) {
        assert_eq!(
            actions.len(),
            self.n * NUM_ACTIONS,
            "actions must be N × 12"
        );
        let d = self.obs_dim;
        // Split every buffer into per-batch slices.
        let mut jobs = Vec::with_capacity(self.batches.len());
        {
            let StepBuffers {
                obs,
                reward,
                terminated,
                truncated,
                final_obs,
                terms,
            } = &mut self.buf;
            let (mut o, mut r, mut te, mut tr, mut fo, mut tm, mut a) = (
                &mut obs[..],
                &mut reward[..],
                &mut terminated[..],
                &mut truncated[..],
                &mut final_obs[..],
                &mut terms[..],
                actions,
            );
            for b in self.batches.iter_mut() {
                let k = b.len();
                let (o1, o2) = o.split_at_mut(k * d);
                let (r1, r2) = r.split_at_mut(k);
                let (te1, te2) = te.split_at_mut(k);
                let (tr1, tr2) = tr.split_at_mut(k);
                let (fo1, fo2) = fo.split_at_mut(k * d);
                let (tm1, tm2) = tm.split_at_mut(k * MAX_TERMS);
                let (a1, a2) = a.split_at(k * NUM_ACTIONS);
                jobs.push((
                    b,
                    a1,
                    StepOut {
                        obs: o1,
                        reward: r1,
                        terminated: te1,
                        truncated: tr1,
                        final_obs: fo1,
                        terms: tm1,
                    },
                    Vec::new(),
                ));
                (o, r, te, tr, fo, tm, a) = (o2, r2, te2, tr2, fo2, tm2, a2);
            }
        }
        self.pool.install(|| {
            jobs.par_iter_mut().for_each(|(b, a, out, eps)| {
                let out = StepOut {
                    obs: &mut *out.obs,
                    reward: &mut *out.reward,
                    terminated: &mut *out.terminated,
                    truncated: &mut *out.truncated,
                    final_obs: &mut *out.final_obs,
                    terms: &mut *out.terms,
                };
                b.step(a, out, eps);
            });
        });
        self.episodes.clear();
        for (_, _, _, eps) in jobs {
            self.episodes.extend(eps);
        }
    }
}

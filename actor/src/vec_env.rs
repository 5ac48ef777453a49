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

/// A policy that acts for one batch (one thread's environments) at a time. Each thread
/// owns one instance, so it may keep buffers and its own RNG.
pub trait BatchPolicy: Send {
    /// For `n` observations (`n × obs_dim`), write the actions to apply (`n × 12`), the
    /// policy means (`n × 12`) and the log-probabilities of the actions (`n`).
    fn act(
        &mut self,
        obs: &[f32],
        n: usize,
        actions: &mut [f32],
        mu: &mut [f32],
        log_probs: &mut [f32],
    );
}

/// Per-step policy outputs of [`VecEnv::step_policy`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PolicyBuffers {
    /// Observations the actions were taken in, N × obs_dim.
    pub obs: Vec<f32>,
    /// Actions applied, N × 12.
    pub actions: Vec<f32>,
    /// Policy means, N × 12.
    pub mu: Vec<f32>,
    /// Log-probabilities, N.
    pub log_probs: Vec<f32>,
}

/// N environments across T threads.
pub struct VecEnv {
    batches: Vec<EnvBatch>,
    pool: rayon::ThreadPool,
    n: usize,
    obs_dim: usize,
    /// Output of the last step.
    pub buf: StepBuffers,
    /// Policy inputs and outputs of the last [`VecEnv::step_policy`].
    pub pol: PolicyBuffers,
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
            pol: PolicyBuffers {
                obs: vec![0.0; n * obs_dim],
                actions: vec![0.0; n * NUM_ACTIONS],
                mu: vec![0.0; n * NUM_ACTIONS],
                log_probs: vec![0.0; n],
            },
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

    /// Observation row width (what the critic sees).
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The policy's observation dimension: the first values of every row (equal to
    /// [`Self::obs_dim`] unless `critic_obs` adds critic-only terms).
    pub fn policy_obs_dim(&self) -> usize {
        self.batches[0].policy_obs_dim()
    }

    /// The batches (one per thread).
    pub fn batches(&self) -> &[EnvBatch] {
        &self.batches
    }

    /// Mutable batches.
    pub fn batches_mut(&mut self) -> &mut [EnvBatch] {
        &mut self.batches
    }

    /// The policy version acting from now on (see [`EnvBatch::set_policy_version`]).
    pub fn set_policy_version(&mut self, version: u64) {
        for b in &mut self.batches {
            b.set_policy_version(version);
        }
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

    /// One policy step with the policy evaluated inside the worker threads: each batch
    /// reads its current observations, asks its own `policies[b]` for actions, and steps.
    /// `pol` receives the observations, actions, means and log-probabilities; `buf` the
    /// step outputs. `policies.len()` must equal the number of batches.
    pub fn step_policy<P: BatchPolicy>(&mut self, policies: &mut [P]) {
        assert_eq!(policies.len(), self.batches.len(), "one policy per batch");
        self.pol.obs.copy_from_slice(&self.buf.obs);
        let d = self.obs_dim;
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
            let PolicyBuffers {
                obs: pobs,
                actions,
                mu,
                log_probs,
            } = &mut self.pol;
            let (mut o, mut r, mut te, mut tr, mut fo, mut tm) = (
                &mut obs[..],
                &mut reward[..],
                &mut terminated[..],
                &mut truncated[..],
                &mut final_obs[..],
                &mut terms[..],
            );
            let (mut po, mut pa, mut pm, mut pl) =
                (&pobs[..], &mut actions[..], &mut mu[..], &mut log_probs[..]);
            for (b, p) in self.batches.iter_mut().zip(policies.iter_mut()) {
                let k = b.len();
                let (o1, o2) = o.split_at_mut(k * d);
                let (r1, r2) = r.split_at_mut(k);
                let (te1, te2) = te.split_at_mut(k);
                let (tr1, tr2) = tr.split_at_mut(k);
                let (fo1, fo2) = fo.split_at_mut(k * d);
                let (tm1, tm2) = tm.split_at_mut(k * MAX_TERMS);
                let (po1, po2) = po.split_at(k * d);
                let (pa1, pa2) = pa.split_at_mut(k * NUM_ACTIONS);
                let (pm1, pm2) = pm.split_at_mut(k * NUM_ACTIONS);
                let (pl1, pl2) = pl.split_at_mut(k);
                jobs.push((
                    b,
                    p,
                    (po1, pa1, pm1, pl1),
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
                (o, r, te, tr, fo, tm) = (o2, r2, te2, tr2, fo2, tm2);
                (po, pa, pm, pl) = (po2, pa2, pm2, pl2);
            }
        }
        self.pool.install(|| {
            jobs.par_iter_mut()
                .for_each(|(b, p, (po, pa, pm, pl), out, eps)| {
                    let k = b.len();
                    p.act(po, k, pa, pm, pl);
                    let out = StepOut {
                        obs: &mut *out.obs,
                        reward: &mut *out.reward,
                        terminated: &mut *out.terminated,
                        truncated: &mut *out.truncated,
                        final_obs: &mut *out.final_obs,
                        terms: &mut *out.terms,
                    };
                    b.step(pa, out, eps);
                });
        });
        self.episodes.clear();
        for (_, _, _, _, eps) in jobs {
            self.episodes.extend(eps);
        }
    }
}

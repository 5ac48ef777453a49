//! The in-process run (`learner train`): the learner drives a [`VecEnv`] whose worker
//! threads run the deploy crate's policy inference ([`actor::rollout`]), exactly as an
//! actor process does. Each iteration the learner exports its actor to a policy file
//! (version v), the workers load it and collect T steps of N environments straight into
//! the batch, and [`crate::train::train`] does the rest.

use crate::ppo::Ppo;
use crate::train::{self, batch::action_std, Batch, RolloutSource};
use actor::rollout::{collect, GaussianPolicy};
use actor::vec_env::VecEnv;
use deploy::policy::{PolicyFile, PolicyMeta};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

pub use crate::train::{
    fresh_learner, init_from_policy, keep_snapshot, policy_meta, resume_mismatch,
    save_point_snapshots, write_final_policy, write_snapshot, RunnerError, TrainConfig,
    TrainOutcome,
};

/// A training run in one process.
pub struct Runner {
    /// Configuration.
    pub cfg: TrainConfig,
    /// The learner.
    pub ppo: Ppo,
    /// Environments.
    pub venv: VecEnv,
    meta: PolicyMeta,
    out: PathBuf,
}

/// Rollouts from the run's own environments, with the policy exported each iteration.
struct InProcess<'a> {
    venv: &'a mut VecEnv,
    meta: &'a PolicyMeta,
    cfg: &'a TrainConfig,
}

impl RolloutSource for InProcess<'_> {
    fn publish(&mut self, _ppo: &Ppo) -> Result<(), RunnerError> {
        // The next batch exports the policy it collects with.
        Ok(())
    }

    fn next_batch(
        &mut self,
        ppo: &Ppo,
        _stop: &AtomicBool,
        batch: &mut Batch,
    ) -> Result<bool, RunnerError> {
        let (t_steps, n) = (self.cfg.num_steps_per_env, self.cfg.num_envs);
        let policy = ppo.export_policy(self.meta.clone())?;
        let std = action_std(ppo)?;
        let seed = self.cfg.seed ^ ppo.iteration.wrapping_mul(0x2545_F491_4F6C_DD1D);
        let mut samplers = GaussianPolicy::per_thread(&policy, std, seed, self.cfg.threads)?;
        collect(
            self.venv,
            &mut samplers,
            t_steps,
            ppo.policy_version,
            &std,
            &mut batch.chunk,
        );
        batch.sigma.clear();
        batch.sigma.extend((0..t_steps * n).flat_map(|_| std));
        Ok(true)
    }

    fn after_iteration(
        &mut self,
        _ppo: &Ppo,
        _m: &crate::metrics::IterationMetrics,
    ) -> Result<String, RunnerError> {
        Ok(String::new())
    }

    fn finish(
        &mut self,
        _ppo: &Ppo,
        _average: Option<&PolicyFile>,
        _complete: bool,
    ) -> Result<(), RunnerError> {
        Ok(())
    }
}

impl Runner {
    /// Build a fresh run, or resume the learner from `out_dir/checkpoint.safetensors`.
    pub fn new(cfg: TrainConfig, resume: bool) -> Result<Self, RunnerError> {
        cfg.validate()?;
        let out = cfg.out_dir();
        std::fs::create_dir_all(&out)?;
        let mut venv = VecEnv::from_config(cfg.env.clone(), cfg.num_envs, cfg.threads, cfg.seed)?;
        if cfg.stagger_episodes {
            venv.stagger_episodes();
        }
        let layout = venv.batches()[0].layout().clone();
        let meta = policy_meta(&cfg.env, &layout);
        let (d, d_actor) = (venv.obs_dim(), venv.policy_obs_dim());
        let ppo = train::start::start_learner(&cfg, &out, resume, false, d, d_actor, &meta)?;
        Ok(Self {
            cfg,
            ppo,
            venv,
            meta,
            out,
        })
    }

    /// Output directory.
    pub fn out_dir(&self) -> &Path {
        &self.out
    }

    /// The current policy as a file.
    pub fn export(&self) -> Result<PolicyFile, RunnerError> {
        Ok(self.ppo.export_policy(self.meta.clone())?)
    }

    /// Train until `max_iterations` or `max_minutes`, with a progress bar; writes the
    /// metrics (CSV, MCAP, PNG), checkpoints and the final `policy.safetensors`.
    pub fn train(&mut self, progress: bool) -> Result<TrainOutcome, RunnerError> {
        self.train_until(progress, &AtomicBool::new(false))
    }

    /// [`Runner::train`] that also ends when `stop` is set (a signal): the iteration in
    /// progress finishes, then the checkpoint and the final policy are written as at the
    /// limits, so a stopped run resumes from its last iteration.
    pub fn train_until(
        &mut self,
        progress: bool,
        stop: &AtomicBool,
    ) -> Result<TrainOutcome, RunnerError> {
        let mut source = InProcess {
            venv: &mut self.venv,
            meta: &self.meta,
            cfg: &self.cfg,
        };
        train::train(
            &self.cfg,
            &mut self.ppo,
            &self.meta,
            &self.out,
            &mut source,
            progress,
            stop,
        )
    }
}

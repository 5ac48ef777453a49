//! The learner a run starts from: fresh (optionally warm-started from a policy file's
//! actor, [`crate::warm_start`]) or resumed from the run's checkpoint.

use super::{RunnerError, TrainConfig};
use crate::checkpoint;
use crate::ppo::Ppo;
use candle_core::Device;
use deploy::action::NUM_ACTIONS;
use deploy::policy::PolicyMeta;
use std::path::Path;

/// Load `path` and warm-start `ppo` from it ([`crate::warm_start`]).
pub fn init_from_policy(
    ppo: &mut Ppo,
    path: &Path,
    meta: &PolicyMeta,
    prior_samples: u64,
) -> Result<(), RunnerError> {
    let f = deploy::policy::PolicyFile::load(path)
        .map_err(|e| RunnerError::Config(format!("init_policy {}: {e}", path.display())))?;
    let w = crate::warm_start::warm_start(ppo, &f, meta, prior_samples)?;
    tracing::info!(
        path = %path.display(),
        from_version = w.from_version,
        from_env_steps = w.from_env_steps,
        new_inputs = ?w.new_inputs,
        "actor warm-started from a policy file"
    );
    Ok(())
}

/// A fresh learner for rows of `num_obs` values of which the policy reads the first
/// `num_actor_obs` (asymmetric when they differ), warm-started from `cfg.init_policy`.
pub fn fresh_learner(
    cfg: &TrainConfig,
    num_obs: usize,
    num_actor_obs: usize,
    meta: &PolicyMeta,
) -> Result<Ppo, RunnerError> {
    let mut p = Ppo::new_asymmetric(
        num_obs,
        num_actor_obs,
        NUM_ACTIONS,
        cfg.ppo.clone(),
        &Device::Cpu,
    )?;
    if let Some(path) = &cfg.init_policy {
        let prior = cfg
            .init_policy_prior_samples
            .unwrap_or(crate::warm_start::PRIOR_SAMPLES);
        init_from_policy(&mut p, path, meta, prior)?;
    }
    Ok(p)
}

/// Why a resumed learner does not fit this run's environment (row width and the
/// actor's input), or `None`.
pub fn resume_mismatch(ppo: &Ppo, num_obs: usize, num_actor_obs: usize) -> Option<String> {
    let m = &ppo.model;
    (m.num_obs != num_obs || m.num_actor_obs != num_actor_obs).then(|| {
        format!(
            "checkpoint obs dims (row {}, actor {}) ≠ this run's (row {num_obs}, actor \
             {num_actor_obs}): was critic_obs or obs changed?",
            m.num_obs, m.num_actor_obs
        )
    })
}

/// The learner for a run writing to `out`: resumed from `out/checkpoint.safetensors` when
/// `resume` (a missing checkpoint is an error unless `missing_ok`, then the run starts
/// fresh), else [`fresh_learner`].
pub fn start_learner(
    cfg: &TrainConfig,
    out: &Path,
    resume: bool,
    missing_ok: bool,
    num_obs: usize,
    num_actor_obs: usize,
    meta: &PolicyMeta,
) -> Result<Ppo, RunnerError> {
    let ckpt = out.join("checkpoint.safetensors");
    if resume && (ckpt.exists() || !missing_ok) {
        let (p, _) = checkpoint::load(&ckpt, &Device::Cpu)?;
        if let Some(why) = resume_mismatch(&p, num_obs, num_actor_obs) {
            return Err(RunnerError::Config(why));
        }
        tracing::info!(
            iteration = p.iteration,
            version = p.policy_version,
            "resumed"
        );
        return Ok(p);
    }
    if resume {
        tracing::warn!(path = %ckpt.display(), "no checkpoint to resume from: starting fresh");
    }
    fresh_learner(cfg, num_obs, num_actor_obs, meta)
}

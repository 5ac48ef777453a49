//! Warm start: a fresh learner whose actor and observation statistics come from a
//! trained policy file (`init_policy` in the run config), e.g. the omnidirectional task
//! started from the shipped forward policy — legged_gym's "load a run and go on", but
//! from the deployable file rather than a checkpoint (a policy file holds no critic or
//! optimizer: those start fresh, and `value_warmup_iterations` fits the critic first).
//!
//! The new learner computes the file's deterministic policy exactly on the task the file
//! was trained on:
//! - the actor layers are copied; the output layer is divided by this run's
//!   `action_scale` (the file has it folded in, [`crate::model::ActorCritic::export_policy`]);
//! - the normalizer starts from the file's `obs_norm.mean` / `obs_norm.std` as if it had
//!   seen [`PRIOR_SAMPLES`] samples (the run's `init_policy_prior_samples`), so the new
//!   task's statistics take over within a few iterations instead of jumping on the first
//!   batch;
//! - an observation that was constant in the old task (a command the forward task never
//!   varied: its std is the normalizer's eps) normalizes to 0 there, so its first-layer
//!   column never learned anything; it is zeroed (the old function is unchanged) and
//!   its statistics start at mean 0, variance 1, otherwise a new command of 0.5 would
//!   enter as 0.5 / eps = 50.
//!
//! The run may append observation terms the file never saw (the env's `obs_extra`, e.g.
//! sin φ and cos φ added to a trained preset policy): their first-layer columns start at
//! zero, so the function is unchanged, and their statistics at mean 0, variance 1. With
//! an asymmetric critic the rows are wider still: the critic-only values start the same.
//!
//! What must match (refused otherwise, nothing is changed): action space, the
//! observation layout (names, dims, scales, offsets) up to the appended terms, the
//! actor's layer sizes, and observation normalization being on when the file's
//! statistics are not the identity.

use crate::normalizer::Normalizer;
use crate::ppo::Ppo;
use candle_core::{Device, Tensor};
use deploy::policy::{PolicyFile, PolicyMeta};
use thiserror::Error;

/// Weight of the file's observation statistics, in samples (≈ 4 iterations of 512
/// environments × 24 steps).
pub const PRIOR_SAMPLES: u64 = 50_000;

/// Why a policy file cannot seed this learner.
#[derive(Debug, Error)]
pub enum WarmStartError {
    /// The file does not fit the run.
    #[error("init_policy does not fit this run: {0}")]
    Mismatch(String),
    /// A tensor operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

/// What a warm start did.
#[derive(Debug, Clone, PartialEq)]
pub struct WarmStart {
    /// Observation indices that were constant in the file's task (columns zeroed) or
    /// that the run appends (zero columns).
    pub new_inputs: Vec<usize>,
    /// The file's policy version.
    pub from_version: u64,
    /// The file's trained environment steps.
    pub from_env_steps: u64,
}

/// Whether an exported std means "this input never varied" (√var below 1e-4).
fn constant_input(std: f32, eps: f64) -> bool {
    (std as f64 - eps) < 1e-4
}

/// Seed `ppo` (fresh) with the actor and statistics of `policy`; `expect` is the
/// metadata this run would export (its observation layout and action space). The file's
/// statistics count as `prior_samples` samples ([`PRIOR_SAMPLES`] by default).
pub fn warm_start(
    ppo: &mut Ppo,
    policy: &PolicyFile,
    expect: &PolicyMeta,
    prior_samples: u64,
) -> Result<WarmStart, WarmStartError> {
    let bad = |m: String| Err(WarmStartError::Mismatch(m));
    if policy.meta.action_space != expect.action_space {
        return bad(format!(
            "the file's action space is {:?}, this run's {:?}",
            policy.meta.action_space, expect.action_space
        ));
    }
    // The file's layout must be this run's, or its first terms (the run appends
    // `obs_extra` terms the file never saw).
    let k = policy.meta.observation.len();
    if expect.observation.len() < k || policy.meta.observation[..] != expect.observation[..k] {
        let names = |m: &PolicyMeta| {
            m.observation
                .iter()
                .map(|t| format!("{:?}", t.name))
                .collect::<Vec<_>>()
                .join(",")
        };
        return bad(format!(
            "observation layouts differ: file [{}], run [{}] (or their scales/offsets; the \
             run may only append terms)",
            names(&policy.meta),
            names(expect)
        ));
    }
    let appended: usize = expect.observation[k..].iter().map(|t| t.dim).sum();
    let dims = policy
        .layer_dims()
        .map_err(|e| WarmStartError::Mismatch(e.to_string()))?;
    let file_in = dims.first().map_or(0, |d| d.0);
    let ours: Vec<(usize, usize)> = ppo
        .model
        .actor
        .layers
        .iter()
        .map(|l| {
            let (o, i) = l.weight.as_tensor().dims2()?;
            Ok((i, o))
        })
        .collect::<Result<_, candle_core::Error>>()?;
    // compare with the appended inputs taken off the run's first layer
    let mut ours_as_file = ours.clone();
    if let Some(first) = ours_as_file.first_mut() {
        first.0 = first.0.saturating_sub(appended);
    }
    if dims != ours_as_file {
        return bad(format!(
            "actor layers (in, out) differ: file {dims:?}, run {ours:?} ({appended} appended \
             inputs)"
        ));
    }
    let eps = ppo.cfg.normalizer_eps;
    let identity =
        policy.obs_mean.iter().all(|m| *m == 0.0) && policy.obs_std.iter().all(|s| *s == 1.0);
    let mut new_inputs: Vec<usize> = match &ppo.normalizer {
        Some(_) => (0..policy.obs_std.len())
            .filter(|&j| constant_input(policy.obs_std[j], eps))
            .collect(),
        None if identity => Vec::new(),
        None => {
            return bad(
                "the file normalizes its observations: set [ppo] obs_normalization = true".into(),
            )
        }
    };

    new_inputs.extend(file_in..file_in + appended);

    let dev = Device::Cpu;
    let last = ppo.model.actor.layers.len() - 1;
    for (i, (l, (w, b))) in ppo
        .model
        .actor
        .layers
        .iter()
        .zip(&policy.layers)
        .enumerate()
    {
        let (o, n) = l.weight.as_tensor().dims2()?;
        let mut w = w.clone();
        if i == 0 {
            // each output row: the file's columns (constant ones zeroed), then zeros for
            // the appended inputs
            let mut padded = Vec::with_capacity(o * n);
            for row in w.chunks_exact_mut(file_in) {
                for &j in new_inputs.iter().filter(|&&j| j < file_in) {
                    row[j] = 0.0;
                }
                padded.extend_from_slice(row);
                padded.resize(padded.len() + (n - file_in), 0.0);
            }
            w = padded;
        }
        let mut wt = Tensor::from_vec(w, (o, n), &dev)?;
        let mut bt = Tensor::from_vec(b.clone(), o, &dev)?;
        if let (true, Some(s)) = (i == last, &ppo.model.action_scale) {
            let s = s.to_device(&dev)?.to_dtype(candle_core::DType::F32)?;
            wt = wt.broadcast_div(&s.unsqueeze(1)?)?;
            bt = (bt / s)?;
        }
        let dt = l.weight.as_tensor().dtype();
        let device = l.weight.as_tensor().device().clone();
        l.weight.set(&wt.to_dtype(dt)?.to_device(&device)?)?;
        l.bias.set(&bt.to_dtype(dt)?.to_device(&device)?)?;
    }

    if let Some(norm) = ppo.normalizer.as_mut() {
        let c = prior_samples.max(1) as f64;
        // The row may be wider than the file's input (appended obs_extra terms, an
        // asymmetric critic's critic-only tail): those start like a new input.
        let mut n = Normalizer::new(norm.dim(), eps);
        for j in 0..n.dim() {
            if j >= policy.obs_mean.len() || new_inputs.contains(&j) {
                n.mean[j] = 0.0;
                n.m2[j] = c;
            } else {
                let sd = (policy.obs_std[j] as f64 - eps).max(0.0);
                n.mean[j] = policy.obs_mean[j] as f64;
                n.m2[j] = sd * sd * c;
            }
        }
        n.count = prior_samples.max(1);
        *norm = n;
    }
    Ok(WarmStart {
        new_inputs,
        from_version: policy.meta.policy_version,
        from_env_steps: policy.meta.trained_env_steps,
    })
}

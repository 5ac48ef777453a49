//! Weight interpolation of two policy files (`learner blend`): `(1 − α)·A + α·B`, layer by
//! layer — the model-soup / SWA trick for two snapshots of one training lineage, whose
//! weights are connected by a path of working policies.
//!
//! Each file's observation normalizer is folded into its first layer before blending:
//! `W·((o − m)/s) + b = (W/s)·o + (b − W·m/s)`, so two files whose normalizer statistics
//! differ blend as functions of the raw observation; the result stores the blended
//! normalizer and its first layer unfolded with it. (The clip after normalization,
//! `obs_clip` = 100 in every shipped file, applies at the blended normalizer only: it is
//! exact as long as no observation is 100 σ away.) α = 0 gives A's function, α = 1 B's.
//!
//! The result keeps A's metadata except `policy_version` and `trained_env_steps`, which
//! are the larger of the two. Files of different shapes, observation layouts, action
//! spaces or CPG / control parameters are refused: their weights mean different things.

use deploy::policy::PolicyFile;
use thiserror::Error;

/// Why two files cannot be blended.
#[derive(Debug, Error)]
pub enum BlendError {
    /// α is not a number in [0, 1].
    #[error("alpha must be in [0, 1], got {0}")]
    Alpha(f64),
    /// The files differ in something the weights depend on.
    #[error("the two policies differ in {0}: their weights cannot be blended")]
    Mismatch(&'static str),
    /// A file is malformed.
    #[error(transparent)]
    Policy(#[from] deploy::policy::PolicyError),
}

/// The first layer `W·((o − m)/s) + b` as `(W', b')` with `W'·o + b'` in the raw
/// observation `o` (row-major `[out, in]`, as in the file).
fn fold(p: &PolicyFile) -> (Vec<f64>, Vec<f64>) {
    let (w, b) = &p.layers[0];
    let d = p.obs_mean.len();
    let mut wf: Vec<f64> = w.iter().map(|x| *x as f64).collect();
    let mut bf: Vec<f64> = b.iter().map(|x| *x as f64).collect();
    for (row, br) in wf.chunks_mut(d).zip(bf.iter_mut()) {
        for ((x, m), s) in row.iter_mut().zip(&p.obs_mean).zip(&p.obs_std) {
            *x /= *s as f64;
            *br -= *x * *m as f64;
        }
    }
    (wf, bf)
}

/// `(1 − alpha)·a + alpha·b` (see the module documentation).
pub fn blend(a: &PolicyFile, b: &PolicyFile, alpha: f64) -> Result<PolicyFile, BlendError> {
    if !(0.0..=1.0).contains(&alpha) {
        return Err(BlendError::Alpha(alpha));
    }
    if a.layer_dims()? != b.layer_dims()? {
        return Err(BlendError::Mismatch("layer shapes"));
    }
    let (ma, mb) = (&a.meta, &b.meta);
    if ma.observation != mb.observation || ma.obs_clip != mb.obs_clip {
        return Err(BlendError::Mismatch("observation layout"));
    }
    if ma.action_space != mb.action_space || ma.action != mb.action {
        return Err(BlendError::Mismatch("action space"));
    }
    if ma.robot != mb.robot
        || ma.joint_order != mb.joint_order
        || ma.nominal_joint_pos != mb.nominal_joint_pos
    {
        return Err(BlendError::Mismatch("robot"));
    }
    if ma.cpg != mb.cpg || ma.control != mb.control || ma.activation != mb.activation {
        return Err(BlendError::Mismatch("CPG / control parameters"));
    }
    let lerp64 = |x: &[f64], y: &[f64]| -> Vec<f64> {
        x.iter()
            .zip(y)
            .map(|(x, y)| (1.0 - alpha) * x + alpha * y)
            .collect()
    };
    let to64 = |v: &[f32]| -> Vec<f64> { v.iter().map(|x| *x as f64).collect() };
    let to32 = |v: Vec<f64>| -> Vec<f32> { v.into_iter().map(|x| x as f32).collect() };
    let lerp = |x: &[f32], y: &[f32]| to32(lerp64(&to64(x), &to64(y)));

    let mean = lerp64(&to64(&a.obs_mean), &to64(&b.obs_mean));
    let std = lerp64(&to64(&a.obs_std), &to64(&b.obs_std));
    let ((wa, ba), (wb, bb)) = (fold(a), fold(b));
    let (mut w, mut bias) = (lerp64(&wa, &wb), lerp64(&ba, &bb));
    for (row, br) in w.chunks_mut(mean.len()).zip(bias.iter_mut()) {
        for ((x, m), s) in row.iter_mut().zip(&mean).zip(&std) {
            *br += *x * m;
            *x *= s;
        }
    }
    let mut layers = vec![(to32(w), to32(bias))];
    for ((wa, ba), (wb, bb)) in a.layers.iter().zip(&b.layers).skip(1) {
        layers.push((lerp(wa, wb), lerp(ba, bb)));
    }
    let mut meta = ma.clone();
    meta.policy_version = ma.policy_version.max(mb.policy_version);
    meta.trained_env_steps = ma.trained_env_steps.max(mb.trained_env_steps);
    let out = PolicyFile {
        meta,
        layers,
        obs_mean: to32(mean),
        obs_std: to32(std),
    };
    out.meta.validate()?;
    out.layer_dims()?;
    Ok(out)
}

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
//! [`average`] is the same for N files with equal weights (stochastic weight averaging).
//!
//! The result keeps A's metadata except `policy_version` and `trained_env_steps`, which
//! are the largest of the files'. Files of different shapes, observation layouts, action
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
    weighted(&[a, b], &[1.0 - alpha, alpha])
}

/// The uniform average of `files` — stochastic weight averaging (Izmailov et al. 2018)
/// over snapshots of one run (`average_snapshots` in a training config).
pub fn average(files: &[&PolicyFile]) -> Result<PolicyFile, BlendError> {
    if files.is_empty() {
        return Err(BlendError::Mismatch("count (no files)"));
    }
    let w = vec![1.0 / files.len() as f64; files.len()];
    weighted(files, &w)
}

/// Check that `b`'s weights mean what `a`'s do.
fn compatible(a: &PolicyFile, b: &PolicyFile) -> Result<(), BlendError> {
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
    Ok(())
}

/// `Σ w_k·files[k]` with the normalizers folded (weights summing to 1).
fn weighted(files: &[&PolicyFile], w: &[f64]) -> Result<PolicyFile, BlendError> {
    let first = files[0];
    for f in &files[1..] {
        compatible(first, f)?;
    }
    let to64 = |v: &[f32]| -> Vec<f64> { v.iter().map(|x| *x as f64).collect() };
    let to32 = |v: Vec<f64>| -> Vec<f32> { v.into_iter().map(|x| x as f32).collect() };
    let mix = |parts: Vec<Vec<f64>>| -> Vec<f64> {
        let mut acc = vec![0.0; parts[0].len()];
        for (p, wk) in parts.iter().zip(w) {
            for (a, x) in acc.iter_mut().zip(p) {
                *a += wk * x;
            }
        }
        acc
    };
    let mean = mix(files.iter().map(|f| to64(&f.obs_mean)).collect());
    let std = mix(files.iter().map(|f| to64(&f.obs_std)).collect());
    let (folded_w, folded_b): (Vec<_>, Vec<_>) = files.iter().map(|f| fold(f)).unzip();
    let mut wl = mix(folded_w);
    let mut bias = mix(folded_b);
    for (row, br) in wl.chunks_mut(mean.len()).zip(bias.iter_mut()) {
        for ((x, m), s) in row.iter_mut().zip(&mean).zip(&std) {
            *br += *x * m;
            *x *= s;
        }
    }
    let mut layers = vec![(to32(wl), to32(bias))];
    for l in 1..first.layers.len() {
        let wk = mix(files.iter().map(|f| to64(&f.layers[l].0)).collect());
        let bk = mix(files.iter().map(|f| to64(&f.layers[l].1)).collect());
        layers.push((to32(wk), to32(bk)));
    }
    let mut meta = first.meta.clone();
    meta.policy_version = files
        .iter()
        .map(|f| f.meta.policy_version)
        .max()
        .unwrap_or(0);
    meta.trained_env_steps = files
        .iter()
        .map(|f| f.meta.trained_env_steps)
        .max()
        .unwrap_or(0);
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

//! What a run writes into its output directory: the checkpoint and `policy_latest` at
//! every save, the snapshots kept for evaluation or averaging, and at the end
//! `policy.safetensors` (the last policy, or the weight average of the last save points,
//! the last one then in `policy_final.safetensors`).

use super::{RunnerError, TrainConfig};
use crate::checkpoint;
use crate::ppo::Ppo;
use actor::config::{ActionSpaceKind, EnvConfig};
use deploy::policy::{
    ActionSpace, PolicyError, PolicyFile, PolicyMeta, TrainedFor, TrainedRandomization,
};
use std::path::{Path, PathBuf};

/// Policy-file metadata describing this run's environment (layout, mapping, controller).
pub fn policy_meta(env: &EnvConfig, layout: &deploy::obs::ObsLayout) -> PolicyMeta {
    let space = match env.action_space {
        ActionSpaceKind::Cpg => ActionSpace::Cpg,
        ActionSpaceKind::JointPd => ActionSpace::JointPd,
    };
    let mut meta = PolicyMeta::a1(space, layout.terms().to_vec());
    meta.cpg.a = env.cpg.a;
    meta.cpg.d_step = env.cpg.d_step;
    meta.control.kp = env.gains.kp;
    meta.control.kd = env.gains.kd;
    meta.control.torque_limit = env.gains.torque_limit;
    meta.control.pd_hz = (1.0 / env.sim.dt).round() as u32;
    meta.control.policy_hz = (1.0 / env.policy_dt()).round() as u32;
    if space == ActionSpace::JointPd {
        meta.action.scale = Some(env.joint_pd_scale);
    }
    meta.trained_for = Some(trained_for(env));
    meta
}

/// What an environment trains a policy for (`trained_for` in the policy file): the
/// command box (with 0 where the run draws 0 on purpose), the h and g_c ranges, the
/// randomization and the disturbances. The command curriculum ends at the box.
pub fn trained_for(env: &EnvConfig) -> TrainedFor {
    let c = &env.command;
    let hull = |r: [f64; 2], p0: f64| {
        if p0 > 0.0 {
            [r[0].min(0.0), r[1].max(0.0)]
        } else {
            r
        }
    };
    let r = &env.randomization;
    TrainedFor {
        vx: hull(c.vx, c.zero_prob[0]),
        vy: hull(c.vy, c.zero_prob[1]),
        yaw_rate: hull(c.yaw_rate, c.zero_prob[2]),
        h: env.cpg.h,
        g_c: env.cpg.g_c,
        randomization: r.enabled.then_some(TrainedRandomization {
            friction: r.friction,
            limb_mass_scale: r.limb_mass_scale,
            added_base_mass_kg: r.added_base_mass,
            push_max_mps: if r.push_interval_s > 0.0 {
                r.push_max
            } else {
                0.0
            },
        }),
        observation_noise: false,
        psi_drift_hz: env.cpg.active_psi_drift().map(|d| d.sigma_hz),
    }
}

/// Save the checkpoint (`mode`, when given, is recorded in its metadata) and the current
/// policy as `policy_latest.safetensors`, keeping a snapshot when [`keep_snapshot`] says so.
pub fn save_checkpoint(
    ppo: &Ppo,
    cfg: &TrainConfig,
    meta: &PolicyMeta,
    out: &Path,
    mode: Option<&str>,
) -> Result<(), RunnerError> {
    let info = match mode {
        Some(mode) => serde_json::json!({"config": cfg, "mode": mode}),
        None => serde_json::json!({"config": cfg}),
    };
    checkpoint::save(out.join("checkpoint.safetensors"), ppo, info)?;
    let policy = ppo.export_policy(meta.clone())?;
    policy.write_atomic(out.join("policy_latest.safetensors"))?;
    keep_snapshot(cfg, &policy, out, ppo.iteration)?;
    Ok(())
}

/// After a save: keep `policy` under `snapshots/` when `keep_snapshots`, or when it is
/// a save point `average_snapshots` will average (then removing the save points older
/// than the last `average_snapshots`, unless `keep_snapshots`).
pub fn keep_snapshot(
    cfg: &TrainConfig,
    policy: &PolicyFile,
    out: &Path,
    iteration: u64,
) -> Result<(), RunnerError> {
    let save_point = iteration.is_multiple_of(cfg.save_interval);
    if cfg.keep_snapshots || (cfg.average_snapshots >= 2 && save_point) {
        write_snapshot(policy, out, iteration)?;
    }
    if cfg.average_snapshots >= 2 && !cfg.keep_snapshots {
        let points = save_point_snapshots(out, cfg.save_interval, u64::MAX)?;
        let old = points.len().saturating_sub(cfg.average_snapshots);
        for (_, path) in &points[..old] {
            std::fs::remove_file(path)?;
        }
    }
    Ok(())
}

/// The snapshots in `<out>/snapshots/` at save points (iterations that are multiples of
/// `save_interval`) up to `up_to`, oldest first.
pub fn save_point_snapshots(
    out: &Path,
    save_interval: u64,
    up_to: u64,
) -> Result<Vec<(u64, PathBuf)>, RunnerError> {
    let dir = out.join("snapshots");
    let mut found = Vec::new();
    let entries = match std::fs::read_dir(&dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(found),
        Err(e) => return Err(e.into()),
    };
    for entry in entries {
        let path = entry?.path();
        let it = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("policy_"))
            .and_then(|n| n.strip_suffix(".safetensors"))
            .and_then(|n| n.parse::<u64>().ok());
        if let Some(it) = it {
            if it % save_interval == 0 && it <= up_to {
                found.push((it, path));
            }
        }
    }
    found.sort();
    Ok(found)
}

/// With `average_snapshots` ≥ 2: the uniform weight average ([`crate::blend::average`])
/// of the policies at the last `average_snapshots` save points up to `iteration`; None
/// when off or when fewer than two save points exist yet.
pub fn averaged_policy(
    cfg: &TrainConfig,
    out: &Path,
    iteration: u64,
) -> Result<Option<PolicyFile>, RunnerError> {
    if cfg.average_snapshots < 2 {
        return Ok(None);
    }
    let points = save_point_snapshots(out, cfg.save_interval, iteration)?;
    let last = &points[points.len().saturating_sub(cfg.average_snapshots)..];
    if last.len() < 2 {
        return Ok(None);
    }
    let files = last
        .iter()
        .map(|(_, p)| PolicyFile::load(p))
        .collect::<Result<Vec<_>, _>>()?;
    let refs: Vec<&PolicyFile> = files.iter().collect();
    let avg = crate::blend::average(&refs)?;
    tracing::debug!(
        iterations = ?last.iter().map(|(i, _)| *i).collect::<Vec<_>>(),
        "averaged these save points"
    );
    Ok(Some(avg))
}

/// Write the run's `policy.safetensors` at the end of training: `last` (the last
/// iteration's policy), or with `average_snapshots` the average of the last save points
/// ([`averaged_policy`]), `last` then going to `policy_final.safetensors`. Returns the
/// average when there is one (what `policy.safetensors` now holds instead of `last`).
/// An interrupted run (`last` says `"final": false`) writes `last` only.
pub fn write_final_policy(
    cfg: &TrainConfig,
    out: &Path,
    iteration: u64,
    last: &PolicyFile,
) -> Result<Option<PolicyFile>, RunnerError> {
    let policy_path = out.join("policy.safetensors");
    let avg = if last.meta.is_final() {
        averaged_policy(cfg, out, iteration)?
    } else {
        None
    };
    match &avg {
        Some(avg) => {
            last.write_atomic(out.join("policy_final.safetensors"))?;
            avg.write_atomic(&policy_path)?;
            tracing::info!(
                last_save_points = cfg.average_snapshots,
                "policy.safetensors is the weight average of the last save points"
            );
        }
        None => {
            if cfg.average_snapshots >= 2 && last.meta.is_final() {
                tracing::warn!(
                    "average_snapshots: fewer than two save points, exporting the last policy"
                );
            }
            last.write_atomic(&policy_path)?
        }
    }
    Ok(avg)
}

/// Write `policy` as `<out>/snapshots/policy_<iteration, 6 digits>.safetensors`
/// (atomically; `keep_snapshots`). Returns the path.
pub fn write_snapshot(
    policy: &PolicyFile,
    out: &Path,
    iteration: u64,
) -> Result<PathBuf, PolicyError> {
    let dir = out.join("snapshots");
    std::fs::create_dir_all(&dir)?;
    let path = dir.join(format!("policy_{iteration:06}.safetensors"));
    policy.write_atomic(&path)?;
    Ok(path)
}

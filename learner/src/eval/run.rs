//! The evaluation itself: N seeded environments stepped with the policy, measured over a window.

use super::{
    env_config_for, EvalError, EvalResult, EvalSpec, Frame, Param, Recording, RewardSummary,
    SeedResult,
};
use actor::config::{ActionSpaceKind, EnvConfig};
use actor::env::{EnvBatch, EpisodeInfo, StepBuffers};
use actor::gait::GaitTracker;
use actor::reward::MAX_TERMS;
use actor::robot::RobotModel;
use deploy::action::NUM_ACTIONS;
use deploy::foot::foot_target;
use deploy::policy::{Mlp, PolicyFile};
use deploy::{NUM_JOINTS, NUM_LEGS};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::sync::Arc;

#[derive(Default)]
struct Acc {
    n: usize,
    vx: f64,
    vy: f64,
    wz: f64,
    height: f64,
    energy: f64,
    start_xy: Option<[f64; 2]>,
    end_xy: [f64; 2],
    /// Σ (cos φ, sin φ) per leg.
    phi_cs: [[f64; 2]; NUM_LEGS],
    /// Σ reward, and Σ of each weighted term.
    reward: f64,
    terms: [f64; MAX_TERMS],
    /// Σ command-feedback trim.
    trim: [f64; 3],
    /// Σ squared tracking error (vx, vy, ωz).
    err2: [f64; 3],
}

/// Circular mean of unit vectors summed as (Σ cos, Σ sin): the angle in (−π, π].
fn circular_mean(cs: [f64; 2]) -> f64 {
    cs[1].atan2(cs[0])
}

/// The per-action exploration std of [`EvalSpec::action_std`] (None = deterministic).
fn noise_std(std: &[f64]) -> Result<Option<[f64; NUM_ACTIONS]>, EvalError> {
    if std.iter().any(|s| !s.is_finite() || *s < 0.0) {
        return Err(EvalError::Config(format!(
            "action_std needs finite values ≥ 0, got {std:?}"
        )));
    }
    let per_action = match std.len() {
        0 => return Ok(None),
        1 => [std[0]; NUM_ACTIONS],
        NUM_ACTIONS => std.try_into().expect("length checked"),
        n => {
            return Err(EvalError::Config(format!(
                "action_std needs 1 or {NUM_ACTIONS} values, got {n}"
            )))
        }
    };
    Ok(per_action.iter().any(|s| *s > 0.0).then_some(per_action))
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
    (m, var.sqrt())
}

/// Run the evaluation. Returns the result and, with `spec.record`, environment 0's log.
pub fn evaluate(
    policy: &PolicyFile,
    base: &EnvConfig,
    spec: &EvalSpec,
) -> Result<(EvalResult, Recording), EvalError> {
    let t0 = std::time::Instant::now();
    let cfg = env_config_for(policy, base, spec)?;
    let (obs_space, action) = (cfg.obs, cfg.action_space);
    let has_cpg = action == ActionSpaceKind::Cpg;
    let model = RobotModel::from_urdf_file(actor::resolve_path(&cfg.urdf))
        .map_err(|e| EvalError::Robot(e.to_string()))?;
    let n = spec.seeds;
    let mut batch = EnvBatch::new(Arc::new(cfg.clone()), Arc::new(model), n, 0, spec.seed);
    let mut mlp = Mlp::new(policy)?;
    if mlp.obs_dim() != batch.obs_dim() {
        return Err(EvalError::Config(format!(
            "policy expects {} observations, the environment gives {}",
            mlp.obs_dim(),
            batch.obs_dim()
        )));
    }
    let noise_std = noise_std(&spec.action_std)?;
    let d = batch.obs_dim();
    let mut buf = StepBuffers::new(n, d);
    batch.observe_all(&mut buf.obs);
    let mut actions = vec![0.0f32; n * NUM_ACTIONS];
    let mut episodes: Vec<EpisodeInfo> = Vec::new();
    let pdt = cfg.policy_dt();
    let steps = (spec.duration_s / pdt).round() as u64;
    let from = (spec.measure_from_s / pdt).round() as u64;
    let foot_radius = batch.envs[0].ctrl.kinematics().geom.foot_radius;
    let mut gait: Vec<GaitTracker> = (0..n).map(|_| GaitTracker::new(foot_radius)).collect();
    let mut acc: Vec<Acc> = (0..n).map(|_| Acc::default()).collect();
    let mut fell: Vec<Option<f64>> = vec![None; n];
    let mut schedule = spec.schedule.clone();
    schedule.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    let mut next_change = 0;
    let mut rec = Recording::default();
    let mut noise_rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0xA5A5_5A5A);
    for k in 0..steps {
        let t = k as f64 * pdt;
        while next_change < schedule.len() && schedule[next_change].t_s <= t {
            let c = schedule[next_change];
            for e in &mut batch.envs {
                match c.param {
                    Param::H => e.ctrl.set_height(c.value),
                    Param::GC => e.ctrl.set_clearance(c.value),
                }
            }
            next_change += 1;
        }
        mlp.act_batch(&buf.obs, n, &mut actions);
        if let Some(std) = &noise_std {
            for (i, a) in actions.iter_mut().enumerate() {
                let e: f64 = StandardNormal.sample(&mut noise_rng);
                *a += (std[i % NUM_ACTIONS] * e) as f32;
            }
        }
        episodes.clear();
        batch.step(&actions, buf.out(), &mut episodes);
        let t_after = (k + 1) as f64 * pdt;
        for i in 0..n {
            if fell[i].is_some() {
                continue;
            }
            if buf.terminated[i] != 0 {
                fell[i] = Some(t_after);
                continue;
            }
            let e = &batch.envs[i];
            let s = &e.sim_state;
            if spec.record && i == 0 {
                let kin = e.ctrl.kinematics();
                let cpg = e.ctrl.cpg_state();
                let foot = e.ctrl.config.foot;
                let mut a = [0.0f32; NUM_ACTIONS];
                a.copy_from_slice(&actions[..NUM_ACTIONS]);
                rec.frames.push(Frame {
                    t: t_after,
                    base_pos: s.base_pos,
                    base_quat: s.base_quat,
                    base_lin_vel: s.base_lin_vel,
                    q: s.joint_pos,
                    dq: s.joint_vel,
                    tau: e.state.joint_tau,
                    r: cpg.r,
                    theta: cpg.theta,
                    phi: cpg.phi,
                    contact: s.foot_contact,
                    foot_hip: std::array::from_fn(|l| {
                        kin.fk(
                            l,
                            [
                                s.joint_pos[3 * l],
                                s.joint_pos[3 * l + 1],
                                s.joint_pos[3 * l + 2],
                            ],
                        )
                    }),
                    foot_des: std::array::from_fn(|l| {
                        foot_target(l, cpg.r[l], cpg.theta[l], cpg.phi[l], &foot, kin.geom.l_hip)
                    }),
                    h: foot.h,
                    g_c: foot.g_c,
                    action: a,
                });
            }
            if k + 1 < from {
                continue;
            }
            let foot_z: [f64; NUM_LEGS] = std::array::from_fn(|l| batch.sim.foot_position(i, l)[2]);
            gait[i].push(t_after, s.foot_contact, foot_z);
            let a = &mut acc[i];
            a.n += 1;
            a.vx += s.base_lin_vel[0];
            a.vy += s.base_lin_vel[1];
            a.wz += s.base_ang_vel[2];
            for (k, v) in [s.base_lin_vel[0], s.base_lin_vel[1], s.base_ang_vel[2]]
                .into_iter()
                .enumerate()
            {
                a.err2[k] += (v - spec.command[k]).powi(2);
            }
            a.height += s.base_pos[2];
            let power: f64 = (0..NUM_JOINTS)
                .map(|j| (e.state.joint_tau[j] * s.joint_vel[j]).abs())
                .sum();
            a.energy += power * pdt;
            if a.start_xy.is_none() {
                a.start_xy = Some([s.base_pos[0], s.base_pos[1]]);
            }
            a.end_xy = [s.base_pos[0], s.base_pos[1]];
            if let Some(f) = &e.feedback {
                for (t, b) in a.trim.iter_mut().zip(f.trim()) {
                    *t += b;
                }
            }
            for (cs, phi) in a.phi_cs.iter_mut().zip(e.ctrl.cpg_state().phi) {
                cs[0] += phi.cos();
                cs[1] += phi.sin();
            }
            let mut terms: [f64; MAX_TERMS] =
                std::array::from_fn(|k| buf.terms[i * MAX_TERMS + k] as f64);
            let r = match spec.reward_command {
                Some(c) => {
                    let (v, w) = e.reward_velocities();
                    cfg.reward.retrack(c, v, w, pdt, &mut terms)
                }
                None => buf.reward[i] as f64,
            };
            a.reward += r;
            for (t, x) in a.terms.iter_mut().zip(terms) {
                *t += x;
            }
        }
    }
    let g = cfg.sim.gravity.abs();
    let term_names = cfg.reward.term_names();
    // Mass properties are final after the first step (added load included).
    let masses: Vec<f64> = (0..n)
        .map(|i| batch.sim.body_masses(i).iter().sum())
        .collect();
    let per_seed: Vec<SeedResult> = (0..n)
        .map(|i| {
            let a = &acc[i];
            let m = a.n.max(1) as f64;
            let dist = a
                .start_xy
                .map(|s| ((a.end_xy[0] - s[0]).powi(2) + (a.end_xy[1] - s[1]).powi(2)).sqrt())
                .unwrap_or(0.0);
            let fell_now = fell[i].is_some();
            let nan_if = |x: f64| if fell_now || a.n == 0 { f64::NAN } else { x };
            SeedResult {
                seed: i,
                fell: fell_now,
                fall_s: fell[i],
                vx: nan_if(a.vx / m),
                vy: nan_if(a.vy / m),
                wz: nan_if(a.wz / m),
                body_height: nan_if(a.height / m),
                cost_of_transport: nan_if(if dist > 1e-3 {
                    a.energy / (masses[i] * g * dist)
                } else {
                    f64::INFINITY
                }),
                phi: (has_cpg && !fell_now && a.n > 0).then(|| a.phi_cs.map(circular_mean)),
                gait: gait[i].metrics(),
                reward_per_step: nan_if(a.reward / m),
                reward_terms: a.terms[..term_names.len()]
                    .iter()
                    .map(|t| nan_if(t / m))
                    .collect(),
                rms_error: a.err2.map(|e| nan_if((e / m).sqrt())),
                trim: cfg.command.feedback.map(|_| a.trim.map(|t| nan_if(t / m))),
            }
        })
        .collect();
    let ok: Vec<&SeedResult> = per_seed.iter().filter(|s| !s.fell).collect();
    let col = |f: &dyn Fn(&SeedResult) -> f64| -> Vec<f64> {
        ok.iter().map(|s| f(s)).filter(|x| x.is_finite()).collect()
    };
    let (vx, vx_std) = mean_std(&col(&|s| s.vx));
    let reward = RewardSummary {
        command: spec.reward_command.unwrap_or(spec.command),
        per_step: mean_std(&col(&|s| s.reward_per_step)).0,
        terms: term_names
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let v: Vec<f64> = ok.iter().map(|s| s.reward_terms[k]).collect();
                (name.to_string(), mean_std(&v).0)
            })
            .collect(),
    };
    let res = EvalResult {
        spec: spec.clone(),
        obs: format!("{obs_space:?}").to_lowercase(),
        action_space: format!("{action:?}").to_lowercase(),
        policy_version: policy.meta.policy_version,
        policy_final: policy.meta.is_final(),
        falls: per_seed.len() - ok.len(),
        vx,
        vx_std,
        vy: mean_std(&col(&|s| s.vy)).0,
        wz: mean_std(&col(&|s| s.wz)).0,
        duty_factor: mean_std(&col(&|s| s.gait.duty_factor)).0,
        stance_fraction: mean_std(&col(&|s| s.gait.stance_fraction)).0,
        period: mean_std(&col(&|s| s.gait.period)).0,
        body_height: mean_std(&col(&|s| s.body_height)).0,
        clearance: mean_std(&col(&|s| s.gait.clearance)).0,
        cost_of_transport: mean_std(&col(&|s| s.cost_of_transport)).0,
        phi: (has_cpg && !ok.is_empty()).then(|| {
            std::array::from_fn(|l| {
                let cs = ok
                    .iter()
                    .filter_map(|s| s.phi)
                    .fold([0.0, 0.0], |a, p| [a[0] + p[l].cos(), a[1] + p[l].sin()]);
                circular_mean(cs)
            })
        }),
        reward,
        rms_error: std::array::from_fn(|k| mean_std(&col(&|s| s.rms_error[k])).0),
        trim: cfg.command.feedback.map(|_| {
            std::array::from_fn(|k| mean_std(&col(&|s| s.trim.map_or(f64::NAN, |t| t[k]))).0)
        }),
        wall_s: t0.elapsed().as_secs_f64(),
        per_seed,
    };
    Ok((res, rec))
}

//! Policy evaluation in the rapier A1 (the paper's §IV measurements).
//!
//! [`evaluate`] runs a policy file deterministically (the network mean, as deployed) in N
//! copies of the training environment — one per seed — for a fixed command, added load,
//! h and g_c (optionally changed on the fly by a [`Change`] schedule), and measures over
//! the window `[measure_from_s, duration_s]`: mean body-frame vx, vy, ωz, falls, duty
//! factor and gait period from the foot contacts ([`actor::gait`]), body height, foot
//! ground clearance and the mechanical cost of transport `Σ|τ·q̇|·dt / (m·g·d)`.
//!
//! With `record` set, environment 0 is also logged: [`Recording`] feeds the MCAP writer
//! ([`write_mcap`]: `foxglove.FrameTransforms` for the base, joint states, CPG state) and
//! the paper-style plots ([`plot_cpg`] Fig. 4, [`plot_foot_xz`] Fig. 5, [`plot_load_sweep`]
//! Fig. 6).

use actor::config::{ActionSpaceKind, EnvConfig};
use actor::env::{obs_layout, EnvBatch, EpisodeInfo, StepBuffers};
use actor::gait::{GaitMetrics, GaitTracker};
use actor::reward::MAX_TERMS;
use actor::robot::RobotModel;
use deploy::action::NUM_ACTIONS;
use deploy::foot::foot_target;
use deploy::obs::{ObsSpace, ObsTerm, ObsTermSpec};
use deploy::policy::{ActionSpace, Mlp, PolicyError, PolicyFile};
use deploy::{NUM_JOINTS, NUM_LEGS};
use mcap::records::MessageHeader;
use mcap::{WriteOptions, Writer};
use plotters::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;
use thiserror::Error;

/// Evaluation errors.
#[derive(Debug, Error)]
pub enum EvalError {
    /// The policy file.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The environment config or the policy do not fit.
    #[error("eval config: {0}")]
    Config(String),
    /// The robot description.
    #[error("robot: {0}")]
    Robot(String),
    /// Output files.
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
    /// MCAP writer.
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    /// Plotting.
    #[error("plot: {0}")]
    Plot(String),
}

/// Which on-the-fly parameter a [`Change`] sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Param {
    /// Body height h.
    H,
    /// Swing ground clearance g_c.
    GC,
}

/// Set `param` to `value` at time `t_s` (the user's command while walking).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Change {
    /// Time (s).
    pub t_s: f64,
    /// Parameter.
    pub param: Param,
    /// Value (m).
    pub value: f64,
}

/// What to evaluate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalSpec {
    /// Command (vx, vy, ωz), body frame.
    pub command: [f64; 3],
    /// Load added to the trunk (kg).
    pub load_kg: f64,
    /// Body height h (m); None keeps the config's range.
    pub h: Option<f64>,
    /// Swing clearance g_c (m); None keeps the config's range.
    pub g_c: Option<f64>,
    /// Number of seeds (one environment each).
    pub seeds: usize,
    /// Base seed.
    pub seed: u64,
    /// Episode duration (s).
    pub duration_s: f64,
    /// Start of the measurement window (s).
    pub measure_from_s: f64,
    /// On-the-fly parameter changes.
    pub schedule: Vec<Change>,
    /// Keep the training randomization (friction, masses, pushes) on.
    pub randomize: bool,
    /// Record environment 0 for the MCAP file and plots.
    pub record: bool,
    /// Gaussian noise added to the network output (the training exploration): empty or
    /// all 0 = deterministic, as deployed; one value for every action, or one per action
    /// (μ ×4, ω ×4, ψ ×4, the learner's per-action std).
    pub action_std: Vec<f64>,
    /// Score the reward's velocity-tracking terms against this command instead of
    /// `command` (the policy still sees `command`): what the training reward would pay
    /// for this gait if `reward_command` had been asked for. None = `command`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reward_command: Option<[f64; 3]>,
    /// The outer integral loop on the command (`deploy::feedback`, not in the paper):
    /// the policy sees command + trim, the figures and the reward are against
    /// `command`. None = the base config's `command.feedback` (normally off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feedback: Option<deploy::feedback::FeedbackConfig>,
}

impl Default for EvalSpec {
    fn default() -> Self {
        Self {
            command: [0.5, 0.0, 0.0],
            load_kg: 0.0,
            h: Some(0.30),
            g_c: Some(0.07),
            seeds: 10,
            seed: 1000,
            duration_s: 20.0,
            measure_from_s: 5.0,
            schedule: Vec::new(),
            randomize: false,
            record: false,
            action_std: Vec::new(),
            reward_command: None,
            feedback: None,
        }
    }
}

/// Figures of one seed.
#[derive(Debug, Clone, Serialize)]
pub struct SeedResult {
    /// Seed index.
    pub seed: usize,
    /// Fell (trunk or thigh on the ground, or a non-finite state).
    pub fell: bool,
    /// Time of the fall (s).
    pub fall_s: Option<f64>,
    /// Mean body-frame vx over the window (m/s).
    pub vx: f64,
    /// Mean body-frame vy (m/s).
    pub vy: f64,
    /// Mean yaw rate (rad/s).
    pub wz: f64,
    /// Mean trunk height (m).
    pub body_height: f64,
    /// Mechanical cost of transport.
    pub cost_of_transport: f64,
    /// Each leg's stepping direction: the circular mean of its CPG orientation φ over
    /// the window (rad; FR, FL, RR, RL); None for Joint PD.
    pub phi: Option<[f64; NUM_LEGS]>,
    /// Gait figures.
    pub gait: GaitMetrics,
    /// The training reward per policy step over the window (NaN if fell), scored
    /// against [`RewardSummary::command`].
    pub reward_per_step: f64,
    /// Each weighted term per step, in [`RewardSummary::terms`]' order.
    pub reward_terms: Vec<f64>,
    /// Root-mean-square tracking error over the window, per policy step (vx, vy, ωz
    /// against the command): the bias and the stride's velocity ripple together.
    pub rms_error: [f64; 3],
    /// Mean trim of the command feedback over the window (vx, vy, ωz; what was added to
    /// the command the policy saw); None without `feedback`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trim: Option<[f64; 3]>,
}

/// The training reward over the measurement window: what the policy was optimized for,
/// term by term (legged_gym's per-term episode sums, here per policy step; each term is
/// weighted and × dt as in training).
#[derive(Debug, Clone, Serialize)]
pub struct RewardSummary {
    /// The command the tracking terms were scored against
    /// ([`EvalSpec::reward_command`], else the policy's command).
    pub command: [f64; 3],
    /// Mean reward per step over the seeds that did not fall (NaN if all fell).
    pub per_step: f64,
    /// Mean of each weighted term per step, by the reward's term names.
    pub terms: BTreeMap<String, f64>,
}

/// The evaluation's result (means over the seeds that did not fall; NaN if all fell).
#[derive(Debug, Clone, Serialize)]
pub struct EvalResult {
    /// What was run.
    pub spec: EvalSpec,
    /// Observation space of the policy.
    pub obs: String,
    /// Action space of the policy.
    pub action_space: String,
    /// Policy version.
    pub policy_version: u64,
    /// Seeds that fell.
    pub falls: usize,
    /// Mean vx (m/s).
    pub vx: f64,
    /// Std of vx over seeds.
    pub vx_std: f64,
    /// Mean vy (m/s).
    pub vy: f64,
    /// Mean ωz (rad/s).
    pub wz: f64,
    /// Paper's duty factor (stance / swing).
    pub duty_factor: f64,
    /// Stance fraction.
    pub stance_fraction: f64,
    /// Gait period (s).
    pub period: f64,
    /// Body height (m).
    pub body_height: f64,
    /// Foot clearance (m).
    pub clearance: f64,
    /// Cost of transport.
    pub cost_of_transport: f64,
    /// Each leg's stepping direction φ (circular mean over the window and the seeds that
    /// did not fall; rad; FR, FL, RR, RL); None for Joint PD.
    pub phi: Option<[f64; NUM_LEGS]>,
    /// The training reward over the window.
    pub reward: RewardSummary,
    /// RMS tracking error per step (vx, vy, ωz), mean over the seeds that did not fall.
    pub rms_error: [f64; 3],
    /// Mean command-feedback trim (vx, vy, ωz) over the window and the seeds that did
    /// not fall; None without feedback.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trim: Option<[f64; 3]>,
    /// Wall-clock seconds of the evaluation.
    pub wall_s: f64,
    /// Per seed.
    pub per_seed: Vec<SeedResult>,
}

/// One recorded control step of environment 0.
#[derive(Debug, Clone, Serialize)]
pub struct Frame {
    /// Time (s).
    pub t: f64,
    /// Base position (m) and orientation (w, x, y, z).
    pub base_pos: [f64; 3],
    /// Orientation.
    pub base_quat: [f64; 4],
    /// Body-frame linear velocity.
    pub base_lin_vel: [f64; 3],
    /// Joint positions.
    pub q: [f64; NUM_JOINTS],
    /// Joint velocities.
    pub dq: [f64; NUM_JOINTS],
    /// Joint torques.
    pub tau: [f64; NUM_JOINTS],
    /// CPG r.
    pub r: [f64; NUM_LEGS],
    /// CPG θ.
    pub theta: [f64; NUM_LEGS],
    /// CPG φ.
    pub phi: [f64; NUM_LEGS],
    /// Foot contacts.
    pub contact: [bool; NUM_LEGS],
    /// Measured foot position in the hip frame (FK of the joint angles).
    pub foot_hip: [[f64; 3]; NUM_LEGS],
    /// Desired foot position in the hip frame (the CPG foot mapping).
    pub foot_des: [[f64; 3]; NUM_LEGS],
    /// h, g_c in use.
    pub h: f64,
    /// g_c in use.
    pub g_c: f64,
    /// Action (network mean).
    pub action: [f32; NUM_ACTIONS],
}

/// Environment-0 log.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Frames at the policy rate.
    pub frames: Vec<Frame>,
}

/// Which preset a policy's observation layout is, and the terms it appends to it (the
/// training config's `obs_extra`): the layout must be a preset, with the default
/// scaling, followed by zero or more further terms with the default scaling.
pub fn obs_space_of(
    policy: &PolicyFile,
) -> Result<(ObsSpace, Vec<ObsTerm>, ActionSpaceKind), EvalError> {
    let action = match policy.meta.action_space {
        ActionSpace::Cpg => ActionSpaceKind::Cpg,
        ActionSpace::JointPd => ActionSpaceKind::JointPd,
    };
    let want = policy.meta.obs_layout().map_err(PolicyError::from)?;
    // no preset is a prefix of another, so at most one matches
    for o in ObsSpace::ALL {
        let preset = obs_layout(o, action);
        let n = preset.terms().len();
        if want.terms().len() < n || want.terms()[..n] != preset.terms()[..] {
            continue;
        }
        let extra = &want.terms()[n..];
        if extra.iter().all(|t| *t == ObsTermSpec::new(t.name)) {
            return Ok((o, extra.iter().map(|t| t.name).collect(), action));
        }
    }
    Err(EvalError::Config(
        "the policy's observation layout is none of full/medium/minimal/minimal_no_contact \
         (optionally followed by obs_extra terms)"
            .into(),
    ))
}

/// The environment config for a policy and a spec, from a base config (the training
/// run's `env` section or the defaults).
pub fn env_config_for(
    policy: &PolicyFile,
    base: &EnvConfig,
    spec: &EvalSpec,
) -> Result<EnvConfig, EvalError> {
    let (obs, obs_extra, action) = obs_space_of(policy)?;
    let mut cfg = base.clone();
    cfg.obs = obs;
    cfg.obs_extra = obs_extra;
    // A training config's critic-only terms: an evaluation has no critic.
    cfg.critic_obs = None;
    // Nor a training aid's random start direction: robots start stepping straight ahead.
    cfg.cpg.init_phi_common = [0.0, 0.0];
    // Nor the training disturbance on ψ.
    cfg.cpg.psi_drift = None;
    cfg.action_space = action;
    cfg.command.vx = [spec.command[0]; 2];
    cfg.command.vy = [spec.command[1]; 2];
    cfg.command.yaw_rate = [spec.command[2]; 2];
    // The command is fixed: a training curriculum's start ranges and zeroed components
    // do not apply.
    cfg.command.curriculum = None;
    cfg.command.zero_prob = [0.0; 3];
    if spec.feedback.is_some() {
        cfg.command.feedback = spec.feedback;
    }
    cfg.command.resample_s = spec.duration_s + 10.0;
    cfg.episode_s = spec.duration_s + 10.0;
    cfg.eval_load_kg = spec.load_kg;
    cfg.randomization.enabled = spec.randomize;
    if let Some(h) = spec.h {
        cfg.cpg.h = [h; 2];
    }
    if let Some(g) = spec.g_c {
        cfg.cpg.g_c = [g; 2];
    }
    if policy.meta.action_space == ActionSpace::Cpg {
        let d = policy.meta.foot_params().d_step;
        if (d - cfg.cpg.d_step).abs() > 1e-9 {
            return Err(EvalError::Config(format!(
                "policy d_step {d} differs from the environment's {}",
                cfg.cpg.d_step
            )));
        }
    }
    cfg.validate()
        .map_err(|e| EvalError::Config(e.to_string()))?;
    if let Some(c) = spec
        .schedule
        .iter()
        .find(|c| !(c.t_s.is_finite() && c.t_s >= 0.0 && c.value.is_finite() && c.value > 0.0))
    {
        return Err(EvalError::Config(format!(
            "change {:?} = {} at t = {} s: need a finite time ≥ 0 and a finite value > 0",
            c.param, c.value, c.t_s
        )));
    }
    if spec.seeds == 0 || !(spec.duration_s > spec.measure_from_s && spec.measure_from_s >= 0.0) {
        return Err(EvalError::Config(
            "need seeds ≥ 1 and 0 ≤ measure_from_s < duration_s".into(),
        ));
    }
    Ok(cfg)
}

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
                Some(c) => cfg.reward.retrack(
                    c,
                    e.state.base_lin_vel,
                    e.state.base_ang_vel,
                    pdt,
                    &mut terms,
                ),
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

/// A one-line human summary row (the table's columns).
pub fn table_header() -> String {
    format!(
        "{:>6} {:>6} {:>6} {:>5} | {:>6} {:>6} {:>6} {:>5} {:>5} {:>6} {:>6} {:>6} {:>5} {:>8} | {}",
        "vx*",
        "vy*",
        "wz*",
        "load",
        "vx",
        "vy",
        "wz",
        "falls",
        "DF",
        "T (s)",
        "h (m)",
        "g (m)",
        "CoT",
        "r/step",
        "φ FR, FL, RR, RL (rad)"
    )
}

/// The row of a result.
pub fn table_row(r: &EvalResult) -> String {
    let c = r.spec.command;
    format!(
        "{:>6.2} {:>6.2} {:>6.2} {:>5.1} | {:>6.3} {:>6.3} {:>6.3} {:>2}/{:<2} {:>5.2} {:>6.3} {:>6.3} {:>6.3} {:>5.2} {:>8.5} | {}",
        c[0],
        c[1],
        c[2],
        r.spec.load_kg,
        r.vx,
        r.vy,
        r.wz,
        r.falls,
        r.spec.seeds,
        r.duty_factor,
        r.period,
        r.body_height,
        r.clearance,
        r.cost_of_transport,
        r.reward.per_step,
        r.phi.map_or_else(
            || "-".to_string(),
            |p| format!("{:+.2} {:+.2} {:+.2} {:+.2}", p[0], p[1], p[2], p[3])
        ) + &r.trim.map_or_else(String::new, |b| format!(
            " | trim {:+.3} {:+.3} {:+.3}",
            b[0], b[1], b[2]
        ))
    )
}

fn add_json_channel<W: std::io::Write + std::io::Seek>(
    w: &mut Writer<W>,
    topic: &str,
    schema_name: &str,
    schema: serde_json::Value,
) -> Result<u16, EvalError> {
    let sid = w.add_schema(schema_name, "jsonschema", schema.to_string().as_bytes())?;
    Ok(w.add_channel(sid, topic, "json", &BTreeMap::new())?)
}

/// Write environment 0's episode as MCAP: `/tf` (`foxglove.FrameTransforms`, world →
/// base), `/joint_states`, `/cpg`, `/foot` (measured and desired hip-frame feet).
pub fn write_mcap(rec: &Recording, path: &Path) -> Result<(), EvalError> {
    let mut w = Writer::with_options(
        BufWriter::new(File::create(path)?),
        WriteOptions::new().profile("cpgrl"),
    )?;
    let tf_schema = serde_json::json!({
        "title": "foxglove.FrameTransforms", "type": "object",
        "properties": {"transforms": {"type": "array", "items": {"type": "object",
            "properties": {
                "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
                "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
                "translation": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}},
                "rotation": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}}
            }}}}
    });
    let generic = |title: &str| serde_json::json!({"title": title, "type": "object"});
    let tf = add_json_channel(&mut w, "/tf", "foxglove.FrameTransforms", tf_schema)?;
    let js = add_json_channel(
        &mut w,
        "/joint_states",
        "cpgrl.JointStates",
        generic("cpgrl.JointStates"),
    )?;
    let cpg = add_json_channel(&mut w, "/cpg", "cpgrl.CpgState", generic("cpgrl.CpgState"))?;
    let foot = add_json_channel(
        &mut w,
        "/foot",
        "cpgrl.FootTargets",
        generic("cpgrl.FootTargets"),
    )?;
    for (seq, f) in rec.frames.iter().enumerate() {
        let ns = (f.t * 1e9) as u64;
        let stamp = serde_json::json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000});
        let msgs = [
            (
                tf,
                serde_json::json!({"transforms": [{
                    "timestamp": stamp, "parent_frame_id": "world", "child_frame_id": "base",
                    "translation": {"x": f.base_pos[0], "y": f.base_pos[1], "z": f.base_pos[2]},
                    "rotation": {"x": f.base_quat[1], "y": f.base_quat[2], "z": f.base_quat[3], "w": f.base_quat[0]}
                }]}),
            ),
            (
                js,
                serde_json::json!({"name": deploy::model::JOINT_NAMES, "position": f.q,
                    "velocity": f.dq, "effort": f.tau}),
            ),
            (
                cpg,
                serde_json::json!({"r": f.r, "theta": f.theta, "phi": f.phi, "h": f.h,
                    "g_c": f.g_c, "contact": f.contact, "action": f.action,
                    "base_lin_vel": f.base_lin_vel}),
            ),
            (
                foot,
                serde_json::json!({"measured": f.foot_hip, "desired": f.foot_des}),
            ),
        ];
        for (ch, m) in msgs {
            w.write_to_known_channel(
                &MessageHeader {
                    channel_id: ch,
                    sequence: seq as u32,
                    log_time: ns,
                    publish_time: ns,
                },
                m.to_string().as_bytes(),
            )?;
        }
    }
    w.finish()?;
    Ok(())
}

fn perr<E: std::fmt::Display>(e: E) -> EvalError {
    EvalError::Plot(e.to_string())
}

/// The legend box every plot here uses.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), EvalError> {
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(perr)
}

const LEG_NAMES: [&str; NUM_LEGS] = ["FR", "FL", "RR", "RL"];
const LEG_COLORS: [RGBColor; NUM_LEGS] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
];

/// Fig. 4: CPG amplitude r and phase θ of each leg over `[t0, t0 + 1 s]`.
pub fn plot_cpg(rec: &Recording, t0: f64, path: &Path) -> Result<(), EvalError> {
    let frames: Vec<&Frame> = rec
        .frames
        .iter()
        .filter(|f| f.t >= t0 && f.t <= t0 + 1.0)
        .collect();
    if frames.is_empty() {
        return Err(EvalError::Plot(format!("no frames in [{t0}, {t0} + 1 s]")));
    }
    let root = BitMapBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let areas = root.split_evenly((2, 1));
    let t_end = frames.last().map_or(t0 + 1.0, |f| f.t);
    type Get = fn(&Frame, usize) -> f64;
    let series: [(&str, Get, (f64, f64)); 2] = [
        ("CPG amplitude r", |f, l| f.r[l], (0.9, 2.1)),
        (
            "CPG phase θ (rad)",
            |f, l| f.theta[l],
            (0.0, std::f64::consts::TAU),
        ),
    ];
    for (area, (name, get, (lo, hi))) in areas.iter().zip(series) {
        let mut chart = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 22))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(t0..t_end, lo..hi)
            .map_err(perr)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .draw()
            .map_err(perr)?;
        for l in 0..NUM_LEGS {
            chart
                .draw_series(LineSeries::new(
                    frames.iter().map(|f| (f.t, get(f, l))),
                    LEG_COLORS[l].stroke_width(2),
                ))
                .map_err(perr)?
                .label(LEG_NAMES[l])
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], LEG_COLORS[l].stroke_width(2))
                });
        }
        draw_legend(&mut chart)?;
    }
    root.present().map_err(perr)?;
    Ok(())
}

/// Fig. 5: foot trajectories in the leg (hip) frame, x–z plane, measured (solid) and the
/// CPG's desired trajectory (dotted), over `[t0, t0 + span]`.
pub fn plot_foot_xz(rec: &Recording, t0: f64, span: f64, path: &Path) -> Result<(), EvalError> {
    let frames: Vec<&Frame> = rec
        .frames
        .iter()
        .filter(|f| f.t >= t0 && f.t <= t0 + span)
        .collect();
    if frames.is_empty() {
        return Err(EvalError::Plot(format!(
            "no frames in [{t0}, {t0} + {span} s]"
        )));
    }
    let root = BitMapBackend::new(path, (1000, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let areas = root.split_evenly((2, 2));
    for (l, area) in areas.iter().enumerate() {
        let pts = |des: bool| -> Vec<(f64, f64)> {
            frames
                .iter()
                .map(|f| {
                    let p = if des { f.foot_des[l] } else { f.foot_hip[l] };
                    (p[0], p[2])
                })
                .collect()
        };
        let (meas, des) = (pts(false), pts(true));
        let xs = meas.iter().chain(&des).map(|p| p.0);
        let zs = meas.iter().chain(&des).map(|p| p.1);
        let (xlo, xhi) = xs.fold((-0.1f64, 0.1f64), |(a, b), x| (a.min(x), b.max(x)));
        let (zlo, zhi) = zs.fold((-0.35f64, -0.15f64), |(a, b), z| (a.min(z), b.max(z)));
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("{} foot, hip frame", LEG_NAMES[l]),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(xlo - 0.01..xhi + 0.01, zlo - 0.01..zhi + 0.01)
            .map_err(perr)?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("z (m)")
            .draw()
            .map_err(perr)?;
        chart
            .draw_series(LineSeries::new(meas, LEG_COLORS[l].stroke_width(2)))
            .map_err(perr)?
            .label("measured")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], LEG_COLORS[l].stroke_width(2))
            });
        chart
            .draw_series(
                des.iter()
                    .map(|&(x, z)| Circle::new((x, z), 1, BLACK.filled())),
            )
            .map_err(perr)?
            .label("CPG desired (dotted)")
            .legend(|(x, y)| Circle::new((x + 10, y), 2, BLACK.filled()));
        draw_legend(&mut chart)?;
    }
    root.present().map_err(perr)?;
    Ok(())
}

/// One named load sweep: (load kg, vx, falls) per point.
pub type LoadSeries = (String, Vec<(f64, f64, usize)>);

/// Fig. 6: mean forward velocity against added load, one series per named sweep; a fallen
/// point (every seed fell) is drawn at 0 with a cross.
pub fn plot_load_sweep(
    series: &[LoadSeries],
    command_vx: f64,
    path: &Path,
) -> Result<(), EvalError> {
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let max_load = series
        .iter()
        .flat_map(|(_, v)| v.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    let mut chart = ChartBuilder::on(&root)
        .caption("Mean forward velocity vs added load", ("sans-serif", 22))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..max_load, -0.1..(command_vx * 1.5).max(0.2))
        .map_err(perr)?;
    chart
        .configure_mesh()
        .x_desc("added load (kg)")
        .y_desc("vx (m/s)")
        .draw()
        .map_err(perr)?;
    chart
        .draw_series(LineSeries::new(
            [(0.0, command_vx), (max_load, command_vx)],
            BLACK.stroke_width(1),
        ))
        .map_err(perr)?
        .label("command");
    for (k, (name, pts)) in series.iter().enumerate() {
        let color = LEG_COLORS[k % LEG_COLORS.len()];
        let v: Vec<(f64, f64)> = pts
            .iter()
            .map(|&(l, vx, _)| (l, if vx.is_finite() { vx } else { 0.0 }))
            .collect();
        chart
            .draw_series(LineSeries::new(v.clone(), color.stroke_width(2)))
            .map_err(perr)?
            .label(name.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        chart
            .draw_series(pts.iter().zip(&v).map(|(&(_, vx, _), &(l, y))| {
                if vx.is_finite() {
                    EmptyElement::at((l, y)) + Circle::new((0, 0), 3, color.filled())
                } else {
                    EmptyElement::at((l, y)) + Circle::new((0, 0), 5, color.stroke_width(2))
                }
            }))
            .map_err(perr)?;
    }
    draw_legend(&mut chart)?;
    root.present().map_err(perr)?;
    Ok(())
}

/// A policy whose network outputs 0 everywhere: for CPG-RL the mid-range setpoints
/// (μ 1.5, ω 2.25 Hz, ψ 0), which trot forward open-loop — a baseline and a test fixture.
pub fn zero_policy(meta: deploy::policy::PolicyMeta, obs_dim: usize) -> PolicyFile {
    constant_policy(meta, obs_dim, [0.0; NUM_ACTIONS])
}

/// A policy whose network outputs `output` whatever it observes (an open-loop gait: for
/// CPG-RL, `CpgActionMap::unmap` of the setpoints to hold).
pub fn constant_policy(
    meta: deploy::policy::PolicyMeta,
    obs_dim: usize,
    output: [f32; NUM_ACTIONS],
) -> PolicyFile {
    let hidden = 8;
    PolicyFile {
        meta,
        layers: vec![
            (vec![0.0; hidden * obs_dim], vec![0.0; hidden]),
            (vec![0.0; NUM_ACTIONS * hidden], output.to_vec()),
        ],
        obs_mean: vec![0.0; obs_dim],
        obs_std: vec![1.0; obs_dim],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn obs_space_is_recognised() {
        for o in ObsSpace::ALL {
            let layout = obs_layout(o, ActionSpaceKind::Cpg);
            let meta = deploy::policy::PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
            let p = zero_policy(meta, layout.dim());
            assert_eq!(obs_space_of(&p).expect("known").0, o);
        }
        // a preset followed by obs_extra terms: both recovered
        let mut terms = obs_layout(ObsSpace::Full, ActionSpaceKind::Cpg)
            .terms()
            .to_vec();
        terms.push(ObsTermSpec::new(ObsTerm::CpgPhiSin));
        terms.push(ObsTermSpec::new(ObsTerm::CpgPhiCos));
        let dim = terms.iter().map(|t| t.dim).sum();
        let p = zero_policy(
            deploy::policy::PolicyMeta::a1(ActionSpace::Cpg, terms.clone()),
            dim,
        );
        let (o, extra, _) = obs_space_of(&p).expect("full + extras");
        assert_eq!(o, ObsSpace::Full);
        assert_eq!(extra, vec![ObsTerm::CpgPhiSin, ObsTerm::CpgPhiCos]);
        let e = env_config_for(&p, &EnvConfig::default(), &EvalSpec::default()).unwrap();
        assert_eq!(actor::env::policy_layout(&e).terms(), &terms[..]);
        // a preset's term in the wrong place is none of the layouts
        terms.swap(0, 1);
        let p = zero_policy(deploy::policy::PolicyMeta::a1(ActionSpace::Cpg, terms), dim);
        assert!(obs_space_of(&p).is_err());
    }
}

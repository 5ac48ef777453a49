//! The CPG-RL environment (paper §III) for a batch of A1s sharing one rapier world.
//!
//! One [`EnvBatch`] owns one [`Sim`] holding N robots (one world with many robots is
//! cheaper per robot than one world each; `docs/sim_choice.md`) and is stepped by one
//! thread. Per policy step (100 Hz) each environment maps its action through the deploy
//! controller, then for `decimation` physics steps (1 kHz) runs the controller tick
//! (CPG → foot → IK) and the joint PD, exactly as the robot does; then it reads the state,
//! computes the reward terms, checks termination / time-out and builds the observation
//! from the deploy crate's layout. Finished environments reset automatically.
//!
//! Reset samples everything per episode in one place ([`EnvBatch::reset_env`]): h, g_c,
//! g_p, the CPG initial state, the command, and (when enabled) friction, limb masses,
//! added base mass. Every environment has its own RNG seeded from (seed, global index), so
//! a seed reproduces a rollout bit for bit for a given batch layout.

// The observation layouts are functions of the config alone and live with it.
pub use crate::config::{critic_only_terms, obs_layout, policy_layout, row_layout};
use crate::config::{ActionSpaceKind, CommandConfig, EnvConfig, InitPhase, Range};
use crate::reward::{RewardInput, MAX_TERMS};
use crate::robot::RobotModel;
use crate::sim::{BasePose, RobotState as SimState, Sim};
use deploy::action::{CpgActionMap, JointPdActionMap, NUM_ACTIONS};
use deploy::controller::{ActionMapping, Controller, ControllerConfig};
use deploy::feedback::CommandFeedback;
use deploy::foot::FootParams;
use deploy::model::{LegGeometry, NOMINAL_JOINT_POS};
use deploy::obs::{ObsInput, ObsLayout};
use deploy::state::RobotState;
use deploy::{NUM_JOINTS, NUM_LEGS};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::{PI, TAU};
use std::sync::Arc;

/// Statistics of one finished episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeInfo {
    /// Global environment index.
    pub env: usize,
    /// Sum of rewards.
    pub ret: f64,
    /// Length in policy steps.
    pub len: u64,
    /// Sum of each reward term.
    pub terms: [f64; MAX_TERMS],
    /// Mean |vx* − vx| over the episode (m/s).
    pub vx_error: f64,
    /// Ended by termination (fall) rather than time-out.
    pub terminated: bool,
}

/// What one environment samples per episode (kept for inspection and tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeParams {
    /// Foot mapping (h, g_c, g_p sampled).
    pub foot: FootParams,
    /// Foot friction coefficient.
    pub friction: f64,
    /// Limb mass scale.
    pub limb_mass_scale: f64,
    /// Added trunk mass (kg), randomization plus evaluation load.
    pub added_base_mass: f64,
}

/// Per-environment bookkeeping.
#[derive(Debug, Clone)]
pub struct EnvState {
    /// The deploy controller of this robot.
    pub ctrl: Controller,
    /// RNG of this environment.
    pub rng: ChaCha8Rng,
    /// Current command (vx, vy, yaw rate).
    pub command: [f64; 3],
    /// Policy steps since the episode start.
    pub step: u64,
    /// Episode parameters.
    pub params: EpisodeParams,
    /// Last robot state (deploy view).
    pub state: RobotState,
    /// Last simulator state (with ground truth: position, contacts of all links).
    pub sim_state: SimState,
    ret: f64,
    term_sums: [f64; MAX_TERMS],
    vx_err_sum: f64,
    prev_joint_vel: [f64; NUM_JOINTS],
    prev_action: [f32; NUM_ACTIONS],
    air_time: [f64; NUM_LEGS],
    last_torque: [f64; NUM_JOINTS],
    /// Policy steps until the next push.
    push_countdown: u64,
    /// The ψ disturbance now (Hz; `cpg.psi_drift`, 0 without it).
    pub psi_drift: f64,
    /// The outer integral loop on the command (`command.feedback`; None without it).
    pub feedback: Option<CommandFeedback>,
    /// The velocities the tracking terms score (`track_filter_s`): `[vx, vy, ωz]`,
    /// low-passed, or the last instantaneous ones when the filter is off.
    pub tracked_vel: [f64; 3],
}

impl EnvState {
    /// The base velocities the reward scores: vx, vy and ωz from [`Self::tracked_vel`]
    /// (the tracking filter), vz and the roll and pitch rates as they are.
    pub fn reward_velocities(&self) -> ([f64; 3], [f64; 3]) {
        let (v, w) = (self.state.base_lin_vel, self.state.base_ang_vel);
        let [tx, ty, tw] = self.tracked_vel;
        ([tx, ty, v[2]], [w[0], w[1], tw])
    }

    /// The command the policy sees: the drawn command plus the feedback loop's trim
    /// (the drawn command itself without `command.feedback`).
    pub fn policy_command(&self) -> [f64; 3] {
        match &self.feedback {
            Some(f) => f.policy_command(self.command),
            None => self.command,
        }
    }
}

/// Output buffers of one step for a range of environments (flat, row-major).
pub struct StepOut<'a> {
    /// Observations after the step (after auto-reset for finished envs), n × obs_dim.
    pub obs: &'a mut [f32],
    /// Rewards, n.
    pub reward: &'a mut [f32],
    /// 1 where the episode ended by termination, n.
    pub terminated: &'a mut [u8],
    /// 1 where the episode ended by time-out, n.
    pub truncated: &'a mut [u8],
    /// Observation before the auto-reset (valid where truncated or terminated), n × obs_dim.
    pub final_obs: &'a mut [f32],
    /// Weighted reward terms, n × MAX_TERMS.
    pub terms: &'a mut [f32],
}

/// Owned output buffers for `n` environments (flat, row-major).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepBuffers {
    /// Observations, n × obs_dim.
    pub obs: Vec<f32>,
    /// Rewards, n.
    pub reward: Vec<f32>,
    /// Termination flags, n.
    pub terminated: Vec<u8>,
    /// Time-out flags, n.
    pub truncated: Vec<u8>,
    /// Observation before reset, valid where an episode ended, n × obs_dim.
    pub final_obs: Vec<f32>,
    /// Weighted reward terms, n × MAX_TERMS.
    pub terms: Vec<f32>,
}

impl StepBuffers {
    /// Zeroed buffers for `n` environments with observations of `obs_dim`.
    pub fn new(n: usize, obs_dim: usize) -> Self {
        Self {
            obs: vec![0.0; n * obs_dim],
            reward: vec![0.0; n],
            terminated: vec![0; n],
            truncated: vec![0; n],
            final_obs: vec![0.0; n * obs_dim],
            terms: vec![0.0; n * MAX_TERMS],
        }
    }

    /// Borrow all buffers as a [`StepOut`].
    pub fn out(&mut self) -> StepOut<'_> {
        StepOut {
            obs: &mut self.obs,
            reward: &mut self.reward,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            final_obs: &mut self.final_obs,
            terms: &mut self.terms,
        }
    }
}

/// N environments in one rapier world.
pub struct EnvBatch {
    /// The world.
    pub sim: Sim,
    /// Per-environment state.
    pub envs: Vec<EnvState>,
    cfg: Arc<EnvConfig>,
    layout: ObsLayout,
    row_layout: ObsLayout,
    first_index: usize,
    max_steps: u64,
    resample_steps: u64,
    push_steps: u64,
    /// Weight of a new sample in the tracking filter, `1 − e^(−Δt/τ)` (1: no filter).
    track_alpha: f64,
    /// The policy version acting (the command curriculum's clock).
    policy_version: u64,
    /// Non-finite states seen (each terminates its episode).
    pub nonfinite_states: u64,
}

/// One step of the tracking filter: `y + α·(x − y)` per component, exactly `x` when
/// `α = 1` (no filter).
pub fn track_filter(y: [f64; 3], x: [f64; 3], alpha: f64) -> [f64; 3] {
    if alpha >= 1.0 {
        x
    } else {
        std::array::from_fn(|k| y[k] + alpha * (x[k] - y[k]))
    }
}

fn uniform(rng: &mut ChaCha8Rng, r: Range) -> f64 {
    if r[1] > r[0] {
        rng.random_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

/// One (vx*, vy*, ωz*) draw: each component from its range at policy version `version`,
/// or exactly 0 with its `zero_prob` (the Bernoulli is drawn only when that probability
/// is positive, so a config without `zero_prob` consumes the same random numbers as
/// before the option existed).
pub fn draw_command(cfg: &CommandConfig, version: u64, rng: &mut ChaCha8Rng) -> [f64; 3] {
    let ranges = cfg.ranges_at(version);
    std::array::from_fn(|k| {
        let v = uniform(rng, ranges[k]);
        let p = cfg.zero_prob[k];
        if p > 0.0 && rng.random_bool(p.min(1.0)) {
            0.0
        } else {
            v
        }
    })
}

fn to_deploy_state(s: &SimState, tau: &[f64; NUM_JOINTS]) -> RobotState {
    RobotState {
        base_quat: s.base_quat,
        base_lin_vel: s.base_lin_vel,
        base_ang_vel: s.base_ang_vel,
        joint_pos: s.joint_pos,
        joint_vel: s.joint_vel,
        joint_tau: *tau,
        foot_contact: s.foot_contact,
    }
}

impl EnvBatch {
    /// Build `n` environments with global indices `first_index..first_index + n`.
    pub fn new(
        cfg: Arc<EnvConfig>,
        model: Arc<RobotModel>,
        n: usize,
        first_index: usize,
        seed: u64,
    ) -> Self {
        let sim = Sim::new(model, cfg.sim.clone(), n);
        let mapping = match cfg.action_space {
            ActionSpaceKind::Cpg => ActionMapping::Cpg(CpgActionMap::PAPER),
            ActionSpaceKind::JointPd => ActionMapping::JointPd(JointPdActionMap {
                scale: cfg.joint_pd_scale,
                ..JointPdActionMap::PAPER
            }),
        };
        let ctrl_cfg = ControllerConfig {
            a: cfg.cpg.a,
            foot: FootParams {
                d_step: cfg.cpg.d_step,
                ..FootParams::DEFAULT
            },
            gains: cfg.gains,
            geom: LegGeometry::a1(),
            mapping,
        };
        let envs = (0..n)
            .map(|i| EnvState {
                ctrl: Controller::new(ctrl_cfg),
                rng: ChaCha8Rng::seed_from_u64(
                    seed ^ ((first_index + i) as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                ),
                command: [0.0; 3],
                feedback: cfg.command.feedback.map(CommandFeedback::new),
                tracked_vel: [0.0; 3],
                step: 0,
                params: EpisodeParams {
                    foot: ctrl_cfg.foot,
                    friction: cfg.friction,
                    limb_mass_scale: 1.0,
                    added_base_mass: 0.0,
                },
                state: RobotState::default(),
                sim_state: SimState::default(),
                ret: 0.0,
                term_sums: [0.0; MAX_TERMS],
                vx_err_sum: 0.0,
                prev_joint_vel: [0.0; NUM_JOINTS],
                prev_action: [0.0; NUM_ACTIONS],
                air_time: [0.0; NUM_LEGS],
                last_torque: [0.0; NUM_JOINTS],
                push_countdown: 0,
                psi_drift: 0.0,
            })
            .collect();
        let layout = policy_layout(&cfg);
        let row_layout = row_layout(&cfg);
        let pdt = cfg.policy_dt();
        let max_steps = cfg.max_episode_steps();
        let resample_steps = ((cfg.command.resample_s / pdt).round() as u64).max(1);
        let push_steps = if cfg.randomization.enabled && cfg.randomization.push_interval_s > 0.0 {
            ((cfg.randomization.push_interval_s / pdt).round() as u64).max(1)
        } else {
            0
        };
        let track_alpha = if cfg.track_filter_s > 0.0 {
            1.0 - (-pdt / cfg.track_filter_s).exp()
        } else {
            1.0
        };
        let mut b = Self {
            sim,
            envs,
            cfg,
            layout,
            row_layout,
            first_index,
            max_steps,
            resample_steps,
            push_steps,
            track_alpha,
            policy_version: 0,
            nonfinite_states: 0,
        };
        for i in 0..n {
            b.reset_env(i);
        }
        b
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// True when the batch holds no environment.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The policy's observation layout (what a policy file of this environment declares).
    pub fn layout(&self) -> &ObsLayout {
        &self.layout
    }

    /// Observation row width (what the critic sees; the policy reads the first
    /// [`Self::policy_obs_dim`] values).
    pub fn obs_dim(&self) -> usize {
        self.row_layout.dim()
    }

    /// The policy's observation dimension (a prefix of every row).
    pub fn policy_obs_dim(&self) -> usize {
        self.layout.dim()
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// Episode length in policy steps.
    pub fn max_steps(&self) -> u64 {
        self.max_steps
    }

    /// Start every episode at a random step (rsl_rl's staggered episode lengths), so the
    /// batch does not reset in lockstep.
    pub fn stagger_episodes(&mut self) {
        let max = self.max_steps;
        for e in &mut self.envs {
            e.step = e.rng.random_range(0..max);
        }
    }

    /// Tell the batch which policy version acts from now on: commands drawn after this
    /// come from `command.ranges_at(version)` (the curriculum; no effect without one).
    pub fn set_policy_version(&mut self, version: u64) {
        self.policy_version = version;
    }

    fn sample_command(&mut self, i: usize) {
        let e = &mut self.envs[i];
        e.command = draw_command(&self.cfg.command, self.policy_version, &mut e.rng);
        if let Some(f) = &mut e.feedback {
            f.reset();
        }
    }

    /// Reset environment `i`: sample the episode parameters, place the robot at the pose
    /// of its initial joint targets, clear the bookkeeping.
    pub fn reset_env(&mut self, i: usize) {
        let cfg = self.cfg.clone();
        let e = &mut self.envs[i];
        // Foot mapping: h, g_c, g_p per episode, with the guard h − g_c ≥ min; a share
        // `nominal_prob` of episodes at the nominal h, g_c (no draw when it is 0).
        let nominal = cfg.cpg.nominal_prob > 0.0 && e.rng.random_bool(cfg.cpg.nominal_prob);
        let (h, g_c) = if nominal {
            (cfg.cpg.nominal_h_g_c[0], cfg.cpg.nominal_h_g_c[1])
        } else {
            let h = uniform(&mut e.rng, cfg.cpg.h);
            let mut g_c = uniform(&mut e.rng, cfg.cpg.g_c);
            if h - g_c < cfg.cpg.min_h_minus_g_c {
                g_c = (h - cfg.cpg.min_h_minus_g_c).max(cfg.cpg.g_c[0]).min(g_c);
            }
            (h, g_c)
        };
        let g_p = uniform(&mut e.rng, cfg.cpg.g_p);
        let foot = FootParams {
            d_step: cfg.cpg.d_step,
            h,
            g_c,
            g_p,
        };
        let rnd = cfg.randomization;
        let (friction, limb, added) = if rnd.enabled {
            (
                uniform(&mut e.rng, rnd.friction),
                uniform(&mut e.rng, rnd.limb_mass_scale),
                uniform(&mut e.rng, rnd.added_base_mass),
            )
        } else {
            (cfg.friction, 1.0, 0.0)
        };
        e.params = EpisodeParams {
            foot,
            friction,
            limb_mass_scale: limb,
            added_base_mass: added + cfg.eval_load_kg,
        };
        e.ctrl.config.foot = foot;
        // Oscillators: r, θ, φ.
        let r: [f64; NUM_LEGS] = std::array::from_fn(|_| uniform(&mut e.rng, cfg.cpg.init_r));
        let theta: [f64; NUM_LEGS] = match cfg.cpg.init_phase {
            InitPhase::Random => std::array::from_fn(|_| e.rng.random_range(0.0..TAU)),
            InitPhase::Trot => {
                let t0 = e.rng.random_range(0.0..TAU);
                [t0, t0 + PI, t0 + PI, t0]
            }
        };
        let phi_common = uniform(&mut e.rng, cfg.cpg.init_phi_common);
        let phi: [f64; NUM_LEGS] =
            std::array::from_fn(|_| phi_common + uniform(&mut e.rng, cfg.cpg.init_phi));
        // Drawn only when configured, so configs without it keep their random streams.
        e.psi_drift = match cfg.cpg.active_psi_drift() {
            Some(d) => {
                let z: f64 = StandardNormal.sample(&mut e.rng);
                d.sigma_hz * z
            }
            None => 0.0,
        };
        if let Some(cpg) = e.ctrl.cpg_mut() {
            cpg.set_setpoints(deploy::cpg::CpgSetpoints::STAND);
            cpg.reset(r, theta, phi);
        }
        e.ctrl.reset_episode();
        let q0 = match cfg.action_space {
            ActionSpaceKind::Cpg => *e.ctrl.q_des(),
            ActionSpaceKind::JointPd => NOMINAL_JOINT_POS,
        };
        // Trunk height so that the lowest foot just touches the ground.
        let kin = *e.ctrl.kinematics();
        let lowest = (0..NUM_LEGS)
            .map(|leg| kin.fk_trunk(leg, [q0[3 * leg], q0[3 * leg + 1], q0[3 * leg + 2]])[2])
            .fold(f64::INFINITY, f64::min);
        let z = -lowest + kin.geom.foot_radius + cfg.spawn_clearance;
        self.sim
            .reset_robot(i, &BasePose::upright(z), &q0, &[0.0; NUM_JOINTS]);
        self.sim.set_foot_friction(i, [friction; NUM_LEGS]);
        self.sim.set_limb_mass_scale(i, limb);
        self.sim.set_trunk_added_mass(i, e.params.added_base_mass);
        let e = &mut self.envs[i];
        e.step = 0;
        e.ret = 0.0;
        e.term_sums = [0.0; MAX_TERMS];
        e.vx_err_sum = 0.0;
        e.prev_joint_vel = [0.0; NUM_JOINTS];
        e.prev_action = [0.0; NUM_ACTIONS];
        e.air_time = [0.0; NUM_LEGS];
        e.last_torque = [0.0; NUM_JOINTS];
        e.tracked_vel = [0.0; 3];
        e.push_countdown = self.push_steps;
        let mut s = self.sim.robot_state(i);
        // Contacts are only known after the next physics step; the robot spawns in the air.
        s.foot_contact = [false; NUM_LEGS];
        s.trunk_contact = false;
        s.thigh_contact = [false; NUM_LEGS];
        s.calf_contact = [false; NUM_LEGS];
        let e = &mut self.envs[i];
        e.sim_state = s;
        e.state = to_deploy_state(&s, &e.last_torque);
        self.sample_command(i);
    }

    /// Write the current observation of every environment into `obs` (n × obs_dim).
    pub fn observe_all(&self, obs: &mut [f32]) {
        let d = self.obs_dim();
        for (i, o) in obs.chunks_exact_mut(d).enumerate() {
            self.observe(i, o);
        }
    }

    /// Write the current observation of environment `i`.
    pub fn observe(&self, i: usize, out: &mut [f32]) {
        let e = &self.envs[i];
        let inp = ObsInput {
            robot: &e.state,
            cpg: e.ctrl.cpg_state(),
            command: e.policy_command(),
            last_action: e.ctrl.last_action(),
            nominal_joint_pos: &NOMINAL_JOINT_POS,
            foot_h_gc: [e.ctrl.config.foot.h, e.ctrl.config.foot.g_c],
        };
        // The layout was validated and the buffer is sized from it.
        let _ = self.row_layout.build(&inp, out);
    }

    /// Advance all environments by one policy step with `actions` (n × 12). Finished
    /// environments are reset; their episode statistics are appended to `episodes`.
    pub fn step(&mut self, actions: &[f32], out: StepOut<'_>, episodes: &mut Vec<EpisodeInfo>) {
        let n = self.len();
        let d = self.obs_dim();
        debug_assert_eq!(actions.len(), n * NUM_ACTIONS);
        for (i, e) in self.envs.iter_mut().enumerate() {
            let a: &[f32; NUM_ACTIONS] = actions[i * NUM_ACTIONS..(i + 1) * NUM_ACTIONS]
                .try_into()
                .expect("12 actions");
            e.ctrl.apply_action(a);
        }
        if let Some(d) = self.cfg.cpg.active_psi_drift() {
            let (decay, innovation) = d.coefficients(self.cfg.policy_dt());
            for e in &mut self.envs {
                let drift = e.psi_drift;
                if let Some(cpg) = e.ctrl.cpg_mut() {
                    let mut sp = cpg.setpoints;
                    for psi in &mut sp.psi_hz {
                        *psi += drift;
                    }
                    cpg.set_setpoints(sp);
                }
                let z: f64 = StandardNormal.sample(&mut e.rng);
                e.psi_drift = decay * drift + innovation * z;
            }
        }
        // Pushes: a horizontal velocity change in a random direction.
        if self.push_steps > 0 {
            for i in 0..n {
                let e = &mut self.envs[i];
                e.push_countdown = e.push_countdown.saturating_sub(1);
                if e.push_countdown == 0 {
                    e.push_countdown = self.push_steps;
                    let mag = e.rng.random_range(0.0..=self.cfg.randomization.push_max);
                    let ang = e.rng.random_range(0.0..TAU);
                    self.sim.push(i, [mag * ang.cos(), mag * ang.sin(), 0.0]);
                }
            }
        }
        let dt = self.cfg.sim.dt;
        for _ in 0..self.cfg.decimation {
            for (i, e) in self.envs.iter_mut().enumerate() {
                let (q, qd) = self.sim.joint_state(i);
                e.ctrl.tick(dt);
                e.state.joint_pos = q;
                e.state.joint_vel = qd;
                let tau = e.ctrl.torques(&e.state);
                e.last_torque = tau;
                self.sim.set_joint_torques(i, &tau);
            }
            self.sim.step();
        }
        let pdt = self.cfg.policy_dt();
        let mut terms = [0.0f64; MAX_TERMS];
        for i in 0..n {
            let s = self.sim.robot_state(i);
            let e = &mut self.envs[i];
            e.sim_state = s;
            e.state = to_deploy_state(&s, &e.last_torque);
            let finite = e.state.is_finite();
            let mut first_contact = [false; NUM_LEGS];
            let mut air = [0.0; NUM_LEGS];
            for l in 0..NUM_LEGS {
                if s.foot_contact[l] {
                    first_contact[l] = e.air_time[l] > 0.0;
                    air[l] = e.air_time[l];
                    e.air_time[l] = 0.0;
                } else {
                    e.air_time[l] += pdt;
                }
            }
            let collisions = s
                .thigh_contact
                .iter()
                .chain(&s.calf_contact)
                .filter(|c| **c)
                .count();
            let (v, w) = (e.state.base_lin_vel, e.state.base_ang_vel);
            e.tracked_vel = track_filter(e.tracked_vel, [v[0], v[1], w[2]], self.track_alpha);
            let (lin_vel, ang_vel) = e.reward_velocities();
            let inp = RewardInput {
                command: e.command,
                lin_vel,
                ang_vel,
                projected_gravity: e.state.projected_gravity(),
                base_height: s.base_pos[2],
                torque: &e.last_torque,
                joint_vel: &e.state.joint_vel,
                prev_joint_vel: &e.prev_joint_vel,
                joint_pos: &e.state.joint_pos,
                action: e.ctrl.last_action(),
                prev_action: &e.prev_action,
                collisions,
                first_contact,
                air_time: air,
                dt: pdt,
            };
            let mut r = self.cfg.reward.compute(&inp, &mut terms);
            if !r.is_finite() {
                r = 0.0;
            }
            e.ret += r;
            for (acc, t) in e.term_sums.iter_mut().zip(&terms) {
                *acc += t;
            }
            e.vx_err_sum += (e.command[0] - e.state.base_lin_vel[0]).abs();
            if let Some(f) = &mut e.feedback {
                let (v, w) = (e.state.base_lin_vel, e.state.base_ang_vel);
                f.update(e.command, [v[0], v[1], w[2]], pdt);
            }
            e.prev_joint_vel = e.state.joint_vel;
            e.prev_action = *e.ctrl.last_action();
            e.step += 1;
            let terminated = !finite || s.trunk_contact || s.thigh_contact.iter().any(|c| *c);
            let truncated = !terminated && e.step >= self.max_steps;
            if !finite {
                self.nonfinite_states += 1;
            }
            out.reward[i] = r as f32;
            out.terminated[i] = terminated as u8;
            out.truncated[i] = truncated as u8;
            for (o, t) in out.terms[i * MAX_TERMS..(i + 1) * MAX_TERMS]
                .iter_mut()
                .zip(&terms)
            {
                *o = *t as f32;
            }
            if terminated || truncated {
                let len = e.step;
                episodes.push(EpisodeInfo {
                    env: self.first_index + i,
                    ret: e.ret,
                    len,
                    terms: e.term_sums,
                    vx_error: e.vx_err_sum / len.max(1) as f64,
                    terminated,
                });
                self.observe(i, &mut out.final_obs[i * d..(i + 1) * d]);
                self.reset_env(i);
            } else if self.envs[i].step.is_multiple_of(self.resample_steps) {
                self.sample_command(i);
            }
            self.observe(i, &mut out.obs[i * d..(i + 1) * d]);
        }
    }
}

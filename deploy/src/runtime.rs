//! The robot loop: a 1 kHz I/O + control thread and a 100 Hz policy thread.
//!
//! **1 kHz tick** ([`Runtime::tick_at`], run by [`Runtime::run`] on the caller's thread):
//! read the newest LowState (`driver.try_recv`, non-blocking), fill the
//! [`RobotState`] (IMU, joints, contacts from foot force, base velocity from the
//! [`Estimator`]), poll the operator's [`CommandSource`], then by mode:
//! Passive/Damping → Kp 0, Kd > 0; StandUp → ramp from the measured pose to the standing
//! pose; Policy → apply the newest policy output ([`Controller::apply_action`]) and
//! [`Controller::tick`] (CPG → foot → IK, the exact code the actors run). The
//! [`Safety`] checks run on the targets about to be sent; the command goes out with the
//! policy file's Kp/Kd (the motor boards run the PD). The tick neither allocates nor
//! blocks: the driver socket is non-blocking, the policy exchange uses `try_lock` on
//! small `Copy` slots, the log uses a bounded `try_send` (tested with a counting
//! allocator in `deploy/tests/runtime_noalloc.rs`). Tracing is only emitted on
//! transitions (rare events).
//!
//! **Policy step** ([`PolicyWorker::step`], every 1/policy_hz on its own thread): copy the
//! newest input snapshot, build the observation from the policy file's layout, run
//! [`Mlp::act`], publish the output with a sequence number. A NaN/Inf in the observation
//! or the action is reported with the output and faults the robot.
//!
//! Every number — gains, torque limit, rates, action ranges, CPG parameters, h and g_c
//! defaults, nominal pose — comes from the policy file's metadata.
//!
//! **Policy (re)load** ([`prepare_policy`], [`Shared::offer_policy`]): a verified policy is
//! turned into a controller and an inference network on the caller's thread (allocation
//! happens there), then queued; newest wins. The 1 kHz thread installs it only while the
//! safety FSM is in Passive or StandUp ([`Safety::may_load_policy`]) — never while walking
//! or damping: a policy that arrives then **waits in the queue** until the robot is back in
//! Passive. In StandUp it is installed only if its standing pose and Kp/Kd equal the
//! current ones (the ramp must not jump); otherwise it waits for Passive too. The policy
//! thread swaps its network at its next step, and `walk` is refused until it has. A policy
//! with other control rates than the running one is refused at [`Shared::offer_policy`].
//!
//! Timing: the tick-period and tick-work histograms (1 µs bins) and the overrun counter
//! (period > 1.5 × nominal) are kept in [`TickStats`]; inference time in the worker's.

use crate::a1::wire::{MODE_SERVO, NUM_MOTOR_SLOTS};
use crate::a1::{LowCmd, LowState, RobotDriver, POS_STOP_F};
use crate::action::NUM_ACTIONS;
use crate::command::{Command, CommandLimits, CommandSource};
use crate::controller::{ActionMapping, Controller, ControllerConfig};
use crate::cpg::{CpgSetpoints, CpgState};
use crate::estimator::{Estimate, Estimator, EstimatorConfig, EstimatorInput};
use crate::feedback::{CommandFeedback, FeedbackConfig};
use crate::kinematics::LegKinematics;
use crate::model::LegGeometry;
use crate::obs::{ObsInput, ObsLayout};
use crate::policy::{Mlp, PolicyError, PolicyFile};
use crate::runlog::{EventRecord, LogRecord, LogSink, PolicyRecord, TickRecord, MAX_OBS};
use crate::safety::{
    Fault, Mode, NonFiniteIn, Request, Safety, SafetyConfig, TickInputs, Transition,
};
use crate::state::RobotState;
use crate::{NUM_JOINTS, NUM_LEGS};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use thiserror::Error;
use tracing::{error, info, warn};

/// Runtime errors (set-up only; the loop itself never fails, it damps).
#[derive(Debug, Error)]
pub enum RuntimeError {
    /// The policy cannot be used.
    #[error("policy: {0}")]
    Policy(#[from] PolicyError),
    /// Inconsistent settings.
    #[error("invalid runtime configuration: {0}")]
    Config(String),
}

/// A histogram with 1 µs bins up to `N` µs (the last bin collects the rest).
#[derive(Debug, Clone)]
pub struct Histogram {
    bins: Vec<u32>,
    count: u64,
    max_us: f64,
}

impl Histogram {
    /// Bins up to `max_us` µs.
    pub fn new(max_us: usize) -> Self {
        Self {
            bins: vec![0; max_us.max(1) + 1],
            count: 0,
            max_us: 0.0,
        }
    }

    /// Record a duration in µs.
    #[inline]
    pub fn record(&mut self, us: f64) {
        let last = self.bins.len() - 1;
        let i = if us.is_finite() && us > 0.0 {
            (us as usize).min(last)
        } else {
            0
        };
        self.bins[i] += 1;
        self.count += 1;
        if us > self.max_us {
            self.max_us = us;
        }
    }

    /// Number of samples.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Quantile in µs (bin lower edge; 0 if empty).
    pub fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let target = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut acc = 0u64;
        for (i, &b) in self.bins.iter().enumerate() {
            acc += b as u64;
            if acc >= target {
                return i as f64;
            }
        }
        self.max_us
    }

    /// Largest sample (µs).
    pub fn max(&self) -> f64 {
        self.max_us
    }
}

/// Timing of the 1 kHz thread.
#[derive(Debug, Clone)]
pub struct TickStats {
    /// Start-to-start period (µs).
    pub period: Histogram,
    /// Work per tick (µs).
    pub work: Histogram,
    /// Periods above 1.5 × nominal.
    pub overruns: u64,
    /// Ticks.
    pub ticks: u64,
}

/// Fault injection for rehearsals and tests, and the operator's asynchronous stop.
#[derive(Debug, Default)]
pub struct Hooks {
    /// The policy thread produces nothing while set.
    pub stall_policy: AtomicBool,
    /// The policy thread replaces its action with NaN while set.
    pub nan_action: AtomicBool,
    /// Operator stop (Ctrl-C handler): the next tick goes to Damping.
    pub stop: AtomicBool,
    /// End the run (after the next tick, which is sent as damping).
    pub quit: AtomicBool,
}

/// What the 1 kHz thread publishes for observers (copied with `try_lock` each tick).
#[derive(Debug, Clone, Copy)]
pub struct Status {
    /// Run time (s).
    pub t: f64,
    /// Mode.
    pub mode: Mode,
    /// State as used.
    pub robot: RobotState,
    /// Joint targets sent.
    pub q_cmd: [f64; NUM_JOINTS],
    /// Kp sent.
    pub kp: f64,
    /// Commanded foot z in each hip frame (FK of `q_cmd`).
    pub foot_z_cmd: [f64; NUM_LEGS],
    /// Estimator output.
    pub est: Estimate,
    /// h and g_c in use.
    pub h_gc: [f64; 2],
    /// Velocity command.
    pub command: [f64; 3],
    /// Tick of the newest LowState.
    pub state_tick: u32,
    /// Ticks run.
    pub ticks: u64,
}

/// A transition as observed by the 1 kHz thread.
#[derive(Debug, Clone, Copy)]
pub struct TransitionEvent {
    /// Wall-clock instant of the tick that made it.
    pub at: Instant,
    /// The transition.
    pub tr: Transition,
    /// Tick (µs, robot clock) of the newest LowState at that moment.
    pub state_tick: u32,
    /// Age of the newest LowState at that moment (s; None: never received).
    pub state_age_s: Option<f64>,
}

/// Input snapshot for the policy.
#[derive(Debug, Clone, Copy)]
struct PolicyInput {
    seq: u64,
    t: f64,
    robot: RobotState,
    cpg: CpgState,
    command: [f64; 3],
    last_action: [f32; NUM_ACTIONS],
    /// The foot mapping's h and g_c at that moment (the user may change them).
    foot_h_gc: [f64; 2],
    /// The safety FSM is in Policy (the command feedback integrates only then).
    walking: bool,
}

/// Output of one policy step.
#[derive(Debug, Clone, Copy)]
struct PolicyOutput {
    seq: u64,
    action: [f32; NUM_ACTIONS],
    fault: Option<NonFiniteIn>,
}

/// The inference half of a policy (moved to the policy thread).
struct WorkerPolicy {
    mlp: Mlp,
    layout: ObsLayout,
    nominal: [f64; NUM_JOINTS],
    obs: Vec<f32>,
}

impl std::fmt::Debug for WorkerPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorkerPolicy")
            .field("obs_dim", &self.obs.len())
            .finish()
    }
}

/// A verified policy made ready for the robot off the real-time threads
/// ([`prepare_policy`]); see the module doc for when it is installed.
#[derive(Debug)]
pub struct PreparedPolicy {
    version: u64,
    sha256: String,
    pd_hz: u32,
    policy_hz: u32,
    controller: Controller,
    kp: f64,
    kd: f64,
    stand_to: [f64; NUM_JOINTS],
    policy_period_s: f64,
    torque_limit: f64,
    worker: Box<WorkerPolicy>,
}

impl PreparedPolicy {
    /// The file's policy version.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// The file's SHA-256 of its tensors (hex).
    pub fn sha256(&self) -> &str {
        &self.sha256
    }
}

/// Check a (verified) policy for use on the robot and build its controller and network.
pub fn prepare_policy(policy: &PolicyFile) -> Result<PreparedPolicy, RuntimeError> {
    let layout = policy.meta.validate()?;
    let mlp = Mlp::new(policy)?;
    let ctl = &policy.meta.control;
    if ctl.pd_hz < ctl.policy_hz || ctl.pd_hz == 0 || ctl.policy_hz == 0 {
        return Err(RuntimeError::Config(format!(
            "pd_hz {} must be ≥ policy_hz {} > 0",
            ctl.pd_hz, ctl.policy_hz
        )));
    }
    if ctl.kp > crate::a1::wire::KP_MAX as f64 || ctl.kd > crate::a1::wire::KD_MAX as f64 {
        return Err(RuntimeError::Config("gains exceed the wire range".into()));
    }
    let config = controller_config(policy)?;
    let nominal = policy.meta.nominal_joint_pos;
    Ok(PreparedPolicy {
        version: policy.meta.policy_version,
        sha256: policy.meta.sha256_of_tensors.clone(),
        pd_hz: ctl.pd_hz,
        policy_hz: ctl.policy_hz,
        controller: Controller::new(config),
        kp: ctl.kp,
        kd: ctl.kd,
        stand_to: standing_pose(&config, &nominal),
        policy_period_s: 1.0 / ctl.policy_hz as f64,
        torque_limit: ctl.torque_limit,
        worker: Box::new(WorkerPolicy {
            mlp,
            obs: vec![0.0; layout.dim()],
            layout,
            nominal,
        }),
    })
}

/// State shared between the threads and with observers.
#[derive(Debug)]
pub struct Shared {
    /// Fault injection and operator stop.
    pub hooks: Hooks,
    input: Mutex<PolicyInput>,
    output: Mutex<PolicyOutput>,
    /// Newest status.
    pub status: Mutex<Status>,
    /// Every transition with its wall-clock instant.
    pub transitions: Mutex<Vec<TransitionEvent>>,
    /// Start of the run.
    pub start: Instant,
    /// Version (file metadata) of the policy in use.
    pub policy_version: AtomicU64,
    /// Policies installed after the start.
    pub policy_loads: AtomicU64,
    pending_policy: Mutex<Option<Box<PreparedPolicy>>>,
    policy_pending: AtomicBool,
    worker_swap: Mutex<Option<Box<WorkerPolicy>>>,
    worker_swap_pending: AtomicBool,
    rates: (u32, u32),
    /// Dropped at the end of [`Runtime::run`] so the log writer can finish while observers
    /// still hold the `Shared`.
    log: Mutex<Option<LogSink>>,
}

impl Shared {
    /// Copy of the newest status.
    pub fn status(&self) -> Status {
        *self.status.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Copy of the transitions so far.
    pub fn transitions(&self) -> Vec<TransitionEvent> {
        self.transitions
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Queue a prepared policy (newest wins); the 1 kHz thread installs it when the FSM
    /// allows (module doc). Returns the version of a queued policy it replaced. Refused
    /// when its control rates differ from the running ones.
    pub fn offer_policy(&self, p: PreparedPolicy) -> Result<Option<u64>, RuntimeError> {
        if (p.pd_hz, p.policy_hz) != self.rates {
            return Err(RuntimeError::Config(format!(
                "policy rates pd {} Hz / policy {} Hz differ from the running {} / {} Hz",
                p.pd_hz, p.policy_hz, self.rates.0, self.rates.1
            )));
        }
        let mut slot = self
            .pending_policy
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        let old = slot.replace(Box::new(p)).map(|o| o.version);
        self.policy_pending.store(true, Ordering::Release);
        Ok(old)
    }

    /// Version of the policy waiting to be installed, if any.
    pub fn pending_policy_version(&self) -> Option<u64> {
        self.pending_policy
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .map(|p| p.version)
    }

    /// Run time (s) now.
    pub fn now_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Put an event (policy loads, refusals) into the run log's `/fsm` channel.
    pub fn event(&self, level: u8, text: &str) {
        if let Some(log) = &*self.log.lock().unwrap_or_else(|e| e.into_inner()) {
            log.record(LogRecord::Event(EventRecord::new(
                self.now_s(),
                level,
                text,
            )));
        }
    }
}

/// Runtime settings (everything else comes from the policy file).
#[derive(Debug, Clone)]
pub struct RuntimeConfig {
    /// Safety limits (rates and torque limit are overwritten from the policy file).
    pub safety: SafetyConfig,
    /// Estimator tunables.
    pub estimator: EstimatorConfig,
    /// Command clamp ranges.
    pub limits: CommandLimits,
    /// Foot force above which a foot is in contact (LowState raw).
    pub contact_threshold: f64,
    /// Stand up as soon as a state arrives and start the policy when the ramp is done.
    pub autostart: bool,
    /// End the run after this long (None: until quit).
    pub max_seconds: Option<f64>,
    /// Largest rate of change of h and g_c (m/s): a commanded change is ramped, because
    /// a step in h is a step in every joint target (10 cm ≈ 0.5 rad at the knee, which
    /// trips the torque check and jolts the robot).
    pub foot_rate: f64,
    /// Outer integral loop on the velocity command ([`crate::feedback`], not in the
    /// paper; None = off): the policy thread feeds the network command + trim, with the
    /// estimator's velocity and the gyroscope's yaw rate as the measurement, reset
    /// whenever the robot is not walking, the result clamped to `limits`.
    pub feedback: Option<FeedbackConfig>,
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        Self {
            safety: SafetyConfig::default(),
            estimator: EstimatorConfig::default(),
            limits: CommandLimits::default(),
            contact_threshold: 20.0,
            autostart: false,
            max_seconds: None,
            foot_rate: 0.1,
            feedback: None,
        }
    }
}

/// The 1 kHz side.
pub struct Runtime<D: RobotDriver> {
    driver: D,
    commands: Box<dyn CommandSource>,
    /// The controller (public for inspection).
    pub controller: Controller,
    safety: Safety,
    estimator: Estimator,
    kin: LegKinematics,
    cfg: RuntimeConfig,
    shared: Arc<Shared>,
    log: Option<LogSink>,
    kp: f64,
    kd: f64,
    dt: f64,
    period: Duration,
    // Latest inputs.
    low_state: LowState,
    state_at: Option<Instant>,
    robot: RobotState,
    est: Estimate,
    command: [f64; 3],
    h_gc_target: [f64; 2],
    // Stand-up ramp.
    stand_from: [f64; NUM_JOINTS],
    stand_to: [f64; NUM_JOINTS],
    // Policy exchange.
    input_seq: u64,
    output_seq: u64,
    output_at: Option<Instant>,
    pending_fault: Option<Fault>,
    driver_errors: u64,
    last_clamped: u64,
    cmd: LowCmd,
    q_cmd: [f64; NUM_JOINTS],
    /// Timing.
    pub stats: TickStats,
    last_tick: Option<Instant>,
    last_work_us: f64,
    last_period_us: f64,
    quit: bool,
    deferred_logged: bool,
}

/// The 100 Hz side.
pub struct PolicyWorker {
    mlp: Mlp,
    layout: ObsLayout,
    nominal: [f64; NUM_JOINTS],
    obs: Vec<f32>,
    shared: Arc<Shared>,
    log: Option<LogSink>,
    last_in: u64,
    seq: u64,
    /// The command feedback loop (None = off) and the input time of its last update.
    feedback: Option<CommandFeedback>,
    feedback_t: Option<f64>,
    limits: CommandLimits,
    /// Inference time (µs).
    pub inference: Histogram,
}

/// What [`Runtime::run`] returns.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// 1 kHz timing.
    pub ticks: TickStats,
    /// Inference timing.
    pub inference: Histogram,
    /// Final mode.
    pub mode: Mode,
    /// Transitions.
    pub transitions: Vec<Transition>,
    /// Driver counters.
    pub driver: crate::a1::DriverStats,
    /// Controller counters.
    pub controller: crate::controller::ControllerStats,
    /// Log records dropped.
    pub log_dropped: u64,
    /// Version of the policy in use at the end.
    pub policy_version: u64,
    /// Policies installed after the start.
    pub policy_loads: u64,
}

fn standing_pose(config: &ControllerConfig, nominal: &[f64; NUM_JOINTS]) -> [f64; NUM_JOINTS] {
    match config.mapping {
        ActionMapping::JointPd(_) => *nominal,
        ActionMapping::Cpg(_) => {
            let mut c = Controller::new(*config);
            if let Some(cpg) = c.cpg_mut() {
                cpg.set_setpoints(CpgSetpoints::STAND);
            }
            *c.tick(0.0)
        }
    }
}

/// Controller configuration from a policy file.
pub fn controller_config(p: &PolicyFile) -> Result<ControllerConfig, RuntimeError> {
    let m = &p.meta;
    let mapping = match (m.cpg_action_map(), m.joint_pd_action_map()) {
        (Some(c), _) => ActionMapping::Cpg(c),
        (None, Some(j)) => ActionMapping::JointPd(j),
        _ => {
            return Err(RuntimeError::Config(
                "policy has no usable action map".into(),
            ))
        }
    };
    Ok(ControllerConfig {
        a: m.cpg.a,
        foot: m.foot_params(),
        gains: m.pd_gains(),
        geom: LegGeometry::a1(),
        mapping,
    })
}

/// Build both halves of the robot process for a (verified) policy.
pub fn build<D: RobotDriver>(
    driver: D,
    policy: &PolicyFile,
    commands: Box<dyn CommandSource>,
    mut cfg: RuntimeConfig,
    log: Option<LogSink>,
) -> Result<(Runtime<D>, PolicyWorker, Arc<Shared>), RuntimeError> {
    let prepared = prepare_policy(policy)?;
    let ctl = &policy.meta.control;
    cfg.safety.policy_period_s = prepared.policy_period_s;
    cfg.safety.torque_limit = prepared.torque_limit;
    let config = prepared.controller.config;
    let controller = prepared.controller;
    let nominal = policy.meta.nominal_joint_pos;
    let robot = RobotState::default();
    let input = PolicyInput {
        seq: 0,
        t: 0.0,
        robot,
        cpg: *controller.cpg_state(),
        command: [0.0; 3],
        last_action: [0.0; NUM_ACTIONS],
        foot_h_gc: [config.foot.h, config.foot.g_c],
        walking: false,
    };
    let status = Status {
        t: 0.0,
        mode: Mode::Passive,
        robot,
        q_cmd: nominal,
        kp: 0.0,
        foot_z_cmd: [0.0; NUM_LEGS],
        est: Estimate::default(),
        h_gc: [config.foot.h, config.foot.g_c],
        command: [0.0; 3],
        state_tick: 0,
        ticks: 0,
    };
    let shared = Arc::new(Shared {
        hooks: Hooks::default(),
        input: Mutex::new(input),
        output: Mutex::new(PolicyOutput {
            seq: 0,
            action: [0.0; NUM_ACTIONS],
            fault: None,
        }),
        status: Mutex::new(status),
        transitions: Mutex::new(Vec::with_capacity(1024)),
        start: Instant::now(),
        policy_version: AtomicU64::new(prepared.version),
        policy_loads: AtomicU64::new(0),
        pending_policy: Mutex::new(None),
        policy_pending: AtomicBool::new(false),
        worker_swap: Mutex::new(None),
        worker_swap_pending: AtomicBool::new(false),
        rates: (ctl.pd_hz, ctl.policy_hz),
        log: Mutex::new(log.clone()),
    });
    let dt = 1.0 / ctl.pd_hz as f64;
    if let Some(f) = &cfg.feedback {
        f.validate()
            .map_err(|e| RuntimeError::Config(e.to_string()))?;
        info!(k_i = ?f.k_i, b_max = ?f.b_max, "command feedback on");
    }
    let (feedback, limits) = (cfg.feedback.map(CommandFeedback::new), cfg.limits);
    let mut cmd = LowCmd::init_cmd_data();
    for m in cmd.motor_cmd.iter_mut().skip(NUM_JOINTS) {
        m.mode = 0;
    }
    let rt = Runtime {
        driver,
        commands,
        kin: LegKinematics::new(config.geom),
        stand_to: prepared.stand_to,
        controller,
        safety: Safety::new(cfg.safety),
        estimator: Estimator::new(cfg.estimator, config.geom),
        kp: ctl.kp,
        kd: ctl.kd,
        dt,
        period: Duration::from_secs_f64(dt),
        low_state: LowState::default(),
        state_at: None,
        robot,
        est: Estimate::default(),
        command: [0.0; 3],
        h_gc_target: [config.foot.h, config.foot.g_c],
        stand_from: nominal,
        input_seq: 0,
        output_seq: 0,
        output_at: None,
        pending_fault: None,
        driver_errors: 0,
        last_clamped: 0,
        cmd,
        q_cmd: nominal,
        stats: TickStats {
            period: Histogram::new(20_000),
            work: Histogram::new(20_000),
            overruns: 0,
            ticks: 0,
        },
        last_tick: None,
        last_work_us: 0.0,
        last_period_us: 0.0,
        quit: false,
        deferred_logged: false,
        cfg,
        shared: shared.clone(),
        log: log.clone(),
    };
    let w = *prepared.worker;
    let worker = PolicyWorker {
        mlp: w.mlp,
        obs: w.obs,
        layout: w.layout,
        nominal: w.nominal,
        shared: shared.clone(),
        log,
        last_in: 0,
        seq: 0,
        feedback,
        feedback_t: None,
        limits,
        inference: Histogram::new(20_000),
    };
    Ok((rt, worker, shared))
}

impl PolicyWorker {
    /// The command the network sees: the operator's, or with the feedback loop on and
    /// the robot walking, the operator's + the loop's trim (clamped to the limits).
    fn policy_command(&mut self, inp: &PolicyInput) -> [f64; 3] {
        let Some(f) = &mut self.feedback else {
            return inp.command;
        };
        if !inp.walking {
            f.reset();
            self.feedback_t = None;
            return inp.command;
        }
        // One policy period nominally; a stalled or late step integrates at most 50 ms.
        let dt = self
            .feedback_t
            .map_or(0.0, |t0| (inp.t - t0).clamp(0.0, 0.05));
        self.feedback_t = Some(inp.t);
        let (v, w) = (inp.robot.base_lin_vel, inp.robot.base_ang_vel);
        self.limits
            .clamp_velocity(f.update(inp.command, [v[0], v[1], w[2]], dt))
    }

    /// The command feedback's current trim (vx, vy, ωz); None when it is off.
    pub fn feedback_trim(&self) -> Option<[f64; 3]> {
        self.feedback.as_ref().map(|f| f.trim())
    }

    /// One policy step on the newest input. Returns false when there was no new input or
    /// the policy is stalled (fault injection).
    pub fn step(&mut self) -> bool {
        if self.shared.worker_swap_pending.load(Ordering::Acquire) {
            let mut slot = self
                .shared
                .worker_swap
                .lock()
                .unwrap_or_else(|e| e.into_inner());
            if let Some(w) = slot.take() {
                let w = *w;
                self.mlp = w.mlp;
                self.layout = w.layout;
                self.nominal = w.nominal;
                self.obs = w.obs;
            }
            self.shared
                .worker_swap_pending
                .store(false, Ordering::Release);
        }
        if self.shared.hooks.stall_policy.load(Ordering::Relaxed) {
            return false;
        }
        let inp = *self.shared.input.lock().unwrap_or_else(|e| e.into_inner());
        if inp.seq == self.last_in {
            return false;
        }
        self.last_in = inp.seq;
        let t0 = Instant::now();
        let command = self.policy_command(&inp);
        let oi = ObsInput {
            robot: &inp.robot,
            cpg: &inp.cpg,
            command,
            last_action: &inp.last_action,
            nominal_joint_pos: &self.nominal,
            foot_h_gc: inp.foot_h_gc,
        };
        let mut fault = None;
        let mut action = [0.0f32; NUM_ACTIONS];
        if self.layout.build(&oi, &mut self.obs).is_err() || !self.obs.iter().all(|v| v.is_finite())
        {
            fault = Some(NonFiniteIn::Observation);
        } else {
            self.mlp.act(&self.obs, &mut action);
            if self.shared.hooks.nan_action.load(Ordering::Relaxed) {
                action[0] = f32::NAN;
            }
            if !action.iter().all(|v| v.is_finite()) {
                fault = Some(NonFiniteIn::Action);
            }
        }
        let us = t0.elapsed().as_secs_f64() * 1e6;
        self.inference.record(us);
        self.seq += 1;
        *self.shared.output.lock().unwrap_or_else(|e| e.into_inner()) = PolicyOutput {
            seq: self.seq,
            action,
            fault,
        };
        if let Some(log) = &self.log {
            let mut obs = [0.0f32; MAX_OBS];
            let n = self.obs.len().min(MAX_OBS);
            obs[..n].copy_from_slice(&self.obs[..n]);
            log.record(LogRecord::Policy(PolicyRecord {
                t: inp.t,
                obs,
                len: n,
                action,
                inference_us: us as f32,
            }));
        }
        true
    }

    /// Run at `policy_hz` until `quit`.
    pub fn run(mut self, policy_hz: u32) -> Histogram {
        let period = Duration::from_secs_f64(1.0 / policy_hz.max(1) as f64);
        let mut next = Instant::now() + period;
        while !self.shared.hooks.quit.load(Ordering::Relaxed) {
            self.step();
            sleep_until(&mut next, period);
        }
        self.inference
    }
}

fn sleep_until(next: &mut Instant, period: Duration) {
    let now = Instant::now();
    if *next > now {
        std::thread::sleep(*next - now);
    }
    *next += period;
    let now = Instant::now();
    if now > *next + period {
        *next = now + period; // far behind: skip instead of bursting
    }
}

impl<D: RobotDriver> Runtime<D> {
    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.safety.mode()
    }

    /// The driver (inspection).
    pub fn driver(&self) -> &D {
        &self.driver
    }

    /// The driver, mutably (tests inject states into a `DryRunDriver`).
    pub fn driver_mut(&mut self) -> &mut D {
        &mut self.driver
    }

    /// Policy file reload is allowed now (Passive or StandUp).
    pub fn may_load_policy(&self) -> bool {
        self.safety.may_load_policy()
    }

    fn elapsed(&self, now: Instant) -> f64 {
        now.saturating_duration_since(self.shared.start)
            .as_secs_f64()
    }

    fn on_transition(&mut self, now: Instant, tr: Transition) {
        match tr.to {
            Mode::Damping => error!(%tr, "safety transition"),
            _ => info!(%tr, "safety transition"),
        }
        match tr.to {
            Mode::StandUp => self.stand_from = self.robot.joint_pos,
            Mode::Policy => {
                self.controller.reset_episode();
                if let Some(c) = self.controller.cpg_mut() {
                    let s = CpgState::trot_start();
                    c.reset(s.r, s.theta, s.phi);
                    c.set_setpoints(CpgSetpoints::STAND);
                }
                self.output_at = None;
                if let Ok(o) = self.shared.output.try_lock() {
                    self.output_seq = o.seq;
                }
            }
            _ => {}
        }
        let ev = TransitionEvent {
            at: now,
            tr,
            state_tick: self.low_state.tick,
            state_age_s: self
                .state_at
                .map(|s| now.saturating_duration_since(s).as_secs_f64()),
        };
        if let Ok(mut v) = self.shared.transitions.lock() {
            if v.len() < v.capacity() {
                v.push(ev);
            }
        }
        if let Some(log) = &self.log {
            log.record(LogRecord::Transition(tr));
        }
    }

    /// Install the queued policy (called only in Passive or StandUp; a rare event, like a
    /// transition: the spent box is freed here).
    fn install_pending_policy(&mut self, now: Instant) {
        let Ok(mut slot) = self.shared.pending_policy.try_lock() else {
            return;
        };
        let Some(p) = slot.as_ref() else {
            self.shared.policy_pending.store(false, Ordering::Release);
            return;
        };
        if self.safety.mode() == Mode::StandUp {
            let same_pose =
                (0..NUM_JOINTS).all(|j| (p.stand_to[j] - self.stand_to[j]).abs() < 1e-9);
            if !(same_pose && p.kp == self.kp && p.kd == self.kd) {
                if !self.deferred_logged {
                    self.deferred_logged = true;
                    warn!(
                        version = p.version,
                        "policy queued until Passive: its standing pose or gains differ and the stand-up ramp must not jump"
                    );
                }
                return;
            }
        }
        let Some(p) = slot.take() else { return };
        self.shared.policy_pending.store(false, Ordering::Release);
        drop(slot);
        self.deferred_logged = false;
        let p = *p;
        self.controller = p.controller;
        self.last_clamped = 0;
        self.kp = p.kp;
        self.kd = p.kd;
        self.stand_to = p.stand_to;
        self.safety.config.policy_period_s = p.policy_period_s;
        self.safety.config.torque_limit = p.torque_limit;
        self.cfg.safety.policy_period_s = p.policy_period_s;
        self.cfg.safety.torque_limit = p.torque_limit;
        {
            let mut w = self
                .shared
                .worker_swap
                .lock()
                .unwrap_or_else(|e| e.into_inner());
            *w = Some(p.worker);
            self.shared
                .worker_swap_pending
                .store(true, Ordering::Release);
        }
        self.shared
            .policy_version
            .store(p.version, Ordering::Relaxed);
        self.shared.policy_loads.fetch_add(1, Ordering::Relaxed);
        let t = self.elapsed(now);
        info!(version = p.version, sha256 = %p.sha256, mode = self.safety.mode().name(), "policy installed");
        if let Some(log) = &self.log {
            log.record(LogRecord::Event(EventRecord::fmt(
                t,
                2,
                format_args!(
                    "policy v{} installed in {} (sha256 {})",
                    p.version,
                    self.safety.mode().name(),
                    p.sha256
                ),
            )));
        }
    }

    fn state_fresh(&self, now: Instant) -> bool {
        self.state_at.is_some_and(|t| {
            now.saturating_duration_since(t).as_secs_f64() <= self.cfg.safety.state_timeout_s
        }) && self.robot.is_finite()
    }

    fn request(&mut self, now: Instant, req: Request) {
        if req == Request::Walk && self.shared.worker_swap_pending.load(Ordering::Acquire) {
            warn!("walk refused: the policy thread has not switched to the new policy yet");
            return;
        }
        let t = self.elapsed(now);
        let ok = self.state_fresh(now);
        match self.safety.request(req, t, ok) {
            Ok(Some(tr)) => self.on_transition(now, tr),
            Ok(None) => {}
            Err(r) => warn!(?r.request, mode = r.mode.name(), why = r.why, "request refused"),
        }
    }

    fn handle(&mut self, now: Instant, c: Command) {
        match self.cfg.limits.clamp(c) {
            Command::Velocity(v) => self.command = v,
            Command::Height(h) => self.h_gc_target[0] = h,
            Command::Clearance(g) => self.h_gc_target[1] = g,
            Command::Stand => self.request(now, Request::Stand),
            Command::Walk => self.request(now, Request::Walk),
            Command::Passive => self.request(now, Request::Passive),
            Command::Stop => self.request(now, Request::Stop),
            Command::Quit => {
                self.request(now, Request::Stop);
                self.quit = true;
            }
        }
    }

    fn read_state(&mut self, now: Instant) {
        match self.driver.try_recv() {
            Ok(Some(ls)) => {
                let dt = match ls.tick.wrapping_sub(self.low_state.tick) {
                    d if self.state_at.is_some() && d > 0 && d < 50_000 => d as f64 * 1e-6,
                    _ => self.dt,
                };
                self.low_state = ls;
                self.state_at = Some(now);
                let imu = &ls.imu;
                let r = &mut self.robot;
                r.base_quat = imu.quaternion.map(|v| v as f64);
                r.base_ang_vel = imu.gyroscope.map(|v| v as f64);
                for j in 0..NUM_JOINTS {
                    let m = &ls.motor_state[j];
                    r.joint_pos[j] = m.q as f64;
                    r.joint_vel[j] = m.dq as f64;
                    r.joint_tau[j] = m.tau_est as f64;
                }
                let ff = ls.foot_force.map(|f| f as f64);
                for leg in 0..NUM_LEGS {
                    r.foot_contact[leg] = ff[leg] > self.cfg.contact_threshold;
                }
                self.est = self.estimator.update(
                    dt,
                    &EstimatorInput {
                        quat: r.base_quat,
                        gyro: r.base_ang_vel,
                        accel: imu.accelerometer.map(|v| v as f64),
                        q: &r.joint_pos,
                        dq: &r.joint_vel,
                        foot_force: ff,
                    },
                );
                r.base_lin_vel = self.est.v_body;
            }
            Ok(None) => {}
            Err(_) => {
                self.driver_errors += 1;
            }
        }
    }

    /// One 1 kHz tick at `now` (wall clock). Does not allocate, does not block.
    pub fn tick_at(&mut self, now: Instant) {
        let t = self.elapsed(now);
        if let Some(prev) = self.last_tick {
            let us = now.saturating_duration_since(prev).as_secs_f64() * 1e6;
            self.stats.period.record(us);
            self.last_period_us = us;
            if us > 1.5e6 * self.dt {
                self.stats.overruns += 1;
            }
        }
        self.last_tick = Some(now);
        self.stats.ticks += 1;

        self.read_state(now);
        while let Some(c) = self.commands.poll() {
            self.handle(now, c);
        }
        if self.shared.hooks.stop.swap(false, Ordering::Relaxed) {
            self.request(now, Request::Stop);
        }
        if self.shared.hooks.quit.load(Ordering::Relaxed) {
            self.request(now, Request::Stop);
            self.quit = true;
        }
        if self.shared.policy_pending.load(Ordering::Acquire) && self.safety.may_load_policy() {
            self.install_pending_policy(now);
        }
        if self.cfg.autostart {
            match self.safety.mode() {
                Mode::Passive if self.state_fresh(now) && self.safety.transitions == 0 => {
                    self.request(now, Request::Stand)
                }
                Mode::StandUp
                    if self.safety.stand_up_progress(t) >= 1.0
                        && !self.shared.worker_swap_pending.load(Ordering::Acquire) =>
                {
                    self.request(now, Request::Walk)
                }
                _ => {}
            }
        }

        // h and g_c toward their targets, rate-limited.
        let step = self.cfg.foot_rate * self.dt;
        let f = self.controller.config.foot;
        let (h, g) = (f.h, f.g_c);
        let toward = |x: f64, target: f64| x + (target - x).clamp(-step, step);
        self.controller.set_height(toward(h, self.h_gc_target[0]));
        self.controller
            .set_clearance(toward(g, self.h_gc_target[1]));

        // Policy output.
        let mut external = self.pending_fault.take();
        if let Ok(o) = self.shared.output.try_lock() {
            let o = *o;
            if o.seq != self.output_seq {
                self.output_seq = o.seq;
                if self.safety.mode() == Mode::Policy {
                    self.output_at = Some(now);
                    match o.fault {
                        Some(w) => external = external.or(Some(Fault::NonFinite(w))),
                        None => self.controller.apply_action(&o.action),
                    }
                }
            }
        }

        // Targets.
        let (mut kp, mut kd) = (self.kp, self.kd);
        let mut clamped = false;
        match self.safety.mode() {
            Mode::Passive | Mode::Damping => {
                kp = 0.0;
                kd = self.cfg.safety.damping_kd;
                self.q_cmd = self.robot.joint_pos;
            }
            Mode::StandUp => {
                let s = self.safety.stand_up_progress(t);
                for j in 0..NUM_JOINTS {
                    self.q_cmd[j] =
                        self.stand_from[j] + s * (self.stand_to[j] - self.stand_from[j]);
                }
            }
            Mode::Policy => {
                self.q_cmd = *self.controller.tick(self.dt);
                let c = self.controller.stats.joint_clamped;
                clamped = c != self.last_clamped;
                self.last_clamped = c;
            }
        }
        let state_age_s = self
            .state_at
            .map(|s| now.saturating_duration_since(s).as_secs_f64());
        let policy_age_s = self
            .output_at
            .map(|s| now.saturating_duration_since(s).as_secs_f64());
        let inputs = TickInputs {
            now: t,
            state_age_s,
            policy_age_s,
            state_finite: self.robot.is_finite(),
            roll_pitch: self.robot.roll_pitch(),
            q: &self.robot.joint_pos,
            dq: &self.robot.joint_vel,
            q_des: &self.q_cmd,
            kp,
            kd,
            clamped,
            external,
        };
        if let Some(tr) = self.safety.tick(&inputs) {
            self.on_transition(now, tr);
        }
        if matches!(self.safety.mode(), Mode::Passive | Mode::Damping) {
            kp = 0.0;
            kd = self.cfg.safety.damping_kd;
        }

        // Command.
        let damp = kp == 0.0;
        for j in 0..NUM_JOINTS.min(NUM_MOTOR_SLOTS) {
            let m = &mut self.cmd.motor_cmd[j];
            m.mode = MODE_SERVO;
            m.q = if damp || !self.q_cmd[j].is_finite() {
                POS_STOP_F
            } else {
                self.q_cmd[j] as f32
            };
            m.dq = 0.0;
            m.tau = 0.0;
            m.kp = kp as f32;
            m.kd = kd as f32;
        }
        if self.driver.send(&self.cmd).is_err() {
            self.driver_errors += 1;
            self.pending_fault = Some(Fault::Driver);
        }

        // Publish.
        self.input_seq += 1;
        if let Ok(mut i) = self.shared.input.try_lock() {
            *i = PolicyInput {
                seq: self.input_seq,
                t,
                robot: self.robot,
                cpg: *self.controller.cpg_state(),
                command: self.command,
                last_action: *self.controller.last_action(),
                foot_h_gc: [
                    self.controller.config.foot.h,
                    self.controller.config.foot.g_c,
                ],
                walking: self.safety.mode() == Mode::Policy,
            };
        }
        let foot_z_cmd = std::array::from_fn(|l| {
            self.kin.fk(
                l,
                [
                    self.q_cmd[3 * l],
                    self.q_cmd[3 * l + 1],
                    self.q_cmd[3 * l + 2],
                ],
            )[2]
        });
        let foot = self.controller.config.foot;
        if let Ok(mut s) = self.shared.status.try_lock() {
            *s = Status {
                t,
                mode: self.safety.mode(),
                robot: self.robot,
                q_cmd: self.q_cmd,
                kp,
                foot_z_cmd,
                est: self.est,
                h_gc: [foot.h, foot.g_c],
                command: self.command,
                state_tick: self.low_state.tick,
                ticks: self.stats.ticks,
            };
        }
        if let Some(log) = &self.log {
            log.record(LogRecord::Tick(TickRecord {
                t,
                mode: self.safety.mode(),
                low_state: self.low_state,
                low_cmd: self.cmd,
                cpg: *self.controller.cpg_state(),
                h_gc: [foot.h, foot.g_c],
                command: self.command,
                est: self.est,
                quat: self.robot.base_quat,
                period_us: self.last_period_us as f32,
                work_us: self.last_work_us as f32,
            }));
        }
        let work = Instant::now().saturating_duration_since(now).as_secs_f64() * 1e6;
        self.stats.work.record(work);
        self.last_work_us = work;
    }

    /// True once a quit was requested.
    pub fn quit_requested(&self) -> bool {
        self.quit
    }

    /// Run the 1 kHz loop on this thread and the policy worker on a new one, until quit
    /// (command, hook) or `max_seconds`. The last commands sent are damping.
    pub fn run(mut self, worker: PolicyWorker, policy_hz: u32) -> RunReport {
        let shared = self.shared.clone();
        let policy = std::thread::Builder::new()
            .name("policy".into())
            .spawn(move || worker.run(policy_hz));
        let period = self.period;
        let mut next = Instant::now();
        loop {
            let now = Instant::now();
            self.tick_at(now);
            let t = self.elapsed(now);
            if self.quit || self.cfg.max_seconds.is_some_and(|m| t >= m) {
                break;
            }
            next += period;
            let now = Instant::now();
            if next > now {
                std::thread::sleep(next - now);
            } else if now > next + 10 * period {
                next = now;
            }
        }
        // Leave the motors damped.
        let _ = self
            .safety
            .fault(self.elapsed(Instant::now()), Fault::OperatorStop);
        for _ in 0..5 {
            self.cmd_damping();
            std::thread::sleep(period);
        }
        shared.hooks.quit.store(true, Ordering::Relaxed);
        *shared.log.lock().unwrap_or_else(|e| e.into_inner()) = None;
        let inference = match policy {
            Ok(h) => h.join().unwrap_or_else(|_| Histogram::new(1)),
            Err(_) => Histogram::new(1),
        };
        RunReport {
            ticks: self.stats.clone(),
            inference,
            mode: self.safety.mode(),
            transitions: shared.transitions().into_iter().map(|e| e.tr).collect(),
            driver: self.driver.stats(),
            controller: self.controller.stats,
            log_dropped: self.log.as_ref().map_or(0, |l| l.dropped()),
            policy_version: shared.policy_version.load(Ordering::Relaxed),
            policy_loads: shared.policy_loads.load(Ordering::Relaxed),
        }
    }

    fn cmd_damping(&mut self) {
        for m in self.cmd.motor_cmd.iter_mut().take(NUM_JOINTS) {
            m.mode = MODE_SERVO;
            m.q = POS_STOP_F;
            m.dq = 0.0;
            m.tau = 0.0;
            m.kp = 0.0;
            m.kd = self.cfg.safety.damping_kd as f32;
        }
        let _ = self.driver.send(&self.cmd);
    }
}

//! Building both halves of the robot process (1 kHz runtime, policy worker) for a policy.

use super::shared::{PolicyInput, PolicyOutput};
use super::{
    prepare::effective_limits, prepare_policy, Histogram, Hooks, PolicyWorker, Runtime,
    RuntimeConfig, RuntimeError, Shared, Status, TickStats,
};
use crate::a1::{LowCmd, LowState, RobotDriver};
use crate::action::NUM_ACTIONS;
use crate::command::CommandSource;
use crate::estimator::{Estimate, Estimator};
use crate::feedback::CommandFeedback;
use crate::kinematics::LegKinematics;
use crate::policy::PolicyFile;
use crate::runlog::LogSink;
use crate::safety::{Mode, Safety};
use crate::state::RobotState;
use crate::{NUM_JOINTS, NUM_LEGS};
use std::sync::atomic::{AtomicBool, AtomicU64};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tracing::info;

/// Build both halves of the robot process for a (verified) policy.
pub fn build<D: RobotDriver>(
    driver: D,
    policy: &PolicyFile,
    commands: Box<dyn CommandSource>,
    mut cfg: RuntimeConfig,
    log: Option<LogSink>,
) -> Result<(Runtime<D>, PolicyWorker, Arc<Shared>), RuntimeError> {
    let mut prepared = prepare_policy(policy)?;
    if let Some(f) = &cfg.feedback {
        f.validate()
            .map_err(|e| RuntimeError::Config(e.to_string()))?;
    }
    let limits = effective_limits(
        &cfg.limits,
        prepared.trained.as_ref(),
        cfg.feedback.as_ref(),
    )?;
    prepared.worker.limits = limits;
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
        foot_force_raw: [0.0; NUM_LEGS],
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
        base_limits: cfg.limits,
        feedback: cfg.feedback,
        log: Mutex::new(log.clone()),
    });
    let dt = 1.0 / ctl.pd_hz as f64;
    if let Some(f) = &cfg.feedback {
        info!(k_i = ?f.k_i, b_max = ?f.b_max, "command feedback on");
    }
    info!(vx = ?limits.vx, vy = ?limits.vy, yaw_rate = ?limits.yaw_rate, h = ?limits.h, g_c = ?limits.g_c, "command box");
    let feedback = cfg.feedback.map(CommandFeedback::new);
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
        command: limits.clamp_velocity([0.0; 3]),
        h_gc_target: [
            config.foot.h.clamp(limits.h[0], limits.h[1]),
            config.foot.g_c.clamp(limits.g_c[0], limits.g_c[1]),
        ],
        limits,
        clamp_warned: [false; 3],
        foot_force_raw: [0.0; NUM_LEGS],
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
            policy_ticks: 0,
            stance_ticks: [0; NUM_LEGS],
            est_vx_sum: 0.0,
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

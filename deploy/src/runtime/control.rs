//! The 1 kHz I/O and control thread: state in, safety FSM, targets out, policy installs.

use super::realtime::{self, RealtimeReport};
use super::shared::PolicyInput;
use super::{
    Histogram, PolicyWorker, RunReport, RuntimeConfig, Shared, Status, TickStats, TransitionEvent,
};
use crate::a1::wire::{MODE_SERVO, NUM_MOTOR_SLOTS};
use crate::a1::{LowCmd, LowState, RobotDriver, POS_STOP_F};
use crate::command::{Command, CommandSource};
use crate::controller::Controller;
use crate::cpg::{CpgSetpoints, CpgState};
use crate::estimator::{Estimate, Estimator, EstimatorInput};
use crate::kinematics::LegKinematics;
use crate::runlog::{EventRecord, LogRecord, LogSink, TickRecord};
use crate::safety::{Fault, Mode, Request, Safety, TickInputs, Transition};
use crate::state::RobotState;
use crate::{NUM_JOINTS, NUM_LEGS};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tracing::{error, info, warn};

/// The 1 kHz side.
pub struct Runtime<D: RobotDriver> {
    pub(super) driver: D,
    pub(super) commands: Box<dyn CommandSource>,
    /// The controller (public for inspection).
    pub controller: Controller,
    pub(super) safety: Safety,
    pub(super) estimator: Estimator,
    pub(super) kin: LegKinematics,
    pub(super) cfg: RuntimeConfig,
    pub(super) shared: Arc<Shared>,
    pub(super) log: Option<LogSink>,
    pub(super) kp: f64,
    pub(super) kd: f64,
    pub(super) dt: f64,
    pub(super) period: Duration,
    // Latest inputs.
    pub(super) low_state: LowState,
    pub(super) state_at: Option<Instant>,
    pub(super) robot: RobotState,
    pub(super) est: Estimate,
    pub(super) command: [f64; 3],
    pub(super) h_gc_target: [f64; 2],
    /// The command box of the installed policy (its trained box within `cfg.limits`).
    pub(super) limits: crate::command::CommandLimits,
    pub(super) clamp_warned: [bool; 3],
    pub(super) foot_force_raw: [f64; NUM_LEGS],
    // Stand-up ramp.
    pub(super) stand_from: [f64; NUM_JOINTS],
    pub(super) stand_to: [f64; NUM_JOINTS],
    // Policy exchange.
    pub(super) input_seq: u64,
    pub(super) output_seq: u64,
    pub(super) output_at: Option<Instant>,
    pub(super) pending_fault: Option<Fault>,
    pub(super) driver_errors: u64,
    pub(super) last_clamped: u64,
    pub(super) cmd: LowCmd,
    pub(super) q_cmd: [f64; NUM_JOINTS],
    /// Timing.
    pub stats: TickStats,
    pub(super) last_tick: Option<Instant>,
    pub(super) last_work_us: f64,
    pub(super) last_period_us: f64,
    pub(super) quit: bool,
    pub(super) deferred_logged: bool,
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
        self.limits = p.worker.limits;
        self.command = self.limits.clamp_velocity(self.command);
        self.h_gc_target = [
            self.h_gc_target[0].clamp(self.limits.h[0], self.limits.h[1]),
            self.h_gc_target[1].clamp(self.limits.g_c[0], self.limits.g_c[1]),
        ];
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
        let clamped = self.limits.clamp(c);
        let kind = match c {
            Command::Velocity(_) => Some(0),
            Command::Height(_) => Some(1),
            Command::Clearance(_) => Some(2),
            _ => None,
        };
        if let Some(k) = kind {
            // One line when a kind of command starts being clamped, not one per message.
            if clamped != c && !self.clamp_warned[k] {
                warn!(
                    ?c,
                    ?clamped,
                    "command clamped to the box the policy was trained for"
                );
            }
            self.clamp_warned[k] = clamped != c;
        }
        match clamped {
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
                self.foot_force_raw = ls.foot_force.map(|f| f as f64);
                let (ff, contact) = self.cfg.contacts.sense(self.foot_force_raw);
                r.foot_contact = contact;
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
                self.stats.policy_ticks += 1;
                for leg in 0..NUM_LEGS {
                    self.stats.stance_ticks[leg] += self.robot.foot_contact[leg] as u64;
                }
                self.stats.est_vx_sum += self.est.v_body[0];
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
                foot_force_raw: self.foot_force_raw,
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
    ///
    /// With [`RuntimeConfig::realtime`] set, this thread enters real-time mode
    /// ([`realtime::enter`]: SCHED_FIFO, CPU affinity, `mlockall`) and sleeps to absolute
    /// deadlines with a short spin ([`realtime::sleep_until`]); it is put back to normal
    /// before returning. The policy thread is spawned before that (so it inherits neither
    /// the priority nor the pinning) and, only if this thread was granted SCHED_FIFO,
    /// applies [`RealtimeRequest::policy_thread`](super::RealtimeRequest::policy_thread)
    /// itself. Refused → normal mode (the relative sleeps), one log line; the report says
    /// which mode ran on each thread.
    pub fn run(mut self, worker: PolicyWorker, policy_hz: u32) -> RunReport {
        let shared = self.shared.clone();
        let (rt_tx, rt_rx) = std::sync::mpsc::sync_channel(1);
        let policy = std::thread::Builder::new()
            .name("policy".into())
            .spawn(move || worker.run_with(policy_hz, rt_rx.recv().ok().flatten()));
        let rt_guard = realtime::enter(self.cfg.realtime.as_ref());
        let policy_rt = self
            .cfg
            .realtime
            .filter(|_| rt_guard.is_realtime())
            .and_then(|r| r.policy_thread());
        let _ = rt_tx.send(policy_rt);
        let spin = rt_guard.spin();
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
                match spin {
                    Some(spin) => realtime::sleep_until(next, spin),
                    None => std::thread::sleep(next - now),
                }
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
        let (inference, policy_realtime) = match policy {
            Ok(h) => h
                .join()
                .unwrap_or_else(|_| (Histogram::new(1), RealtimeReport::normal())),
            Err(_) => (Histogram::new(1), RealtimeReport::normal()),
        };
        let realtime = rt_guard.report().clone();
        drop(rt_guard);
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
            realtime,
            policy_realtime,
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

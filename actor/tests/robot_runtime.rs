//! End to end: the real robot runtime (`deploy::runtime`, `UdpDriver`) against the real
//! `sim-a1` binary over 127.0.0.1 (lockstep: one physics step per command; the runtime
//! runs on the wall clock at 1 kHz). Tests run one at a time (a lock) so their timing does
//! not interfere.
//!
//! - stand up from Passive to the standing pose;
//! - run a random-weight policy for 2 s without faults; change h 0.30 → 0.20 → 0.30 while
//!   running: the commanded foot z and the trunk height follow, the robot does not fall;
//! - every fault → Damping; latency measured from the injection to the transition;
//! - the shipped omni policy turning on command through the robot runtime, with and
//!   without the command feedback loop (`deploy::feedback`).

use crate::common;

use deploy::a1::UdpDriver;
use deploy::command::{ChannelCommands, Command};
use deploy::runtime::{self, RunReport, RuntimeConfig, Shared, TransitionEvent};
use deploy::safety::{Fault, Mode, NonFiniteIn, Reason};
use std::sync::atomic::Ordering;
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

static SERIAL: Mutex<()> = Mutex::new(());

struct Rig {
    sim: common::SimProc,
    shared: Arc<Shared>,
    cmd: Sender<Command>,
    handle: Option<JoinHandle<RunReport>>,
}

impl Rig {
    fn start(cfg: RuntimeConfig) -> Self {
        Self::start_with(cfg, common::random_policy(7))
    }

    fn start_with(cfg: RuntimeConfig, policy: deploy::policy::PolicyFile) -> Self {
        let sim = common::SimProc::spawn(true, 10);
        let driver = UdpDriver::new(sim.addr, "127.0.0.1:0".parse().unwrap()).unwrap();
        let (cmd, src) = ChannelCommands::new();
        let (rt, worker, shared) =
            runtime::build(driver, &policy, Box::new(src), cfg, None).unwrap();
        let hz = policy.meta.control.policy_hz;
        let handle = std::thread::spawn(move || rt.run(worker, hz));
        Self {
            sim,
            shared,
            cmd,
            handle: Some(handle),
        }
    }

    /// The transitions so far, as text.
    fn transitions_text(&self) -> Vec<String> {
        self.shared
            .transitions()
            .iter()
            .map(|t| t.tr.to_string())
            .collect()
    }

    fn wait_mode(&self, mode: Mode, timeout_s: f64) {
        let deadline = Instant::now() + Duration::from_secs_f64(timeout_s);
        while self.shared.status().mode != mode {
            assert!(
                Instant::now() < deadline,
                "mode {:?} not reached; transitions {:?}",
                mode,
                self.transitions_text()
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Wait for the transition to Damping.
    fn damping(&self) -> TransitionEvent {
        let deadline = Instant::now() + Duration::from_secs(1);
        loop {
            if let Some(e) = self
                .shared
                .transitions()
                .into_iter()
                .find(|e| e.tr.to == Mode::Damping)
            {
                return e;
            }
            assert!(Instant::now() < deadline, "no damping within 1 s");
            std::thread::sleep(Duration::from_micros(500));
        }
    }

    fn stop(mut self) -> RunReport {
        self.shared.hooks.quit.store(true, Ordering::SeqCst);
        self.handle.take().unwrap().join().unwrap()
    }
}

fn fast_cfg() -> RuntimeConfig {
    let mut c = RuntimeConfig {
        autostart: true,
        ..RuntimeConfig::default()
    };
    c.safety.stand_up_s = 0.5;
    c
}

#[test]
fn stand_up_run_policy_and_change_height() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut cfg = RuntimeConfig::default();
    // Timeouts are not under test here (see fault_cfg); a loaded 2-core CI box can
    // deschedule a thread for well over 100 ms, so give this walk-through ample slack.
    cfg.safety.state_timeout_s = 0.5;
    cfg.safety.policy_timeout_periods = 50.0;
    let rig = Rig::start(cfg);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(rig.shared.status().mode, Mode::Passive);
    rig.cmd.send(Command::Stand).unwrap();
    rig.wait_mode(Mode::StandUp, 1.0);
    std::thread::sleep(Duration::from_millis(2300));
    let s = rig.shared.status();
    eprintln!("transitions {:?}", rig.transitions_text());
    let err = (0..12)
        .map(|j| (s.robot.joint_pos[j] - s.q_cmd[j]).abs())
        .fold(0.0, f64::max);
    eprintln!("stand-up: max joint error {err:.4} rad at the end of the ramp");
    // Kp 100 under the robot's weight: the loaded joints sag by up to ~0.1 rad.
    assert!(err < 0.15, "joint error after stand-up {err}");
    let t = rig.sim.last_truth().unwrap();
    let trs = rig.transitions_text();
    assert_eq!(s.mode, Mode::StandUp, "{trs:?}");
    assert!(
        t.pos[2] > 0.27 && !t.fallen,
        "standing trunk height {:?}",
        t.pos
    );

    rig.cmd.send(Command::Walk).unwrap();
    rig.wait_mode(Mode::Policy, 0.5);
    std::thread::sleep(Duration::from_secs(2));
    assert_eq!(rig.shared.status().mode, Mode::Policy, "no fault for 2 s");

    for h in [0.20, 0.30] {
        rig.cmd.send(Command::Height(h)).unwrap();
        std::thread::sleep(Duration::from_millis(1500));
        let s = rig.shared.status();
        let trs = rig.transitions_text();
        assert_eq!(s.mode, Mode::Policy, "{trs:?}");
        assert!(
            (s.h_gc[0] - h).abs() < 1e-9,
            "h ramped to {h}: {}",
            s.h_gc[0]
        );
        // Lowest commanded foot: −h (stance) up to −h + g_c (swing), plus the g_p dip.
        let low = s.foot_z_cmd.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(
            low > -h - 0.015 && low < -h + 0.075,
            "commanded foot z {:?} for h {h}",
            s.foot_z_cmd
        );
        let t = rig.sim.last_truth().unwrap();
        eprintln!(
            "h {h}: foot z cmd {:?}, trunk z {:.3}",
            s.foot_z_cmd, t.pos[2]
        );
        assert!(!t.fallen, "fell at h {h}");
        assert!(
            t.pos[2] < h + 0.02 + 0.03 && t.pos[2] > h + 0.02 - 0.09,
            "trunk z {}",
            t.pos[2]
        );
    }
    let report = rig.stop();
    let faults: Vec<_> = report
        .transitions
        .iter()
        .filter(|t| matches!(t.reason, Reason::Fault(f) if f != Fault::OperatorStop))
        .collect();
    assert!(faults.is_empty(), "faults: {faults:?}");
    eprintln!(
        "ticks {} overruns {} period p50/p99/max {}/{}/{} µs, inference p50/p99 {}/{} µs",
        report.ticks.ticks,
        report.ticks.overruns,
        report.ticks.period.quantile(0.5),
        report.ticks.period.quantile(0.99),
        report.ticks.period.max(),
        report.inference.quantile(0.5),
        report.inference.quantile(0.99)
    );
}

/// Config of the fault tests: 0.5 s ramp, autostart. The machine running the tests is
/// shared and not real-time (load ≈ 7 on 2 cores while a training run goes on), so the
/// timeouts that are *not* under test are relaxed to 100 ms; the one under test keeps the
/// robot default (state 10 ms, policy 3 periods).
fn fault_cfg(keep_state_timeout: bool, keep_policy_timeout: bool) -> RuntimeConfig {
    let mut c = fast_cfg();
    if !keep_state_timeout {
        c.safety.state_timeout_s = 0.1;
    }
    if !keep_policy_timeout {
        c.safety.policy_timeout_periods = 10.0;
    }
    c
}

struct FaultResult {
    /// Wall clock from the injection to the transition's tick.
    wall: Duration,
    /// For simulator injections: robot ticks (ms) from the first LowState carrying the
    /// fault to the one in hand at the transition, + 1 (the tick that read it).
    sim_ms: Option<f64>,
    ev: TransitionEvent,
}

/// Start, stand up, run the policy 0.3 s, inject, wait for Damping. A fault *before*
/// the injection (the box stalled a process beyond a timeout) is retried, up to 4 runs.
fn fault_case(
    name: &str,
    cfg: RuntimeConfig,
    sim_injection: bool,
    inject: impl Fn(&mut Rig) -> Instant,
) -> FaultResult {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for attempt in 1..=4 {
        let mut rig = Rig::start(cfg.clone());
        rig.wait_mode(Mode::Policy, 3.0);
        std::thread::sleep(Duration::from_millis(300));
        if rig.shared.status().mode != Mode::Policy {
            eprintln!(
                "fault {name}: attempt {attempt}: premature {:?}, retrying",
                rig.shared.transitions().last().map(|e| e.tr.to_string())
            );
            rig.stop();
            continue;
        }
        let since = inject(&mut rig);
        let ev = rig.damping();
        let sim_ms = sim_injection
            .then(|| ev.state_tick.wrapping_sub(rig.sim.injection_tick(0)) as f64 / 1000.0 + 1.0);
        std::thread::sleep(Duration::from_millis(20));
        let s = rig.shared.status();
        assert_eq!(s.mode, Mode::Damping, "latched");
        assert_eq!(s.kp, 0.0, "damping: Kp 0");
        rig.stop();
        let wall = ev.at.saturating_duration_since(since);
        eprintln!(
            "fault {name}: {} | wall {:.2} ms from injection | robot ticks {:?} ms | state age {:.2} ms | attempt {attempt}",
            ev.tr.reason,
            wall.as_secs_f64() * 1e3,
            sim_ms,
            ev.state_age_s.unwrap_or(f64::NAN) * 1e3
        );
        return FaultResult { wall, sim_ms, ev };
    }
    panic!("{name}: premature faults on 4 runs");
}

const MS: f64 = 1e-3;

#[test]
fn fault_stale_state() {
    let r = fault_case("stale state", fault_cfg(true, false), false, |r| {
        r.sim.control("silence")
    });
    assert!(
        matches!(r.ev.tr.reason, Reason::Fault(Fault::StaleState { .. })),
        "{}",
        r.ev.tr
    );
    // Defined as more than 10 ms without a state; detected within 10 ms of that.
    let age = r.ev.state_age_s.unwrap();
    assert!(
        age > 10.0 * MS && age < 20.0 * MS,
        "state age at damping {age}"
    );
}

#[test]
fn fault_stale_policy() {
    let r = fault_case("stale policy", fault_cfg(false, true), false, |r| {
        let t = Instant::now();
        r.shared.hooks.stall_policy.store(true, Ordering::SeqCst);
        t
    });
    assert!(
        matches!(r.ev.tr.reason, Reason::Fault(Fault::StalePolicy { .. })),
        "{}",
        r.ev.tr
    );
    // 3 policy periods (30 ms) after the last output, detected within 10 ms.
    assert!(r.wall.as_secs_f64() < 40.0 * MS, "{:?}", r.wall);
}

#[test]
fn fault_nan_action() {
    let r = fault_case("nan action", fault_cfg(false, false), false, |r| {
        let t = Instant::now();
        r.shared.hooks.nan_action.store(true, Ordering::SeqCst);
        t
    });
    assert_eq!(
        r.ev.tr.reason,
        Reason::Fault(Fault::NonFinite(NonFiniteIn::Action))
    );
    // The NaN appears at the next policy step (≤ 10 ms), damping on the next tick.
    assert!(r.wall.as_secs_f64() < 20.0 * MS, "{:?}", r.wall);
}

#[test]
fn fault_excessive_roll() {
    let r = fault_case("roll", fault_cfg(false, false), true, |r| {
        r.sim.control("tip 1.0")
    });
    assert!(
        matches!(r.ev.tr.reason, Reason::Fault(Fault::Tilt { .. })),
        "{}",
        r.ev.tr
    );
    assert!(r.sim_ms.unwrap() <= 10.0, "{:?}", r.sim_ms);
}

#[test]
fn fault_torque_over_limit() {
    // An encoder offset of 1 rad on FR_calf: Kp·1.0 = 100 N·m ≫ 33.5 + 10.
    let r = fault_case("torque", fault_cfg(false, false), true, |r| {
        r.sim.control("qoffset 2 1.0")
    });
    assert!(
        matches!(
            r.ev.tr.reason,
            Reason::Fault(Fault::Torque { joint: 2, .. })
        ),
        "{}",
        r.ev.tr
    );
    assert!(r.sim_ms.unwrap() <= 10.0, "{:?}", r.sim_ms);
}

#[test]
fn fault_operator_stop() {
    let r = fault_case("operator stop", fault_cfg(false, false), false, |r| {
        let t = Instant::now();
        r.cmd.send(Command::Stop).unwrap();
        t
    });
    assert_eq!(r.ev.tr.reason, Reason::Fault(Fault::OperatorStop));
    assert!(r.wall.as_secs_f64() < 10.0 * MS, "{:?}", r.wall);
}

/// Run a shipped policy through the robot runtime (estimator velocity, gyro yaw rate,
/// UDP to `sim-a1`) on `command` for 10 s: the ground truth's mean body-frame (vx, vy,
/// ωz) over the last 6 s, whether it fell, and the transitions.
fn walk_shipped(
    file: &str,
    command: [f64; 3],
    feedback: Option<deploy::feedback::FeedbackConfig>,
) -> ([f64; 3], bool, Vec<String>) {
    let mut cfg = fast_cfg();
    cfg.safety.state_timeout_s = 0.5;
    cfg.safety.policy_timeout_periods = 50.0;
    cfg.feedback = feedback;
    let path = std::path::Path::new("configs/policies").join(file);
    let policy = deploy::policy::PolicyFile::load(actor::resolve_path(&path)).unwrap();
    let rig = Rig::start_with(cfg, policy);
    rig.cmd.send(Command::Velocity(command)).unwrap();
    rig.wait_mode(Mode::Policy, 3.0);
    let t0 = rig.sim.last_truth().map_or(0.0, |t| t.t);
    while rig.sim.last_truth().map_or(0.0, |t| t.t) < t0 + 10.0
        && rig.shared.status().mode == Mode::Policy
    {
        std::thread::sleep(Duration::from_millis(50));
    }
    let trs = rig.transitions_text();
    let truth = rig.sim.truth.lock().unwrap().clone();
    let w: Vec<&common::Truth> = truth
        .iter()
        .filter(|t| t.t > t0 + 4.0 && t.t <= t0 + 10.0)
        .collect();
    let n = w.len().max(1) as f64;
    let v = [
        w.iter().map(|t| t.vel_body[0]).sum::<f64>() / n,
        w.iter().map(|t| t.vel_body[1]).sum::<f64>() / n,
        w.iter().map(|t| t.ang_vel[2]).sum::<f64>() / n,
    ];
    let fell = truth.iter().any(|t| t.fallen);
    rig.stop();
    (v, fell, trs)
}

fn no_fault(trs: &[String]) -> bool {
    !trs.iter().any(|t| t.contains("damping"))
}

/// The shipped forward policy walks through the robot runtime as in `eval` (0.49 m/s):
/// the runtime starts the oscillators at the trot's phase offsets, as training does
/// (θ = 0 on every leg, the earlier start, pitched the robot over within 0.5 s).
#[test]
fn shipped_forward_policy_walks_through_the_robot_runtime() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (v, fell, trs) = walk_shipped("forward_full.safetensors", [0.5, 0.0, 0.0], None);
    eprintln!("forward_full, vx* 0.5 through the runtime: v {v:.3?}, {trs:?}");
    assert!(!fell && no_fault(&trs), "{trs:?}");
    assert!(v[0] > 0.4 && v[0] < 0.6, "vx {}", v[0]);
    assert!(v[2].abs() < 0.2, "yaw rate {}", v[2]);
}

/// The shipped omni policy turns short of ωz* = 0.6 (eval: 0.48 rad/s); the command
/// feedback on the yaw rate (the gyroscope: k_yaw 1/s, no linear-velocity loop, whose
/// measurement would be the estimator's) closes the gap on the robot runtime.
#[test]
fn command_feedback_closes_the_turn_on_the_robot_runtime() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (open, fell_o, trs_o) = walk_shipped("omni_full.safetensors", [0.0, 0.0, 0.6], None);
    let fb = deploy::feedback::FeedbackConfig::with_gains(0.0, 1.0);
    let (closed, fell_c, trs_c) = walk_shipped("omni_full.safetensors", [0.0, 0.0, 0.6], Some(fb));
    eprintln!(
        "omni_full, ωz* 0.6 through the runtime: v {open:.3?} without feedback, {closed:.3?} with"
    );
    assert!(!fell_o && no_fault(&trs_o), "{trs_o:?}");
    assert!(!fell_c && no_fault(&trs_c), "{trs_c:?}");
    assert!(open[2] < 0.56, "turn without feedback {}", open[2]);
    assert!(
        (closed[2] - 0.6).abs() < 0.05,
        "turn with feedback {}",
        closed[2]
    );
}

/// Measurement, not a check (`cargo test --release -p actor --test robot_runtime --
/// --ignored --nocapture`): every shipped policy through the robot runtime against
/// `sim-a1` (estimator velocity, UDP, the runtime's own clock), 10 s per command, with
/// and without the yaw-rate feedback; one JSON line per run (docs/results.md).
#[test]
#[ignore]
fn shipped_policies_through_the_runtime_table() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let forward = [[0.5, 0.0, 0.0]];
    let table_ii = [
        [0.5, 0.0, 0.0],
        [0.0, 0.5, 0.0],
        [0.5, 0.5, 0.0],
        [0.0, 0.0, 0.6],
    ];
    let runs: [(&str, &[[f64; 3]]); 6] = [
        ("forward_full.safetensors", &forward),
        ("forward_full_rand.safetensors", &forward),
        ("forward_medium.safetensors", &forward),
        ("forward_minimal.safetensors", &forward),
        ("jointpd_special.safetensors", &forward),
        ("omni_full.safetensors", &table_ii),
    ];
    for (file, commands) in runs {
        let omni = file.starts_with("omni");
        // The loops each policy can use: the axes it was trained to follow (the runtime
        // refuses a yaw loop on a forward-only policy, trained with ωz* = 0).
        let loops: &[&str] = if omni {
            &["", "0,0,1", "1,1,1"]
        } else if file.starts_with("forward_minimal") {
            &[""] // trained at vx* = 0.5 only
        } else {
            &["", "1,0,0"]
        };
        for &c in commands {
            for &l in loops {
                let fb =
                    (!l.is_empty()).then(|| deploy::feedback::FeedbackConfig::parse(l).unwrap());
                let (v, fell, trs) = walk_shipped(file, c, fb);
                let fault = trs.iter().find(|t| t.contains("damping")).cloned();
                println!(
                    "{}",
                    serde_json::json!({"bench": "runtime_walk", "policy": file, "command": c,
                        "feedback": l, "v": v, "fell": fell, "fault": fault})
                );
            }
        }
    }
}

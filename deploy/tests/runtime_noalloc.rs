//! The 1 kHz tick (`Runtime::tick_at`) and the policy step (`PolicyWorker::step`) do not
//! allocate in steady state: counting global allocator over 3000 Policy-mode ticks with a
//! state every tick, a policy output every 10 ticks, operator commands (velocity, h, g_c)
//! (from a channel and from the zenoh command queue, merged) and the MCAP log channel (full →
//! drop path included); a policy queued while walking is not installed and costs nothing. This binary holds this single
//! test; allocations are counted only while `tick_at` / `step` run (the test's own
//! channel sends and state injections are outside); no tracing subscriber is installed.

use deploy::a1::{DryRunDriver, LowState, RobotDriver};
use deploy::command::{robot_commands, ChannelCommands, Command, CommandSource, MergedCommands};
use deploy::runlog::LogSink;
use deploy::runtime::{self, RuntimeConfig};
use deploy::safety::Mode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

#[path = "support/counting.rs"]
mod counting;

use counting::{Counting, ALLOCS, COUNT};

#[global_allocator]
static GLOBAL: Counting = Counting;

fn state(tick: u32, q: &[f64; 12]) -> LowState {
    let mut s = LowState {
        tick,
        ..LowState::default()
    };
    s.imu.quaternion = [1.0, 0.0, 0.0, 0.0];
    s.imu.accelerometer = [0.0, 0.0, 9.81];
    for j in 0..12 {
        s.motor_state[j].q = q[j] as f32;
    }
    s.foot_force = [60; 4];
    s
}

#[test]
fn tick_and_policy_step_do_not_allocate() {
    let policy = counting::constant_policy(0.001);
    let (tx, src) = ChannelCommands::new();
    let (ztx, zsrc) = robot_commands(8);
    let sources: Vec<Box<dyn CommandSource>> = vec![Box::new(src), Box::new(zsrc)];
    let src = MergedCommands(sources);
    let (sink, _rx) = LogSink::channel(500);
    let mut cfg = RuntimeConfig::default();
    cfg.safety.stand_up_s = 0.05;
    // The command feedback loop runs in the measured policy steps too.
    cfg.feedback = Some(deploy::feedback::FeedbackConfig::with_gains(1.0, 1.0));
    let (mut rt, mut worker, shared) =
        runtime::build(DryRunDriver::new(), &policy, Box::new(src), cfg, Some(sink)).unwrap();
    let t0 = Instant::now();
    let mut k = 0u32;
    let mut q = *rt.controller.q_des();
    let mut run = |rt: &mut runtime::Runtime<DryRunDriver>,
                   worker: &mut runtime::PolicyWorker,
                   n: u32,
                   q: &mut [f64; 12]| {
        for _ in 0..n {
            k += 1;
            // The robot follows its targets exactly (a perfect PD), so no fault fires.
            let cmd_q = rt.driver().last_cmd().map(|c| c.motor_cmd);
            if let Some(m) = cmd_q {
                for j in 0..12 {
                    if m[j].kp > 0.0 {
                        q[j] = m[j].q as f64;
                    }
                }
            }
            let s = state(k * 1000, q);
            rt.driver_mut().inject(s);
            COUNT.store(true, Ordering::SeqCst);
            rt.tick_at(t0 + Duration::from_millis(k as u64));
            if k.is_multiple_of(10) {
                worker.step();
            }
            COUNT.store(false, Ordering::SeqCst);
        }
    };
    run(&mut rt, &mut worker, 20, &mut q);
    tx.send(Command::Stand).unwrap();
    run(&mut rt, &mut worker, 100, &mut q);
    tx.send(Command::Walk).unwrap();
    run(&mut rt, &mut worker, 1000, &mut q);
    assert_eq!(rt.mode(), Mode::Policy);

    shared
        .offer_policy(runtime::prepare_policy(&policy).unwrap())
        .unwrap();
    let before = ALLOCS.load(Ordering::SeqCst);
    for i in 0..3 {
        assert!(ztx.offer(broker::RobotCommand {
            vx: 0.2,
            vy: 0.1,
            yaw_rate: 0.0,
            h: 0.27,
            g_c: 0.08,
            stop: false,
        }));
        tx.send(Command::Velocity([0.3, 0.0, 0.1 * i as f64]))
            .unwrap();
        tx.send(Command::Height(0.28 - 0.01 * i as f64)).unwrap();
        tx.send(Command::Clearance(0.08)).unwrap();
        run(&mut rt, &mut worker, 1000, &mut q);
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    assert_eq!(rt.mode(), Mode::Policy, "no fault during the measurement");
    // The robot of this test stands still (zero velocity in every LowState), so the
    // loop winds the last command's vx up to its limit.
    let trim = worker.feedback_trim().expect("feedback on");
    assert!(trim[0] > 0.25, "trim {trim:?}");
    assert_eq!(
        shared.policy_loads.load(Ordering::SeqCst),
        0,
        "not while walking"
    );
    assert!(shared.pending_policy_version().is_some());
    assert_eq!(ztx.counters.queued.load(Ordering::SeqCst), 3);
    assert!(rt.driver().stats().sent >= 4000);
    assert_eq!(
        after - before,
        0,
        "tick/policy step allocated {} times",
        after - before
    );
}

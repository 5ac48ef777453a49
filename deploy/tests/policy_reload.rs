//! Policy (re)load rules of the runtime (`Shared::offer_policy`), driven tick by tick with
//! the dry-run driver: a policy offered while walking or damping waits in the queue and is
//! installed only in Passive (or StandUp when the standing pose and gains are unchanged);
//! `walk` is refused until the policy thread has switched networks; the new network's
//! actions are what the runtime applies afterwards; other control rates are refused.

use deploy::a1::{DryRunDriver, LowState};
use deploy::command::{ChannelCommands, Command};
use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, PolicyFile, PolicyMeta};
use deploy::runlog::{LogRecord, LogSink};
use deploy::runtime::{self, PolicyWorker, Runtime, RuntimeConfig};
use deploy::safety::Mode;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, Sender};
use std::time::{Duration, Instant};

fn policy(version: u64, mu_bias: f32) -> PolicyFile {
    let layout = ObsSpace::Minimal.layout();
    let d = layout.dim();
    let mut meta = PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
    meta.policy_version = version;
    let sizes = [d, 16, 12];
    let layers = sizes
        .windows(2)
        .enumerate()
        .map(|(k, w)| {
            let b = if k == 1 {
                (0..12)
                    .map(|i| if i < 4 { mu_bias } else { -0.5 })
                    .collect()
            } else {
                vec![0.0; w[1]]
            };
            (vec![0.0f32; w[0] * w[1]], b)
        })
        .collect();
    let mut p = PolicyFile {
        meta,
        layers,
        obs_mean: vec![0.0; d],
        obs_std: vec![1.0; d],
    };
    p.meta.sha256_of_tensors = p.compute_sha256().unwrap();
    p
}

struct Bench {
    rt: Runtime<DryRunDriver>,
    worker: PolicyWorker,
    shared: std::sync::Arc<runtime::Shared>,
    tx: Sender<Command>,
    log: Receiver<LogRecord>,
    t0: Instant,
    k: u32,
    q: [f64; 12],
}

impl Bench {
    fn new() -> Self {
        let (tx, src) = ChannelCommands::new();
        let (sink, log) = LogSink::channel(100_000);
        let mut cfg = RuntimeConfig::default();
        cfg.safety.stand_up_s = 0.05;
        let p = policy(1, -0.8);
        let (rt, worker, shared) =
            runtime::build(DryRunDriver::new(), &p, Box::new(src), cfg, Some(sink)).unwrap();
        let q = *rt.controller.q_des();
        Self {
            rt,
            worker,
            shared,
            tx,
            log,
            t0: Instant::now(),
            k: 0,
            q,
        }
    }

    /// `n` ticks; the robot follows its position targets; a policy step every 10 ticks
    /// unless `policy_steps` is false.
    fn run(&mut self, n: u32, policy_steps: bool) {
        for _ in 0..n {
            self.k += 1;
            if let Some(c) = self.rt.driver().last_cmd() {
                for j in 0..12 {
                    if c.motor_cmd[j].kp > 0.0 {
                        self.q[j] = c.motor_cmd[j].q as f64;
                    }
                }
            }
            let mut s = LowState {
                tick: self.k * 1000,
                ..LowState::default()
            };
            s.imu.quaternion = [1.0, 0.0, 0.0, 0.0];
            s.imu.accelerometer = [0.0, 0.0, 9.81];
            for j in 0..12 {
                s.motor_state[j].q = self.q[j] as f32;
            }
            s.foot_force = [60; 4];
            self.rt.driver_mut().inject(s);
            self.rt
                .tick_at(self.t0 + Duration::from_millis(self.k as u64));
            if policy_steps && self.k.is_multiple_of(10) {
                self.worker.step();
            }
        }
    }

    fn cmd(&mut self, c: Command) {
        self.tx.send(c).unwrap();
        self.run(1, false);
    }

    fn version(&self) -> u64 {
        self.shared.policy_version.load(Ordering::SeqCst)
    }

    /// Newest logged action (policy rate).
    fn last_action(&self) -> Option<[f32; 12]> {
        self.log
            .try_iter()
            .filter_map(|r| match r {
                LogRecord::Policy(p) => Some(p.action),
                _ => None,
            })
            .last()
    }

    fn events(&self) -> Vec<String> {
        self.log
            .try_iter()
            .filter_map(|r| match r {
                LogRecord::Event(e) => Some(e.text().to_string()),
                _ => None,
            })
            .collect()
    }
}

#[test]
fn policies_load_only_in_passive_or_standup() {
    let mut b = Bench::new();
    b.run(20, true);
    b.cmd(Command::Stand);
    b.run(100, true);
    b.cmd(Command::Walk);
    b.run(200, true);
    assert_eq!(b.rt.mode(), Mode::Policy);
    let a1 = b.last_action().unwrap();
    assert!((a1[0] + 0.8).abs() < 1e-6, "policy 1 output {a1:?}");

    // Walking: queued, not installed.
    assert_eq!(
        b.shared
            .offer_policy(runtime::prepare_policy(&policy(2, 0.3)).unwrap())
            .unwrap(),
        None
    );
    // Newest wins in the queue.
    assert_eq!(
        b.shared
            .offer_policy(runtime::prepare_policy(&policy(3, 0.6)).unwrap())
            .unwrap(),
        Some(2)
    );
    b.run(300, true);
    assert_eq!(b.rt.mode(), Mode::Policy);
    assert_eq!(b.version(), 1, "never while walking");
    assert_eq!(b.shared.pending_policy_version(), Some(3));
    let a = b.last_action().unwrap();
    assert!((a[0] + 0.8).abs() < 1e-6, "still policy 1: {a:?}");

    // Damping: still queued.
    b.cmd(Command::Stop);
    b.run(50, true);
    assert_eq!(b.rt.mode(), Mode::Damping);
    assert_eq!(b.version(), 1, "never while damping");

    // Passive: installed at once.
    b.cmd(Command::Passive);
    assert_eq!(b.rt.mode(), Mode::Passive);
    assert_eq!(b.version(), 3);
    assert_eq!(b.shared.policy_loads.load(Ordering::SeqCst), 1);
    assert_eq!(b.shared.pending_policy_version(), None);
    let ev = b.events();
    assert!(
        ev.iter()
            .any(|e| e.contains("policy v3 installed in passive")),
        "{ev:?}"
    );

    // Walk is refused until the policy thread switched networks.
    b.cmd(Command::Stand);
    b.run(100, false);
    b.cmd(Command::Walk);
    assert_eq!(b.rt.mode(), Mode::StandUp, "walk before the worker swapped");
    b.worker.step();
    b.cmd(Command::Walk);
    assert_eq!(b.rt.mode(), Mode::Policy);
    b.run(100, true);
    let a3 = b.last_action().unwrap();
    assert!((a3[0] - 0.6).abs() < 1e-6, "policy 3 output {a3:?}");

    // StandUp with identical pose and gains: installed there; with other gains it waits
    // for Passive.
    b.cmd(Command::Stop);
    b.cmd(Command::Passive);
    b.cmd(Command::Stand);
    b.run(10, true);
    b.shared
        .offer_policy(runtime::prepare_policy(&policy(4, 0.1)).unwrap())
        .unwrap();
    b.run(1, true);
    assert_eq!(b.rt.mode(), Mode::StandUp);
    assert_eq!(b.version(), 4, "same pose and gains: installed in StandUp");
    let mut hard = policy(5, 0.1);
    hard.meta.control.kp = 60.0;
    hard.meta.sha256_of_tensors = hard.compute_sha256().unwrap();
    b.shared
        .offer_policy(runtime::prepare_policy(&hard).unwrap())
        .unwrap();
    b.run(20, true);
    assert_eq!(b.version(), 4, "other Kp: not during the ramp");
    b.cmd(Command::Passive);
    assert_eq!(b.version(), 5);
    b.run(5, true);
    b.cmd(Command::Stand);
    b.run(5, true);
    let kp = b.rt.driver().last_cmd().unwrap().motor_cmd[0].kp;
    assert_eq!(kp, 60.0, "new Kp on the wire");

    // Other control rates: refused.
    let mut fast = policy(6, 0.1);
    fast.meta.control.policy_hz = 50;
    fast.meta.sha256_of_tensors = fast.compute_sha256().unwrap();
    assert!(b
        .shared
        .offer_policy(runtime::prepare_policy(&fast).unwrap())
        .is_err());
}

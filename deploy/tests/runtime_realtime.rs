//! The optional real-time mode of `Runtime::run` (`RuntimeConfig::realtime`), with the
//! dry-run driver for ~0.3 s: the report says which mode ran, and that matches what the
//! 1 kHz thread saw from inside (a command source that reads the thread's scheduling policy,
//! priority and CPU on every tick); refused or not, the ticks run and the caller's thread
//! is back to its own scheduling afterwards. Passes where SCHED_FIFO is allowed and where
//! it is refused.

use deploy::a1::DryRunDriver;
use deploy::command::{Command, CommandSource};
use deploy::runtime::{self, RealtimeMode, RealtimeReport, RealtimeRequest, RuntimeConfig};
use std::sync::{Arc, Mutex};

/// What one tick saw from inside: (policy, priority, CPU).
type Seen = (i32, i32, i32);

/// (policy, priority, CPU) of the calling thread.
fn sched_now() -> Seen {
    let mut policy = 0;
    // SAFETY: sched_param is plain data (all-zero valid); the pointers are to live locals;
    // pthread_self() is the calling thread; sched_getcpu takes no arguments.
    unsafe {
        let mut p: libc::sched_param = std::mem::zeroed();
        assert_eq!(
            libc::pthread_getschedparam(libc::pthread_self(), &mut policy, &mut p),
            0
        );
        (policy, p.sched_priority, libc::sched_getcpu())
    }
}

/// CPUs the calling thread may run on.
fn allowed_cpus() -> Vec<usize> {
    // SAFETY: cpu_set_t is plain bits; the size passed is the set's; pid 0 is this thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        assert_eq!(
            libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set),
            0
        );
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

/// A command source that records the scheduling of the thread polling it (the 1 kHz one).
/// It allocates (a Vec push), which is fine here: this is not the no-allocation test.
struct Probe(Arc<Mutex<Vec<Seen>>>);

impl CommandSource for Probe {
    fn poll(&mut self) -> Option<Command> {
        self.0.lock().unwrap().push(sched_now());
        None
    }
}

fn run(req: Option<RealtimeRequest>) -> (runtime::RunReport, Vec<Seen>) {
    let seen = Arc::new(Mutex::new(Vec::with_capacity(4096)));
    let policy =
        deploy::policy::PolicyFile::from_bytes(&crate::common::pattern_policy_bytes(0.0, |_| {}))
            .unwrap();
    let cfg = RuntimeConfig {
        max_seconds: Some(0.3),
        realtime: req,
        ..RuntimeConfig::default()
    };
    let (rt, worker, _shared) = runtime::build(
        DryRunDriver::new(),
        &policy,
        Box::new(Probe(seen.clone())),
        cfg,
        None,
    )
    .unwrap();
    let hz = policy.meta.control.policy_hz;
    let report = rt.run(worker, hz);
    let seen = seen.lock().unwrap().clone();
    (report, seen)
}

fn assert_ticks_ran(report: &runtime::RunReport, seen: &[Seen]) {
    // 0.3 s at 1 kHz; a loaded debug build still manages well over 100 ticks.
    assert!(report.ticks.ticks >= 100, "{} ticks", report.ticks.ticks);
    assert_eq!(seen.len() as u64, report.ticks.ticks, "one poll per tick");
}

#[test]
fn the_report_says_which_mode_ran_and_the_thread_agrees() {
    let before = sched_now();
    let allowed = allowed_cpus();
    let cpu = *allowed.last().unwrap();
    let req = RealtimeRequest {
        priority: 70,
        cpu: Some(cpu),
        lock_memory: true,
        spin_us: 50,
    };
    let (report, seen) = run(Some(req));
    assert_ticks_ran(&report, &seen);
    let r = &report.realtime;
    assert_eq!(r.requested, Some(req));
    let p = &report.policy_realtime;
    match r.mode {
        RealtimeMode::Realtime => {
            assert_eq!(
                (r.priority, r.cpu, r.spin_us),
                (Some(70), Some(cpu), Some(50))
            );
            // Memory locking is best effort: locked, or a reason.
            assert!(r.mlock || r.refused.is_some(), "{r:?}");
            for (k, s) in seen.iter().enumerate() {
                assert_eq!(
                    *s,
                    (libc::SCHED_FIFO, 70, cpu as i32),
                    "tick {k} ran outside real-time mode"
                );
            }
            // The policy thread: SCHED_FIFO below the 1 kHz thread, not pinned.
            assert_eq!(p.mode, RealtimeMode::Realtime, "{p:?}");
            assert_eq!(p.priority, Some(60));
            assert_eq!(p.cpu, None);
        }
        RealtimeMode::Normal => {
            assert!(r.refused.is_some(), "normal mode without a reason: {r:?}");
            assert_eq!((r.priority, r.cpu, r.mlock), (None, None, false));
            assert!(
                seen.iter().all(|s| (s.0, s.1) == (before.0, before.1)),
                "refused, yet the scheduling changed"
            );
            assert_eq!(*p, RealtimeReport::normal());
        }
    }
    // The JSON says the same.
    let j = report.realtime_json();
    assert_eq!(j["requested"], "realtime");
    assert_eq!(j["mode"], r.mode.name());
    assert_eq!(j["policy_thread"]["mode"], p.mode.name());
    // Back to the caller's own scheduling and CPUs.
    assert_eq!((sched_now().0, sched_now().1), (before.0, before.1));
    assert_eq!(allowed_cpus(), allowed);
}

#[test]
fn normal_and_invalid_requests_run_in_normal_mode() {
    let before = sched_now();
    let (report, seen) = run(None);
    assert_ticks_ran(&report, &seen);
    assert_eq!(report.realtime, RealtimeReport::normal());
    assert_eq!(report.policy_realtime, RealtimeReport::normal());
    assert_eq!(report.realtime_json()["requested"], "normal");
    assert!(seen.iter().all(|s| (s.0, s.1) == (before.0, before.1)));

    let bad = RealtimeRequest {
        priority: 0,
        ..RealtimeRequest::default()
    };
    let (report, seen) = run(Some(bad));
    assert_ticks_ran(&report, &seen);
    let r = &report.realtime;
    assert_eq!(r.mode, RealtimeMode::Normal);
    assert_eq!(r.requested, Some(bad));
    assert!(r.refused.as_deref().is_some_and(|w| !w.is_empty()), "{r:?}");
    assert_eq!(report.policy_realtime, RealtimeReport::normal());
    assert!(seen.iter().all(|s| (s.0, s.1) == (before.0, before.1)));
}

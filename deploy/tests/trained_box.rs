//! The policy file's `trained_for` in the robot process: old files load with the ranges
//! unknown (the runtime's defaults); the operator's commands, h and g_c are clamped to the
//! trained box, also for a policy installed later; command feedback on an axis the policy
//! was trained at a single value is refused at build and when such a policy is offered.

use deploy::a1::{DryRunDriver, LowState};
use deploy::command::{ChannelCommands, Command, CommandLimits};
use deploy::feedback::FeedbackConfig;
use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, PolicyError, PolicyFile, PolicyMeta, TrainedFor};
use deploy::runtime::{self, RuntimeConfig};
use std::time::{Duration, Instant};

fn forward() -> TrainedFor {
    TrainedFor {
        vx: [0.2, 1.0],
        vy: [0.0, 0.0],
        yaw_rate: [0.0, 0.0],
        h: [0.22, 0.32],
        g_c: [0.07, 0.12],
        randomization: None,
        observation_noise: false,
        psi_drift_hz: None,
    }
}

fn policy(trained: Option<TrainedFor>) -> PolicyFile {
    let layout = ObsSpace::Full.layout();
    let d = layout.dim();
    let mut meta = PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
    meta.trained_for = trained;
    let sizes = [d, 8, 12];
    let layers = sizes
        .windows(2)
        .map(|w| (vec![0.0f32; w[0] * w[1]], vec![0.0; w[1]]))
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

#[test]
fn trained_for_round_trips_and_old_files_load_without_it() {
    let p = policy(Some(forward()));
    let back = PolicyFile::from_bytes(&p.to_bytes().unwrap()).unwrap();
    assert_eq!(back.meta.trained_for, Some(forward()));
    let old = policy(None);
    let bytes = old.to_bytes().unwrap();
    let back = PolicyFile::from_bytes(&bytes).unwrap();
    assert_eq!(back.meta.trained_for, None);
    assert!(!String::from_utf8_lossy(&bytes).contains("trained_for"));
    let mut bad = forward();
    bad.vx = [1.0, 0.2];
    let mut meta = policy(None).meta;
    meta.trained_for = Some(bad);
    let e = meta.validate().unwrap_err();
    assert!(
        matches!(e, PolicyError::InvalidValue { ref field, .. } if field == "trained_for"),
        "{e}"
    );
}

#[test]
fn limits_are_the_trained_box_within_the_runtime_box() {
    let base = CommandLimits::default();
    let meta = policy(Some(forward())).meta;
    let l = base.for_policy(&meta);
    assert_eq!(l.vx, [0.2, 1.0]);
    assert_eq!(l.vy, [0.0, 0.0]);
    assert_eq!(l.h, [0.22, 0.32]);
    assert_eq!(l.fixed_axes(), [false, true, true]);
    let narrow = CommandLimits {
        vx: [-0.3, 0.3],
        ..base
    };
    assert_eq!(narrow.for_policy(&meta).vx, [0.2, 0.3]);
    // Disjoint: the trained point nearest to the runtime's range.
    let back = CommandLimits {
        vx: [-1.0, -0.5],
        ..base
    };
    assert_eq!(back.for_policy(&meta).vx, [0.2, 0.2]);
    assert_eq!(base.for_policy(&policy(None).meta), base);
}

fn tick(rt: &mut runtime::Runtime<DryRunDriver>, t0: Instant, k: u64) {
    let mut s = LowState {
        tick: k as u32 * 1000,
        ..LowState::default()
    };
    s.imu.quaternion = [1.0, 0.0, 0.0, 0.0];
    s.imu.accelerometer = [0.0, 0.0, 9.81];
    rt.driver_mut().inject(s);
    rt.tick_at(t0 + Duration::from_millis(k));
}

#[test]
fn commands_are_clamped_to_the_trained_box() {
    for (trained, want_v, want_h) in [
        (Some(forward()), [1.0, 0.0, 0.0], 0.22),
        (None, [1.0, 0.5, -0.7], 0.17),
    ] {
        let (tx, src) = ChannelCommands::new();
        let p = policy(trained);
        let (mut rt, _worker, shared) = runtime::build(
            DryRunDriver::new(),
            &p,
            Box::new(src),
            RuntimeConfig::default(),
            None,
        )
        .unwrap();
        let t0 = Instant::now();
        tx.send(Command::Velocity([2.0, 0.5, -0.7])).unwrap();
        tx.send(Command::Height(0.10)).unwrap();
        // 2 s: h ramps at 0.1 m/s toward the clamped target.
        for k in 1..=2000 {
            tick(&mut rt, t0, k);
        }
        let s = shared.status();
        assert_eq!(s.command, want_v);
        assert!((s.h_gc[0] - want_h).abs() < 1e-9, "h {}", s.h_gc[0]);
    }
}

#[test]
fn feedback_on_an_untrained_axis_is_refused() {
    let yaw = FeedbackConfig::parse("0,0,1").unwrap();
    let cfg = RuntimeConfig {
        feedback: Some(yaw),
        ..RuntimeConfig::default()
    };
    let e = runtime::build(
        DryRunDriver::new(),
        &policy(Some(forward())),
        Box::new(deploy::command::NoCommands),
        cfg.clone(),
        None,
    )
    .err()
    .expect("refused");
    let msg = e.to_string();
    assert!(msg.contains("yaw_rate") && msg.contains("0,0,0"), "{msg}");
    // On vx (trained over a range) it is allowed; an old file does not say, so it is too.
    let vx = RuntimeConfig {
        feedback: Some(FeedbackConfig::parse("1,0,0").unwrap()),
        ..RuntimeConfig::default()
    };
    assert!(runtime::build(
        DryRunDriver::new(),
        &policy(Some(forward())),
        Box::new(deploy::command::NoCommands),
        vx,
        None
    )
    .is_ok());
    let (_rt, _w, shared) = runtime::build(
        DryRunDriver::new(),
        &policy(None),
        Box::new(deploy::command::NoCommands),
        cfg,
        None,
    )
    .unwrap();
    // A forward-only policy offered later to a runtime with yaw feedback is refused.
    let pp = runtime::prepare_policy(&policy(Some(forward()))).unwrap();
    let e = shared.offer_policy(pp).unwrap_err().to_string();
    assert!(e.contains("yaw_rate"), "{e}");
    assert_eq!(shared.pending_policy_version(), None);
}

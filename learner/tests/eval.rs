//! The evaluation suite on the zero-output CPG-RL network (the open-loop trot at the
//! action-space centre: μ 1.5, ω 2.25 Hz, ψ 0): velocities, gait figures against the
//! oscillator's known period, on-the-fly h, determinism, and the MCAP / plot outputs.

use actor::config::{ActionSpaceKind, EnvConfig};
use actor::env::obs_layout;
use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, PolicyFile, PolicyMeta};
use learner::eval::{self, Change, EvalSpec, Param};

fn zero(obs: ObsSpace) -> PolicyFile {
    constant(obs, [0.0; 12])
}

/// A CPG-RL network for `obs` that outputs `u` whatever it observes.
fn constant(obs: ObsSpace, u: [f32; 12]) -> PolicyFile {
    let layout = obs_layout(obs, ActionSpaceKind::Cpg);
    let meta = PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
    eval::constant_policy(meta, layout.dim(), u)
}

fn spec(seeds: usize, duration_s: f64) -> EvalSpec {
    EvalSpec {
        seeds,
        duration_s,
        measure_from_s: 3.0,
        ..EvalSpec::default()
    }
}

/// The open-loop trot (zero network, full observation, default environment) evaluated
/// with recording on.
fn recorded_open_loop(seeds: usize, duration_s: f64) -> (eval::EvalResult, eval::Recording) {
    eval::evaluate(
        &zero(ObsSpace::Full),
        &EnvConfig::default(),
        &EvalSpec {
            record: true,
            ..spec(seeds, duration_s)
        },
    )
    .expect("eval")
}

/// `lo < v < hi`, else a failure naming `what` and `v`.
fn assert_between(v: f64, lo: f64, hi: f64, what: &str) {
    assert!(v > lo && v < hi, "{what} {v}");
}

#[test]
fn open_loop_trot_figures() {
    let (r, rec) = recorded_open_loop(3, 10.0);
    assert_eq!(r.falls, 0, "{r:#?}");
    assert_between(r.vx, 0.35, 0.7, "vx");
    assert!(r.vy.abs() < 0.15 && r.wz.abs() < 0.3, "{r:#?}");
    // ω = 2.25 Hz → one touch-down per 1/2.25 s (contacts sampled at 100 Hz).
    assert!((r.period - 1.0 / 2.25).abs() < 0.04, "period {}", r.period);
    assert_between(r.duty_factor, 0.4, 2.5, "DF");
    assert_between(r.body_height, 0.25, 0.34, "height");
    assert_between(r.clearance, 0.02, 0.1, "clearance");
    assert_between(r.cost_of_transport, 0.1, 20.0, "CoT");
    // Recorded at the policy rate for the whole episode.
    assert_eq!(rec.frames.len(), 1000);
    // Desired feet follow the mapping: z = −h + g_c·sinθ in swing.
    let f = &rec.frames[500];
    for l in 0..4 {
        let s = f.theta[l].sin();
        let z = if s > 0.0 {
            -f.h + f.g_c * s
        } else {
            -f.h + 0.01 * s
        };
        assert!(
            (f.foot_des[l][2] - z).abs() < 0.011,
            "leg {l}: {:?}",
            f.foot_des[l]
        );
    }
}

#[test]
fn body_height_follows_h_on_the_fly() {
    let p = zero(ObsSpace::Medium);
    let base = EnvConfig::default();
    let (high, _) = eval::evaluate(&p, &base, &spec(2, 8.0)).expect("eval");
    let lowered = EvalSpec {
        schedule: vec![Change {
            t_s: 1.0,
            param: Param::H,
            value: 0.22,
        }],
        ..spec(2, 8.0)
    };
    let (low, rec) = eval::evaluate(
        &p,
        &base,
        &EvalSpec {
            record: true,
            ..lowered
        },
    )
    .expect("eval");
    assert_eq!(high.falls + low.falls, 0);
    assert!(
        high.body_height - low.body_height > 0.05,
        "h 0.30 → {:.3} m, h 0.22 → {:.3} m",
        high.body_height,
        low.body_height
    );
    assert!(rec.frames[50].h > 0.29 && rec.frames[150].h < 0.23);
}

#[test]
fn evaluation_is_deterministic() {
    let p = zero(ObsSpace::Minimal);
    let s = EvalSpec {
        action_std: vec![0.05],
        ..spec(2, 5.0)
    };
    let (a, _) = eval::evaluate(&p, &EnvConfig::default(), &s).expect("eval");
    let (b, _) = eval::evaluate(&p, &EnvConfig::default(), &s).expect("eval");
    assert_eq!(a.vx.to_bits(), b.vx.to_bits());
    assert_eq!(a.period.to_bits(), b.period.to_bits());
    let other = EvalSpec {
        seed: 7,
        ..s.clone()
    };
    let (c, _) = eval::evaluate(&p, &EnvConfig::default(), &other).expect("eval");
    assert_ne!(a.vx.to_bits(), c.vx.to_bits());
}

#[test]
fn per_action_noise() {
    let p = zero(ObsSpace::Minimal);
    let cfg = EnvConfig::default();
    let run = |std: Vec<f64>| {
        eval::evaluate(
            &p,
            &cfg,
            &EvalSpec {
                action_std: std,
                ..spec(1, 4.0)
            },
        )
    };
    let (det, _) = run(Vec::new()).expect("eval");
    // all-zero stds are the deterministic policy, bit for bit
    let (zeros, _) = run(vec![0.0; 12]).expect("eval");
    assert_eq!(det.vx.to_bits(), zeros.vx.to_bits());
    // noise on the μ outputs only moves the robot differently
    let mut mu_only = vec![0.0; 12];
    mu_only[..4].fill(0.2);
    let (mu, _) = run(mu_only).expect("eval");
    assert_ne!(det.vx.to_bits(), mu.vx.to_bits());
    for bad in [vec![0.1; 5], vec![-0.1], vec![f64::NAN; 12]] {
        let err = run(bad).unwrap_err();
        assert!(err.to_string().contains("action_std"), "{err}");
    }
}

#[test]
fn a_mismatched_config_is_refused() {
    let mut cfg = EnvConfig::default();
    cfg.cpg.d_step = 0.10;
    let err = eval::evaluate(&zero(ObsSpace::Full), &cfg, &spec(1, 4.0)).unwrap_err();
    assert!(err.to_string().contains("d_step"), "{err}");
    let err = eval::evaluate(
        &zero(ObsSpace::Full),
        &EnvConfig::default(),
        &EvalSpec {
            measure_from_s: 5.0,
            ..spec(1, 4.0)
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("measure_from_s"), "{err}");
    for (t_s, value) in [(5.0, f64::NAN), (f64::NAN, 0.2), (-1.0, 0.2), (5.0, 0.0)] {
        let err = eval::evaluate(
            &zero(ObsSpace::Full),
            &EnvConfig::default(),
            &EvalSpec {
                schedule: vec![Change {
                    t_s,
                    param: Param::H,
                    value,
                }],
                ..spec(1, 4.0)
            },
        )
        .unwrap_err();
        assert!(err.to_string().contains("change"), "{err}");
    }
}

#[test]
fn mcap_and_plots_are_written() {
    let dir = std::env::temp_dir().join(format!("cpgrl-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let (_, rec) = recorded_open_loop(1, 4.0);
    let mcap_path = dir.join("eval.mcap");
    eval::write_mcap(&rec, &mcap_path).expect("mcap");
    let bytes = std::fs::read(&mcap_path).expect("read");
    let summary = mcap::Summary::read(&bytes)
        .expect("summary")
        .expect("has summary");
    let topics: Vec<String> = summary.channels.values().map(|c| c.topic.clone()).collect();
    for t in ["/tf", "/joint_states", "/cpg", "/foot"] {
        assert!(topics.iter().any(|x| x == t), "{t} missing in {topics:?}");
    }
    let stats = summary.stats.expect("stats");
    assert_eq!(stats.message_count, 4 * rec.frames.len() as u64);
    let tf = summary
        .channels
        .values()
        .find(|c| c.topic == "/tf")
        .expect("tf");
    assert_eq!(
        tf.schema.as_ref().expect("schema").name,
        "foxglove.FrameTransforms"
    );
    // One /tf message decodes to the base pose of its frame.
    let msg = mcap::MessageStream::new(&bytes)
        .expect("stream")
        .map(|m| m.expect("message"))
        .find(|m| m.channel.topic == "/tf")
        .expect("a tf message");
    let v: serde_json::Value = serde_json::from_slice(&msg.data).expect("json");
    let z = v["transforms"][0]["translation"]["z"].as_f64().expect("z");
    assert!((z - rec.frames[0].base_pos[2]).abs() < 1e-9);
    eval::plot_cpg(&rec, 2.0, &dir.join("fig4.png")).expect("fig4");
    eval::plot_foot_xz(&rec, 2.0, 1.0, &dir.join("fig5.png")).expect("fig5");
    eval::plot_load_sweep(
        &[(
            "zero".into(),
            vec![(0.0, 0.5, 0), (3.0, 0.45, 0), (6.0, f64::NAN, 1)],
        )],
        0.5,
        &dir.join("fig6.png"),
    )
    .expect("fig6");
    for f in ["fig4.png", "fig5.png", "fig6.png"] {
        let len = std::fs::metadata(dir.join(f)).expect(f).len();
        assert!(len > 10_000, "{f}: {len} bytes");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// An open-loop gait held at a stepping direction φ walks that way: with every φ at
/// +π/2 the feet stroke along the hip frame's y (y = −d_step(r−1)cosθ sinφ), the trunk
/// moves to the left, at −π/2 to the right, at π backwards. The amplitude is the
/// lateral-safe μ 1.3 (at μ 1.5 the sideways trot rolls over: docs/results.md, 2d).
#[test]
fn open_loop_gait_walks_in_its_phi_direction() {
    let sp = deploy::cpg::CpgSetpoints {
        mu: [1.3; 4],
        omega_hz: [2.25; 4],
        psi_hz: [0.0; 4],
    };
    let u = deploy::action::CpgActionMap::PAPER.unmap(&sp);
    let policy = constant(ObsSpace::Full, u);
    let run = |phi: f64| {
        let mut cfg = EnvConfig::default();
        cfg.cpg.init_phi = [phi, phi];
        eval::evaluate(&policy, &cfg, &spec(2, 8.0))
            .expect("eval")
            .0
    };
    let left = run(std::f64::consts::FRAC_PI_2);
    assert_eq!(left.falls, 0, "{left:#?}");
    // ψ = 0 holds φ: the reported stepping direction is the one set
    for phi in left.phi.expect("CPG policy") {
        assert!((phi - std::f64::consts::FRAC_PI_2).abs() < 1e-9, "{phi}");
    }
    assert!(left.vy > 0.25 && left.vx.abs() < 0.2, "{left:#?}");
    let right = run(-std::f64::consts::FRAC_PI_2);
    assert_eq!(right.falls, 0, "{right:#?}");
    assert!(right.vy < -0.25 && right.vx.abs() < 0.2, "{right:#?}");
    let back = run(std::f64::consts::PI);
    assert_eq!(back.falls, 0, "{back:#?}");
    assert!(back.vx < -0.25 && back.vy.abs() < 0.1, "{back:#?}");
    // the circular mean of φ = π (either side of the wrap) is ±π, not 0
    for phi in back.phi.expect("CPG policy") {
        assert!(phi.abs() > std::f64::consts::PI - 1e-9, "{phi}");
    }
}

/// The reward summary is the training reward over the window, term by term; with
/// `reward_command` only the tracking terms are scored against the other command.
#[test]
fn reward_summary_and_reward_command() {
    let policy = zero(ObsSpace::Full);
    let base = EnvConfig::default();
    let (r, _) = eval::evaluate(&policy, &base, &spec(2, 6.0)).expect("eval");
    assert_eq!(r.falls, 0);
    assert_eq!(r.reward.command, r.spec.command);
    let names: Vec<&str> = r.reward.terms.keys().map(|k| k.as_str()).collect();
    let mut want = actor::reward::PAPER_TERMS.to_vec();
    want.sort();
    assert_eq!(names, want);
    let sum: f64 = r.reward.terms.values().sum();
    assert!((sum - r.reward.per_step).abs() < 1e-6, "{:?}", r.reward);
    // The open-loop trot walks near 0.5 m/s: its vx kernel is high (0.87 of its weight
    // measured; the gait's sway within a cycle costs the rest), the penalties negative.
    let t = &r.reward.terms;
    assert!(t["track_lin_vel_x"] > 0.8 * 0.75 * 0.01, "{t:?}");
    assert!(t["work"] < 0.0 && t["ang_vel_xy"] < 0.0, "{t:?}");
    for s in &r.per_seed {
        assert!(s.reward_per_step.is_finite() && s.reward_terms.len() == 6);
    }

    // The same command as the reference: the same figures (f32 terms re-summed in f64).
    let same = EvalSpec {
        reward_command: Some(r.spec.command),
        ..spec(2, 6.0)
    };
    let (r2, _) = eval::evaluate(&policy, &base, &same).expect("eval");
    assert!((r2.reward.per_step - r.reward.per_step).abs() < 1e-6);
    assert_eq!(r2.vx, r.vx, "the policy saw the same command");

    // A reference far from the gait: its vx kernel vanishes, nothing else changes.
    let far = EvalSpec {
        reward_command: Some([3.0, 0.0, 0.0]),
        ..spec(2, 6.0)
    };
    let (r3, _) = eval::evaluate(&policy, &base, &far).expect("eval");
    assert_eq!(r3.vx, r.vx);
    assert_eq!(r3.reward.command, [3.0, 0.0, 0.0]);
    assert!(r3.reward.terms["track_lin_vel_x"] < 1e-6, "{:?}", r3.reward);
    for k in [
        "track_lin_vel_y",
        "track_ang_vel_z",
        "lin_vel_z",
        "ang_vel_xy",
        "work",
    ] {
        assert!(
            (r3.reward.terms[k] - r.reward.terms[k]).abs() < 1e-7,
            "{k}: {} vs {}",
            r3.reward.terms[k],
            r.reward.terms[k]
        );
    }
    assert!(r3.reward.per_step < r.reward.per_step - 0.006);
}

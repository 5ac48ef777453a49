//! The policies shipped under `configs/policies/` reach the targets `docs/results.md`
//! quotes for them (issue 7), evaluated with the same `eval` code as the CLI: 10 seeds ×
//! 20 s, measured over the last 15 s, deterministic policy, h 0.30 m, g_c 0.07 m. A
//! 10-seed evaluation costs ≈ 10 s of release-build CPU, so the full target runs in CI.

use actor::config::EnvConfig;
use deploy::policy::PolicyFile;
use learner::eval::{self, Change, EvalResult, EvalSpec, Param};
use std::path::PathBuf;

fn shipped(name: &str) -> PolicyFile {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../configs/policies")
        .join(name);
    PolicyFile::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every shipped policy says what it was trained for (`trained_for`), exactly what its run
/// config gives (`configs/policies/README.md` names the config of each).
#[test]
fn shipped_policies_carry_their_trained_box() {
    for (file, config) in [
        ("forward_full.safetensors", "forward_cpu.toml"),
        ("forward_medium.safetensors", "forward_medium_cpu.toml"),
        ("forward_full_rand.safetensors", "forward_rand_cpu.toml"),
        ("forward_minimal.safetensors", "forward_minimal_cpu.toml"),
        ("jointpd_special.safetensors", "jointpd_special_cpu.toml"),
        ("omni_full.safetensors", "omni_drift_cpu.toml"),
    ] {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../configs/train")
            .join(config);
        let cfg = learner::runner::TrainConfig::from_file(&path).expect("config");
        let want = learner::train::artifacts::trained_for(&cfg.env);
        assert_eq!(shipped(file).meta.trained_for, Some(want), "{file}");
    }
    let omni = shipped("omni_full.safetensors").meta.trained_for.unwrap();
    assert_eq!((omni.vx, omni.yaw_rate), ([-1.0, 1.0], [-1.0, 1.0]));
    let fwd = shipped("forward_full.safetensors")
        .meta
        .trained_for
        .unwrap();
    assert_eq!(
        (fwd.vx, fwd.vy, fwd.yaw_rate),
        ([0.2, 1.0], [0.0; 2], [0.0; 2])
    );
}

/// Evaluate with `spec` on the default environment and print the table row.
fn run(policy: &PolicyFile, spec: EvalSpec) -> EvalResult {
    let (r, _) = eval::evaluate(policy, &EnvConfig::default(), &spec).expect("eval");
    eprintln!("{}", eval::table_row(&r));
    r
}

/// Result 1 of the issue: forward, obs_full, vx* = 0.5 m/s → ≥ 0.49 m/s, no falls in
/// 10 seeds × 20 s (the paper: 0.494 m/s).
#[test]
fn forward_full_reaches_the_paper_target() {
    let p = shipped("forward_full.safetensors");
    let r = run(&p, EvalSpec::default());
    assert_eq!(r.falls, 0, "{r:#?}");
    assert!(r.vx >= 0.49 && r.vx <= 0.6, "vx {}", r.vx);
    assert!(
        r.wz.abs() < 0.1 && r.vy.abs() < 0.1,
        "vy {} wz {}",
        r.vy,
        r.wz
    );
}

/// Result 2, obs_medium (no joint state, no last action), 20 minutes and then run med2's
/// 86 (7.91 M env steps): it walks without a fall at 0.490 m/s, the paper 0.491
/// (`docs/results.md`, section 2b).
#[test]
fn forward_medium_walks_without_falling() {
    let p = shipped("forward_medium.safetensors");
    let r = run(&p, EvalSpec::default());
    assert_eq!(r.falls, 0, "{r:#?}");
    assert!(r.vx >= 0.48 && r.vx <= 0.6, "vx {}", r.vx);
    assert!(r.wz.abs() < 0.1, "wz {}", r.wz);
    // a CPG-RL policy: every seed reports each leg's stepping direction
    assert!(r.phi.is_some() && r.per_seed.iter().all(|s| s.phi.is_some()));
}

/// Result 2, obs_minimal (contact booleans + r, ṙ, θ, θ̇ only) trained with an
/// asymmetric critic (`critic_obs = "full"`, run ma1 at 0.92 M env steps): it walks
/// without a fall, below the paper's 0.460 m/s (`docs/results.md`, section 2b).
#[test]
fn forward_minimal_walks_without_falling() {
    let p = shipped("forward_minimal.safetensors");
    assert_eq!(
        p.meta.obs_layout().unwrap(),
        deploy::obs::ObsSpace::Minimal.layout()
    );
    let r = run(&p, EvalSpec::default());
    assert_eq!(r.falls, 0, "{r:#?}");
    assert!(r.vx >= 0.40 && r.vx <= 0.6, "vx {}", r.vx);
    assert!(r.wz.abs() < 0.15, "wz {}", r.wz);
}

/// Result 6, the Joint-PD baseline with legged_gym's special reward (run jpds, 4.3 M env
/// steps): it walks without a fall at the command (`docs/results.md`, section 2c).
#[test]
fn jointpd_special_walks_without_falling() {
    let p = shipped("jointpd_special.safetensors");
    assert_eq!(p.meta.action_space, deploy::policy::ActionSpace::JointPd);
    let r = run(&p, EvalSpec::default());
    assert_eq!(r.falls, 0, "{r:#?}");
    assert!(r.vx >= 0.48 && r.vx <= 0.6, "vx {}", r.vx);
    assert!(r.wz.abs() < 0.1, "wz {}", r.wz);
    // no oscillators, so no stepping direction to report
    assert!(r.phi.is_none() && r.per_seed.iter().all(|s| s.phi.is_none()));
}

/// Results 4 and 5 with the policy trained on (continued with) randomization and the
/// paper's h / g_c ranges: vx* 0.5 without falls, h 0.30 → 0.19 → 0.30 and
/// g_c 0.03 → 0.12 → 0.03 while walking without falls, 9 kg of load carried forward.
#[test]
fn forward_full_rand_follows_h_and_g_c_and_carries_load() {
    let p = shipped("forward_full_rand.safetensors");
    let r = run(&p, EvalSpec::default());
    assert_eq!(r.falls, 0, "{r:#?}");
    assert!(r.vx >= 0.47 && r.vx <= 0.6, "vx {}", r.vx);
    let change = |t_s, param, value| Change { t_s, param, value };
    let h = run(
        &p,
        EvalSpec {
            schedule: vec![change(7.0, Param::H, 0.19), change(14.0, Param::H, 0.30)],
            ..EvalSpec::default()
        },
    );
    assert_eq!(h.falls, 0, "h schedule: {h:#?}");
    assert!(
        h.body_height < 0.28,
        "the body went down: {}",
        h.body_height
    );
    let g = run(
        &p,
        EvalSpec {
            g_c: Some(0.03),
            schedule: vec![change(7.0, Param::GC, 0.12), change(14.0, Param::GC, 0.03)],
            ..EvalSpec::default()
        },
    );
    assert_eq!(g.falls, 0, "g_c schedule: {g:#?}");
    let l = run(
        &p,
        EvalSpec {
            load_kg: 9.0,
            ..EvalSpec::default()
        },
    );
    assert_eq!(l.falls, 0, "9 kg: {l:#?}");
    assert!(l.vx > 0.2, "9 kg: vx {}", l.vx);
}

/// A shipped policy with 15 kg on the trunk at body height 0.22 m (10 seeds × 20 s).
fn fifteen_kg_at_h_0_22(name: &str) -> EvalResult {
    run(
        &shipped(name),
        EvalSpec {
            load_kg: 15.0,
            h: Some(0.22),
            ..EvalSpec::default()
        },
    )
}

/// Result 4 at a lower body height (the user's h): 15 kg added — 125 % of the robot —
/// carried forward without a fall (measured 0.274 m/s over 10 seeds; 0.035 at h 0.30).
#[test]
fn forward_full_rand_carries_15_kg_at_h_0_22() {
    let r = fifteen_kg_at_h_0_22("forward_full_rand.safetensors");
    assert_eq!(r.falls, 0, "15 kg at h 0.22: {r:#?}");
    assert!(r.vx > 0.2, "15 kg at h 0.22: vx {}", r.vx);
}

/// Result 4 for policies trained without any randomization (the paper's case): at h 0.22
/// the medium- and minimal-observation policies carry 15 kg forward without a fall
/// (measured 0.175 and 0.244 m/s over 10 seeds; the minimal one still walks at 30 kg),
/// where forward_full creeps (0.023 m/s, docs/results.md).
#[test]
fn policies_without_joint_state_carry_15_kg_at_h_0_22() {
    for name in ["forward_medium.safetensors", "forward_minimal.safetensors"] {
        let r = fifteen_kg_at_h_0_22(name);
        assert_eq!(r.falls, 0, "{name}, 15 kg at h 0.22: {r:#?}");
        assert!(r.vx > 0.1, "{name}, 15 kg at h 0.22: vx {}", r.vx);
    }
}

/// Result 3 (not reached): the omnidirectional policy (runs omni10, omni13 and omni17: ψ
/// drift, then `zero_prob`, then a narrower tracking kernel) on the four Table II
/// commands, 10 seeds × 20 s each. It is checked against where it stands, not the issue's
/// 0.05 on every component: tracking error (mean over robots of |v − v*|₁, a fall
/// counting 1 + |v*|₁, as `[eval]` selects) well below standing still's, at most one
/// fall, and each commanded component (Table II's "command : actual") as close to the
/// command as the paper's own full no-rand column (within 0.01).
#[test]
fn omni_full_tracks_table_ii_better_than_standing_still() {
    use learner::selection::{mean_score, score, score_commands, Outcome};
    let p = shipped("omni_full.safetensors");
    let table_ii = [
        [0.5, 0.0, 0.0],
        [0.0, 0.5, 0.0],
        [0.5, 0.5, 0.0],
        [0.0, 0.0, 0.6],
    ];
    let commands = score_commands(&p, &EnvConfig::default(), &table_ii, |command| EvalSpec {
        command,
        ..EvalSpec::default()
    })
    .expect("eval");
    for c in &commands {
        eprintln!("{c:?}");
    }
    let standing = Outcome {
        fell: false,
        v: [0.0; 3],
    };
    let still = table_ii.iter().map(|&c| score(c, &[standing])).sum::<f64>() / 4.0;
    let mean = mean_score(&commands);
    let falls: usize = commands.iter().map(|c| c.falls).sum();
    eprintln!("Table II score {mean:.3} (standing still {still:.3}), {falls} falls");
    assert!(falls <= 1, "{falls} falls in 40 episodes");
    assert!(
        mean < 0.25,
        "Table II score {mean:.3} ≥ 0.25 (measured 0.126; the previous files 0.152, 0.243)"
    );
    // Table II, obs_full without randomization (docs/results.md): vx 0.447; vy 0.483;
    // (vx, vy) (0.470, 0.476); ωz 0.463
    let paper = [
        [Some(0.447), None, None],
        [None, Some(0.483), None],
        [Some(0.470), Some(0.476), None],
        [None, None, Some(0.463)],
    ];
    for (c, p) in commands.iter().zip(paper) {
        let ours = [c.vx, c.vy, c.wz];
        for k in 0..3 {
            if let Some(p) = p[k] {
                let ours = ours[k].expect("a robot that did not fall");
                let (err, paper_err) = ((ours - c.command[k]).abs(), (p - c.command[k]).abs());
                assert!(
                    err <= paper_err + 0.01,
                    "command {:?}, component {k}: {ours:.3} (paper {p})",
                    c.command
                );
            }
        }
    }
}

/// Result 3 with the command feedback (`deploy::feedback`, not in the paper): the same
/// file with an integral loop on the yaw rate only (k_yaw 1/s; the gyroscope on the
/// robot) meets Table II's criterion — every commanded component within 0.05 of the
/// command, 10 seeds × 20 s, no fall (measured: 0.514; 0.497; 0.527, 0.479; 0.598).
/// Without it the turn is 0.481 for 0.6 (the test above).
#[test]
fn omni_full_with_yaw_feedback_meets_table_ii() {
    let p = shipped("omni_full.safetensors");
    let fb = deploy::feedback::FeedbackConfig::with_gains(0.0, 1.0);
    for command in [
        [0.5, 0.0, 0.0],
        [0.0, 0.5, 0.0],
        [0.5, 0.5, 0.0],
        [0.0, 0.0, 0.6],
    ] {
        let spec = EvalSpec {
            command,
            feedback: Some(fb),
            ..EvalSpec::default()
        };
        let (r, _) = learner::eval::evaluate(&p, &EnvConfig::default(), &spec).expect("eval");
        let v = [r.vx, r.vy, r.wz];
        eprintln!(
            "{command:?} with yaw feedback: v {v:.3?}, trim {:.3?}, falls {}",
            r.trim, r.falls
        );
        assert_eq!(r.falls, 0, "{command:?}: {r:#?}");
        for k in 0..3 {
            if command[k] != 0.0 {
                assert!(
                    (v[k] - command[k]).abs() < 0.05,
                    "{command:?}, component {k}: {:.3}",
                    v[k]
                );
            }
        }
        assert!(
            r.wz.abs() < 0.05 || command[2] != 0.0,
            "{command:?}: heading drift {}",
            r.wz
        );
    }
}

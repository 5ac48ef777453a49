//! Deterministic evaluation during training (`[eval]`): the score, `eval.jsonl`,
//! `policy_best.safetensors` (the best snapshot, reproducible by `eval`), resume, config
//! validation.

use actor::config::EnvConfig;
use deploy::policy::PolicyFile;
use learner::eval::evaluate;
use learner::runner::{Runner, TrainConfig};
use learner::selection::{outcomes, score, Outcome, SelectionConfig, Selector, SnapshotScore};
use std::path::Path;

fn tiny(dir: &Path, iterations: u64) -> TrainConfig {
    let tables = r#"
[env.command]
vx = [0.3, 0.7]
[env.cpg]
init_phi_common = [-3.14, 3.14]
[eval]
interval = 2
commands = [[0.5, 0.0, 0.0], [0.0, 0.0, 0.6]]
seeds = 2
duration_s = 1.0
measure_from_s = 0.4
"#;
    crate::common::tiny_config(dir, "sel", iterations, 2, tables)
}

/// A fresh scratch directory for one test.
fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("cpgrl-sel-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Train `tiny` to `iterations` in `dir`, fresh or resumed.
fn train(dir: &Path, iterations: u64, resume: bool) {
    Runner::new(tiny(dir, iterations), resume)
        .unwrap()
        .train(false)
        .unwrap();
}

fn history(dir: &Path) -> Vec<SnapshotScore> {
    std::fs::read_to_string(dir.join(Selector::HISTORY))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn best(dir: &Path) -> SnapshotScore {
    serde_json::from_slice(&std::fs::read(dir.join(Selector::BEST_JSON)).unwrap()).unwrap()
}

#[test]
fn score_is_the_tracking_error_and_a_fall_is_worse_than_standing() {
    let cmd = [0.5, -0.2, 0.6];
    let perfect = Outcome {
        fell: false,
        v: cmd,
    };
    assert_eq!(score(cmd, &[perfect]), 0.0);
    let still = Outcome {
        fell: false,
        v: [0.0; 3],
    };
    assert!((score(cmd, &[still]) - 1.3).abs() < 1e-12);
    let fell = Outcome { fell: true, v: cmd };
    assert!((score(cmd, &[fell]) - 2.3).abs() < 1e-12);
    let nan = Outcome {
        fell: false,
        v: [f64::NAN, 0.0, 0.0],
    };
    assert!((score(cmd, &[perfect, nan]) - 1.15).abs() < 1e-12);
}

#[test]
fn training_evaluates_snapshots_and_keeps_the_best_reproducibly() {
    let dir = scratch("keep");
    train(&dir, 4, false);
    let h = history(dir.as_path());
    // Iterations 2 and 4; the final policy is iteration 4's and is not evaluated twice.
    assert_eq!(
        h.iter().map(|s| s.iteration).collect::<Vec<_>>(),
        vec![2, 4]
    );
    for s in &h {
        assert_eq!(s.commands.len(), 2);
        assert_eq!(s.robots, 4);
        assert_eq!(s.policy_version, s.iteration);
        assert!(s.score.is_finite() && s.score >= 0.0, "{s:?}");
        let mean = s.commands.iter().map(|c| c.score).sum::<f64>() / 2.0;
        assert!((s.score - mean).abs() < 1e-12);
    }
    let b = best(dir.as_path());
    let min = h.iter().map(|s| s.score).fold(f64::INFINITY, f64::min);
    assert!(
        (b.score - min).abs() < 1e-12,
        "policy_best.json is the lowest score"
    );
    let file = PolicyFile::load(dir.as_path().join(Selector::BEST_POLICY)).unwrap();
    assert_eq!(file.meta.policy_version, b.policy_version);
    assert!(dir.as_path().join(Selector::PLOT).exists());
    // The best snapshot is reproducible: `eval` with the same robots gives its figures …
    let cfg = SelectionConfig {
        interval: 2,
        ..tiny(dir.as_path(), 4).eval
    };
    for (c, want) in cfg.commands.iter().zip(&b.commands) {
        // … and so is `eval <file>` without the training config: the training-only
        // random start direction (`init_phi_common`) is not part of an evaluation.
        let (res, _) = evaluate(&file, &EnvConfig::default(), &cfg.spec(*c)).unwrap();
        let robots = outcomes(&res);
        // (JSON keeps f64 to within an ulp.)
        assert!((score(*c, &robots) - want.score).abs() < 1e-12);
        assert_eq!(res.falls, want.falls);
    }
}

#[test]
fn a_resumed_run_continues_the_history_and_a_fresh_one_starts_it_over() {
    let dir = scratch("resume");
    train(&dir, 4, false);
    let first = best(dir.as_path());
    // A torn last line (a kill during the write) is skipped, not fatal.
    let hist = dir.as_path().join(Selector::HISTORY);
    let mut bytes = std::fs::read(&hist).unwrap();
    bytes.extend_from_slice(b"{\"iteration\": 6, \"poli");
    std::fs::write(&hist, bytes).unwrap();
    train(&dir, 6, true);
    let h = history(dir.as_path());
    assert_eq!(
        h.iter().map(|s| s.iteration).collect::<Vec<_>>(),
        vec![2, 4, 6]
    );
    let b = best(dir.as_path());
    assert!(b.score <= first.score, "{b:?} vs {first:?}");
    let min = h.iter().map(|s| s.score).fold(f64::INFINITY, f64::min);
    assert!((b.score - min).abs() < 1e-12);
    // A fresh run in the same directory does not inherit the old run's best.
    train(&dir, 2, false);
    let h = history(dir.as_path());
    assert_eq!(h.len(), 1);
    assert_eq!(best(dir.as_path()).iteration, 2);
}

#[test]
fn a_worse_snapshot_does_not_replace_the_best() {
    let dir = scratch("worse");
    train(&dir, 2, false);
    // Pretend the best so far was perfect: nothing can beat a score of 0.
    let mut b = best(dir.as_path());
    b.score = 0.0;
    std::fs::write(
        dir.as_path().join(Selector::BEST_JSON),
        serde_json::to_vec(&b).unwrap(),
    )
    .unwrap();
    let before = std::fs::read(dir.as_path().join(Selector::BEST_POLICY)).unwrap();
    let cfg = tiny(dir.as_path(), 2);
    let mut sel = Selector::open(cfg.eval.clone(), cfg.env.clone(), dir.as_path(), 2).unwrap();
    assert_eq!(sel.best().unwrap().score, 0.0);
    assert!(!sel.due(2), "iteration 2 was evaluated already");
    let policy = PolicyFile::load(dir.as_path().join("policy.safetensors")).unwrap();
    let row = sel.evaluate(&policy, 3, 0.0).unwrap();
    assert!(row.score > 0.0);
    assert_eq!(sel.best().unwrap().score, 0.0);
    assert_eq!(
        std::fs::read(dir.as_path().join(Selector::BEST_POLICY)).unwrap(),
        before
    );
    assert_eq!(sel.history().len(), 2);
}

/// `export_best`: the run's `policy.safetensors` is the best evaluated snapshot, byte for
/// byte, and the last iteration's policy goes to `policy_final.safetensors`.
#[test]
fn export_best_writes_the_best_snapshot_as_the_run_policy() {
    let dir = scratch("export");
    let mut cfg = tiny(&dir, 4);
    cfg.eval.export_best = true;
    cfg.validate().unwrap();
    Runner::new(cfg, false).unwrap().train(false).unwrap();
    let b = best(&dir);
    let exported = std::fs::read(dir.join("policy.safetensors")).unwrap();
    assert_eq!(
        exported,
        std::fs::read(dir.join(Selector::BEST_POLICY)).unwrap()
    );
    let file = PolicyFile::from_bytes(&exported).unwrap();
    assert_eq!(file.meta.policy_version, b.policy_version);
    assert!(file.meta.is_final());
    let last = PolicyFile::load(dir.join("policy_final.safetensors")).unwrap();
    assert_eq!(last.meta.policy_version, 4);
}

/// `export_best` with `average_snapshots = 2`: every evaluation scores the weight average
/// of the last two save points up to it (the first, with one save point, the policy
/// itself), and the run exports the best of those averages, reproducible by `eval`.
#[test]
fn export_best_with_averaging_scores_and_exports_the_averages() {
    use learner::blend::average;
    let dir = scratch("export-avg");
    let mut cfg = tiny(&dir, 6);
    cfg.eval.export_best = true;
    cfg.average_snapshots = 2;
    cfg.keep_snapshots = true;
    cfg.validate().unwrap();
    Runner::new(cfg.clone(), false)
        .unwrap()
        .train(false)
        .unwrap();
    let h = history(&dir);
    assert_eq!(
        h.iter().map(|s| s.iteration).collect::<Vec<_>>(),
        vec![2, 4, 6]
    );
    let snap = |i: u64| PolicyFile::load(dir.join(format!("snapshots/policy_{i:06}.safetensors")));
    let candidates = [
        snap(2).unwrap(),
        average(&[&snap(2).unwrap(), &snap(4).unwrap()]).unwrap(),
        average(&[&snap(4).unwrap(), &snap(6).unwrap()]).unwrap(),
    ];
    for (row, file) in h.iter().zip(&candidates) {
        for (c, want) in cfg.eval.commands.iter().zip(&row.commands) {
            let (res, _) = evaluate(file, &cfg.env, &cfg.eval.spec(*c)).unwrap();
            assert!(
                (score(*c, &outcomes(&res)) - want.score).abs() < 1e-12,
                "iteration {}: the row scores the average",
                row.iteration
            );
        }
    }
    let b = best(&dir);
    let min = h.iter().map(|s| s.score).fold(f64::INFINITY, f64::min);
    assert!((b.score - min).abs() < 1e-12);
    let k = h.iter().position(|s| s.iteration == b.iteration).unwrap();
    let exported = PolicyFile::load(dir.join("policy.safetensors")).unwrap();
    assert_eq!(
        exported.layers, candidates[k].layers,
        "the best average is exported"
    );
    assert!(exported.meta.is_final());
    let last = PolicyFile::load(dir.join("policy_final.safetensors")).unwrap();
    assert_eq!(last.meta.policy_version, 6);
    assert_ne!(last.layers, candidates[2].layers);
}

#[test]
fn eval_section_is_validated() {
    let e = TrainConfig::from_toml_str("[eval]\nexport_best = true\n").unwrap_err();
    assert!(e.to_string().contains("export_best needs interval"), "{e}");
    // With averaging, an evaluation scores the average of save points: it must be at one.
    let e = TrainConfig::from_toml_str(
        "average_snapshots = 3\nsave_interval = 25\n[eval]\ninterval = 10\nexport_best = true\n",
    )
    .unwrap_err();
    assert!(e.to_string().contains("multiple of save_interval"), "{e}");
    TrainConfig::from_toml_str(
        "average_snapshots = 3\nsave_interval = 25\n[eval]\ninterval = 50\nexport_best = true\n",
    )
    .unwrap();
    let e = TrainConfig::from_toml_str("[eval]\ninterval = 5\ncommands = []\n").unwrap_err();
    assert!(e.to_string().contains("commands"), "{e}");
    let e = TrainConfig::from_toml_str("[eval]\ninterval = 5\nbogus = 1\n").unwrap_err();
    assert!(e.to_string().contains("bogus"), "{e}");
    let e =
        TrainConfig::from_toml_str("[eval]\ninterval = 5\nmeasure_from_s = 25.0\n").unwrap_err();
    assert!(e.to_string().contains("measure_from_s"), "{e}");
    // Off (the default) accepts anything else as it is.
    let c = TrainConfig::from_toml_str("").unwrap();
    assert_eq!(c.eval.interval, 0);
}

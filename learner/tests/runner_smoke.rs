//! The single-node runner end to end on a tiny budget: files written, policy loadable by
//! the deploy crate, resume continues the version count.

use learner::runner::{Runner, TrainConfig};

fn tiny(dir: &std::path::Path) -> TrainConfig {
    crate::common::tiny_config(dir, "smoke", 2, 1, "")
}

#[test]
fn trains_writes_and_resumes() {
    let dir = std::env::temp_dir().join(format!("cpgrl-runner-smoke-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut r = Runner::new(tiny(&dir), false).unwrap();
    let out = r.train(false).unwrap();
    assert_eq!(out.history.len(), 2);
    assert_eq!(r.ppo.policy_version, 2);
    for f in [
        "policy.safetensors",
        "checkpoint.safetensors",
        "metrics.csv",
        "metrics.mcap",
        "training_curve.png",
        "config.toml",
    ] {
        assert!(dir.join(f).exists(), "{f} missing");
    }
    let p = deploy::policy::PolicyFile::load(dir.join("policy.safetensors")).unwrap();
    assert_eq!(p.meta.policy_version, 2);
    assert_eq!(p.meta.trained_env_steps, 2 * 4 * 8);
    assert_eq!(
        p.meta.observation.len(),
        deploy::obs::ObsSpace::Full.terms().len()
    );
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "header + 2 rows");
    // A row logged after the last checkpoint (a run killed between saves): the resumed
    // run redoes that iteration, so the row must not survive.
    let last = csv.lines().last().unwrap().to_string();
    let stale = format!("3{}", &last[last.find(',').unwrap()..]);
    std::fs::write(dir.join("metrics.csv"), format!("{csv}{stale}\n")).unwrap();
    // Resume: two more iterations continue from version 2.
    let mut cfg = tiny(&dir);
    cfg.max_iterations = 4;
    let mut r = Runner::new(cfg, true).unwrap();
    assert_eq!(r.ppo.policy_version, 2);
    r.train(false).unwrap();
    assert_eq!(r.ppo.policy_version, 4);
    // metrics.csv continues: iterations 1..4 once each, the wall clock never going back.
    let rows = learner::metrics::read_csv(&dir.join("metrics.csv")).unwrap();
    let its: Vec<u64> = rows.iter().map(|m| m.iteration).collect();
    assert_eq!(its, [1, 2, 3, 4], "{its:?}");
    assert!(
        rows.windows(2).all(|w| w[1].wall_s >= w[0].wall_s),
        "{:?}",
        rows.iter().map(|m| m.wall_s).collect::<Vec<_>>()
    );
    assert!(
        !dir.join("metrics.csv.prev").exists(),
        "replayed: the copy is removed"
    );
    // An unreadable metrics.csv is kept aside, not overwritten, and a new log starts.
    std::fs::write(
        dir.join("metrics.csv"),
        "iteration,wall_s\n1,not-a-number\n",
    )
    .unwrap();
    let mut cfg = tiny(&dir);
    cfg.max_iterations = 5;
    let mut r = Runner::new(cfg, true).unwrap();
    r.train(false).unwrap();
    let kept = std::fs::read_to_string(dir.join("metrics.csv.unreadable")).unwrap();
    assert!(kept.contains("not-a-number"));
    let rows = learner::metrics::read_csv(&dir.join("metrics.csv")).unwrap();
    assert_eq!(rows.iter().map(|m| m.iteration).collect::<Vec<_>>(), [5]);
    // Unknown keys are refused.
    assert!(TrainConfig::from_toml_str("num_env = 3\n").is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The file names in `<dir>/snapshots/`, sorted.
fn snapshot_names(dir: &std::path::Path) -> Vec<String> {
    let mut n: Vec<String> = std::fs::read_dir(dir.join("snapshots"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    n.sort();
    n
}

#[test]
fn keeps_policy_snapshots() {
    let dir = std::env::temp_dir().join(format!("cpgrl-runner-snap-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut cfg = tiny(&dir);
    cfg.max_iterations = 4;
    cfg.save_interval = 2;
    cfg.keep_snapshots = true;
    let mut r = Runner::new(cfg, false).unwrap();
    r.train(false).unwrap();
    let names = snapshot_names(&dir);
    // Iterations 2 and 4 (save_interval) — the final save at 4 rewrites the same file.
    assert_eq!(
        names,
        ["policy_000002.safetensors", "policy_000004.safetensors"]
    );
    let p2 =
        deploy::policy::PolicyFile::load(dir.join("snapshots/policy_000002.safetensors")).unwrap();
    let p4 =
        deploy::policy::PolicyFile::load(dir.join("snapshots/policy_000004.safetensors")).unwrap();
    assert_eq!((p2.meta.policy_version, p4.meta.policy_version), (2, 4));
    let last = deploy::policy::PolicyFile::load(dir.join("policy.safetensors")).unwrap();
    assert_eq!(p4.to_bytes().unwrap(), last.to_bytes().unwrap());
    // Off by default.
    assert!(!TrainConfig::default().keep_snapshots);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `average_snapshots = 3`: `policy.safetensors` is the weight average of the policies
/// at the last three save points, the last iteration's own is `policy_final`, and only
/// those save points stay in `snapshots/` (no `keep_snapshots`); a resumed run averages
/// the save points of both sessions.
#[test]
fn average_snapshots_exports_the_swa_policy() {
    use deploy::policy::PolicyFile;
    let dir = std::env::temp_dir().join(format!("cpgrl-runner-swa-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut cfg = tiny(&dir);
    cfg.max_iterations = 7;
    cfg.save_interval = 2;
    cfg.average_snapshots = 3;
    let mut r = Runner::new(cfg.clone(), false).unwrap();
    r.train(false).unwrap();
    // Save points 2, 4, 6; the final iteration 7 is not one.
    assert_eq!(
        snapshot_names(&dir),
        [
            "policy_000002.safetensors",
            "policy_000004.safetensors",
            "policy_000006.safetensors"
        ]
    );
    let load = |p: &str| PolicyFile::load(dir.join(p)).unwrap();
    let snaps: Vec<PolicyFile> = [2, 4, 6]
        .iter()
        .map(|i| load(&format!("snapshots/policy_{i:06}.safetensors")))
        .collect();
    let want = learner::blend::average(&snaps.iter().collect::<Vec<_>>()).unwrap();
    let got = load("policy.safetensors");
    assert_eq!(got.to_bytes().unwrap(), want.to_bytes().unwrap());
    let fin = load("policy_final.safetensors");
    assert_eq!(fin.meta.policy_version, 7);
    assert_eq!(got.meta.policy_version, 6, "the newest averaged save point");
    assert_ne!(fin.layers, got.layers);
    for s in &snaps {
        assert_ne!(s.layers, got.layers);
    }

    // Resumed for 4 more iterations: save points 8 and 10 join; 2 and 4 are removed.
    let mut more = cfg.clone();
    more.max_iterations = 11;
    let mut r = Runner::new(more, true).unwrap();
    r.train(false).unwrap();
    assert_eq!(
        snapshot_names(&dir),
        [
            "policy_000006.safetensors",
            "policy_000008.safetensors",
            "policy_000010.safetensors"
        ]
    );
    let snaps: Vec<PolicyFile> = [6, 8, 10]
        .iter()
        .map(|i| load(&format!("snapshots/policy_{i:06}.safetensors")))
        .collect();
    let want = learner::blend::average(&snaps.iter().collect::<Vec<_>>()).unwrap();
    assert_eq!(
        load("policy.safetensors").to_bytes().unwrap(),
        want.to_bytes().unwrap()
    );

    // 1 is refused; 0 is the default.
    let mut bad = cfg;
    bad.average_snapshots = 1;
    assert!(bad.validate().is_err());
    assert_eq!(TrainConfig::default().average_snapshots, 0);
    let _ = std::fs::remove_dir_all(&dir);
}

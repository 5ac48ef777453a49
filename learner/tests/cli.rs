//! The `learner` binary as a user runs it: without a terminal (systemd, Slurm, CI, a
//! pipe) a run logs a one-line summary — iteration, env steps, mean reward, vx error,
//! samples/s, the source's note, ETA — instead of a progress bar nobody sees; `config
//! --print` shows a config as it resolves.

use crate::common::tiny_config;
use std::process::Command;

#[test]
fn train_without_a_terminal_logs_a_summary_line() {
    let dir = std::env::temp_dir().join(format!("cpgrl-summary-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = tiny_config(&dir, "summary", 2, 1, "");
    let path = dir.join("summary.toml");
    std::fs::write(&path, toml::to_string(&cfg).unwrap()).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_learner"))
        .arg("train")
        .arg("--config")
        .arg(&path)
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "learner train failed:\n{stderr}");
    // The first iteration always logs one (the period starts there).
    let line = stderr
        .lines()
        .find(|l| l.contains("progress") && l.contains("iteration=1 "))
        .unwrap_or_else(|| panic!("no summary line for iteration 1 in:\n{stderr}"));
    for key in [
        "of=2",
        "env_steps=32",
        "mean_reward=",
        "vx_error=",
        "samples_per_s=",
        "eta_s=",
    ] {
        assert!(line.contains(key), "{key} missing in {line}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn config_print_shows_the_resolved_recipe_beside_the_defaults() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new(env!("CARGO_BIN_EXE_learner"))
        .args(["config", "--print", "configs/train/forward_cpu.toml"])
        .current_dir(&root)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let line = |key: &str| {
        text.lines()
            .find(|l| l.starts_with(&format!("{key} = ")))
            .unwrap_or_else(|| panic!("no {key} in:\n{text}"))
            .to_string()
    };
    // From the task file, from base/walk.toml, from base/run.toml, and a code default.
    assert_eq!(
        line("average_snapshots"),
        "average_snapshots = 3  # default: 0"
    );
    assert_eq!(
        line("ppo.entropy_coef"),
        "ppo.entropy_coef = 0.0  # default: 0.01"
    );
    assert_eq!(line("num_envs"), "num_envs = 512  # default: 64");
    assert_eq!(line("num_steps_per_env"), "num_steps_per_env = 24");
    assert!(text.lines().count() > 60, "{text}");
}

//! The multi-machine launch files under `configs/cluster/` are syntactically valid and agree
//! with `cluster.toml` and with our CLIs: `cluster.toml` parses with the Rust type (unknown
//! keys refused), systemd units parse as INI with the sections and keys systemd needs, the
//! Kubernetes manifests parse as YAML with the expected kinds, and every command line in
//! them names a real binary and only flags that binary accepts (asked from its `--help`).

use cpgrl_e2e::{bins, workspace};
use learner::cluster_config::ClusterConfig;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

fn read(rel: &str) -> String {
    std::fs::read_to_string(workspace().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn cluster() -> ClusterConfig {
    ClusterConfig::from_toml_str(&read("configs/cluster/cluster.toml")).expect("cluster.toml")
}

/// Minimal systemd INI: `[Section]` headers, `Key=Value` lines, `#`/`;` comments.
fn parse_unit(text: &str) -> BTreeMap<String, BTreeMap<String, String>> {
    let mut out: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    let mut section = None;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
            continue;
        }
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = Some(name.to_string());
            out.entry(name.to_string()).or_default();
            continue;
        }
        let (k, v) = line
            .split_once('=')
            .unwrap_or_else(|| panic!("line {}: not Key=Value: {raw}", i + 1));
        let s = section
            .clone()
            .unwrap_or_else(|| panic!("line {}: key outside a section", i + 1));
        out.entry(s)
            .or_default()
            .insert(k.trim().into(), v.trim().into());
    }
    out
}

/// The long flags `program [sub] --help` lists.
fn flags_of(program: &Path, sub: Option<&str>) -> BTreeSet<String> {
    let mut c = Command::new(program);
    if let Some(s) = sub {
        c.arg(s);
    }
    let out = c.arg("--help").output().expect("--help");
    assert!(out.status.success(), "{} --help failed", program.display());
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .filter_map(|w| w.strip_prefix("--"))
        .map(|w| {
            w.trim_end_matches(|c: char| !(c.is_alphanumeric() || c == '-'))
                .to_string()
        })
        .filter(|w| !w.is_empty())
        .collect()
}

/// Check one command line (`/opt/cpgrl/bin/<prog> [sub] --flag …`) against our CLIs.
fn check_command(words: &[String], ctx: &str) {
    let b = bins().expect("binaries");
    let prog = Path::new(&words[0])
        .file_name()
        .and_then(|f| f.to_str())
        .unwrap_or_default()
        .to_string();
    let (path, sub) = match prog.as_str() {
        "broker" => (b.broker.clone(), None),
        "actor" => (b.actor.clone(), None),
        "learner" => (b.learner.clone(), Some(words[1].as_str())),
        other => panic!("{ctx}: unknown program {other}"),
    };
    let known = flags_of(&path, sub);
    for w in words.iter().skip(1) {
        if let Some(f) = w.strip_prefix("--") {
            assert!(
                known.contains(f),
                "{ctx}: {prog} has no flag --{f} (has {known:?})"
            );
        }
    }
}

fn words(s: &str) -> Vec<String> {
    s.split_whitespace().map(str::to_owned).collect()
}

fn flag<'a>(w: &'a [String], f: &str) -> Option<&'a str> {
    w.iter()
        .position(|x| x == f)
        .and_then(|i| w.get(i + 1))
        .map(|s| s.as_str())
}

#[test]
fn cluster_toml_is_valid_and_refuses_unknown_keys() {
    let c = cluster();
    assert_eq!(c.actor_instances().len(), 4);
    let text = read("configs/cluster/cluster.toml");
    let bad = text.replace("[protocol]\n", "[protocol]\nmax_lag = 3\n");
    assert!(
        ClusterConfig::from_toml_str(&bad).is_err(),
        "unknown key accepted"
    );
    let dup = text.replace("first_id = 2", "first_id = 1");
    assert!(
        ClusterConfig::from_toml_str(&dup).is_err(),
        "duplicate actor id accepted"
    );
    let tls_mismatch = format!("{text}\n[tls]\nca = \"ca.pem\"\ndir = \"tls\"\n");
    assert!(
        ClusterConfig::from_toml_str(&tls_mismatch).is_err(),
        "tcp endpoints with TLS accepted"
    );
    assert!(workspace().join(&c.learner.train_config).exists());
}

#[test]
fn systemd_units_parse_and_run_our_binaries() {
    let c = cluster();
    for unit in ["router.service", "learner.service", "actor@.service"] {
        let text = read(&format!("configs/cluster/systemd/{unit}"));
        let u = parse_unit(&text);
        for s in ["Unit", "Service", "Install"] {
            assert!(u.contains_key(s), "{unit}: no [{s}]");
        }
        let svc = &u["Service"];
        assert!(svc.contains_key("Restart"), "{unit}: no Restart=");
        let exec = words(
            svc.get("ExecStart")
                .unwrap_or_else(|| panic!("{unit}: no ExecStart")),
        );
        let exec: Vec<String> = exec.iter().map(|w| w.replace("%i", "0")).collect();
        check_command(&exec, unit);
        if unit == "actor@.service" {
            assert!(
                text.contains("--id %i"),
                "actor unit must use the instance as id"
            );
            assert_eq!(flag(&exec, "--run"), Some(c.run_id.as_str()));
            assert_eq!(
                flag(&exec, "--connect"),
                Some(c.router.endpoints[0].as_str())
            );
            assert_eq!(
                flag(&exec, "--lease-ms"),
                Some(c.protocol.lease_ms.to_string().as_str())
            );
        }
        if unit == "router.service" {
            assert_eq!(flag(&exec, "--listen"), Some(c.router.listen[0].as_str()));
        }
        if unit == "learner.service" {
            assert!(exec.iter().any(|w| w == "--resume"));
            assert_eq!(
                flag(&exec, "--cluster"),
                Some("configs/cluster/cluster.toml")
            );
        }
    }
}

#[test]
fn kubernetes_manifests_parse_and_agree() {
    let c = cluster();
    let mut kinds = BTreeMap::new();
    for f in ["router.yaml", "learner.yaml", "actors.yaml"] {
        let text = read(&format!("configs/cluster/k8s/{f}"));
        for doc in serde_yaml::Deserializer::from_str(&text) {
            let v: serde_yaml::Value = serde::Deserialize::deserialize(doc).expect(f);
            let kind = v["kind"]
                .as_str()
                .unwrap_or_else(|| panic!("{f}: no kind"))
                .to_string();
            assert!(v["apiVersion"].as_str().is_some(), "{f}: no apiVersion");
            assert!(v["metadata"]["name"].as_str().is_some(), "{f}: no name");
            if let Some(containers) = v["spec"]["template"]["spec"]["containers"].as_sequence() {
                for ct in containers {
                    let cmd: Vec<String> = ct["command"]
                        .as_sequence()
                        .expect("command")
                        .iter()
                        .map(|s| s.as_str().unwrap().to_string())
                        .collect();
                    let line = if cmd[0] == "/bin/sh" {
                        words(
                            &cmd[2]
                                .replace("exec ", "")
                                .replace("$JOB_COMPLETION_INDEX", "0"),
                        )
                    } else {
                        cmd
                    };
                    check_command(&line, f);
                    if let Some(run) = flag(&line, "--run") {
                        assert_eq!(run, c.run_id, "{f}: run id");
                    }
                }
            }
            kinds.insert(kind.clone(), v);
        }
    }
    for k in ["Deployment", "Service", "StatefulSet", "Job"] {
        assert!(kinds.contains_key(k), "no {k}");
    }
    let job = &kinds["Job"];
    assert_eq!(job["spec"]["completionMode"].as_str(), Some("Indexed"));
    assert_eq!(
        job["spec"]["completions"].as_u64(),
        Some(c.actor_instances().len() as u64)
    );
    assert!(kinds["StatefulSet"]["spec"]["volumeClaimTemplates"]
        .as_sequence()
        .is_some());
    assert_eq!(
        kinds["Service"]["metadata"]["name"].as_str(),
        Some("cpgrl-router")
    );
}

#[test]
fn slurm_script_is_bash_and_uses_real_flags() {
    let text = read("configs/cluster/slurm/cpgrl.sbatch");
    assert!(text.starts_with("#!/bin/bash"));
    assert!(text.contains("#SBATCH --signal=B:USR1@") && text.contains("--requeue"));
    let st = Command::new("bash")
        .arg("-n")
        .arg(workspace().join("configs/cluster/slurm/cpgrl.sbatch"))
        .status()
        .expect("bash");
    assert!(st.success(), "bash -n failed");
    for line in text.lines() {
        let l = line
            .trim()
            .trim_end_matches('\\')
            .trim()
            .trim_end_matches('&')
            .trim();
        for prog in ["\"$BIN/broker\"", "\"$BIN/learner\"", "\"$BIN/actor\""] {
            if let Some(rest) = l.strip_prefix(prog) {
                let name = prog.trim_matches('"').trim_start_matches("$BIN/");
                let mut w = vec![name.to_string()];
                w.extend(words(rest));
                // continuation lines of the learner command
                if name == "learner" {
                    let idx = text.find(line).unwrap() + line.len();
                    if let Some(next) = text[idx..].lines().nth(1) {
                        w.extend(words(next.trim().trim_end_matches('&')));
                    }
                }
                check_command(&w, "cpgrl.sbatch");
            }
        }
    }
}

//! The README, run as written: every command of a fence whose info string is `sh run`,
//! `sh run-interrupt` or `sh run-background` is run with `bash -c` (which runs a single
//! command in place, so a signal reaches the program as from a terminal), in README order, from the
//! root of a scratch copy of the workspace (its own `configs/` and `runs/`, the real
//! `target/`), so what a new user pastes is what is tested and a README edit that breaks a
//! command fails CI.
//!
//! - `run`: each command must exit 0;
//! - `run-interrupt`: runs for [`INTERRUPT_AFTER`], then gets SIGINT (Ctrl-C: the whole
//!   process group, as a terminal sends it) and must exit 0;
//! - `run-background`: started, left running for the fences after it (a second terminal),
//!   stopped at the end.
//!
//! Fences without these tags (building and testing) are not run here.

use cpgrl_e2e::*;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How long a `run-interrupt` command trains before Ctrl-C.
const INTERRUPT_AFTER: Duration = Duration::from_secs(60);
/// The longest any command may take (an evaluation, a 20 s robot run).
const COMMAND_LIMIT: Duration = Duration::from_secs(600);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Run,
    Interrupt,
    Background,
}

/// The runnable commands of `markdown`: `(kind, command, line number)`; comments dropped,
/// `\` continuations joined.
fn commands(markdown: &str) -> Vec<(Kind, String, usize)> {
    let mut out = Vec::new();
    let (mut in_fence, mut fence) = (false, None);
    let mut pending = String::new();
    let mut start = 0;
    for (i, line) in markdown.lines().enumerate() {
        let t = line.trim();
        if let Some(info) = t.strip_prefix("```") {
            if in_fence {
                (in_fence, fence) = (false, None);
                continue;
            }
            in_fence = true;
            let words: Vec<&str> = info.split_whitespace().collect();
            fence = match words.as_slice() {
                ["sh", "run"] => Some(Kind::Run),
                ["sh", "run-interrupt"] => Some(Kind::Interrupt),
                ["sh", "run-background"] => Some(Kind::Background),
                [_, tag, ..] if tag.starts_with("run") => {
                    panic!("README line {}: unknown fence tag {info:?}", i + 1)
                }
                _ => None,
            };
            continue;
        }
        let Some(kind) = fence else { continue };
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        if pending.is_empty() {
            start = i + 1;
        }
        match t.strip_suffix('\\') {
            Some(head) => {
                pending += head.trim_end();
                pending.push(' ');
            }
            None => {
                pending += t;
                out.push((kind, std::mem::take(&mut pending), start));
            }
        }
    }
    out
}

/// A scratch "fresh clone": a copy of `configs/` and a link to the workspace's `target/`.
fn scratch_clone() -> PathBuf {
    let dir = scratch("readme");
    let ws = workspace();
    let st = Command::new("cp")
        .arg("-r")
        .arg(ws.join("configs"))
        .arg(&dir)
        .status()
        .expect("cp");
    assert!(st.success());
    std::os::unix::fs::symlink(ws.join("target"), dir.join("target")).expect("link target/");
    dir
}

fn spawn(dir: &Path, n: usize, cmd: &str) -> (Child, PathBuf) {
    let log = dir.join(format!("readme-{n:02}.log"));
    let f = std::fs::File::create(&log).expect("log");
    let child = Command::new("bash")
        .arg("-c")
        .arg(cmd)
        .current_dir(dir)
        .env("RUST_LOG", "info,zenoh=warn")
        .stdin(Stdio::null())
        .stdout(f.try_clone().expect("log"))
        .stderr(f)
        .process_group(0)
        .spawn()
        .expect("sh");
    (child, log)
}

fn tail(log: &Path) -> String {
    let s = std::fs::read_to_string(log).unwrap_or_default();
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(25)..].join("\n")
}

fn wait(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let t = Instant::now();
    while t.elapsed() < limit {
        if let Ok(Some(s)) = child.try_wait() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    None
}

#[test]
fn readme_fences_parse() {
    let md = "x\n```sh\ncargo build\n```\n```sh run\n# c\na --b \\\n    --c d\ne\n```\n\
              ```sh run-background\nsrv\n```\n```text\nno\n```\n";
    let c = commands(md);
    assert_eq!(
        c,
        vec![
            (Kind::Run, "a --b --c d".to_string(), 7),
            (Kind::Run, "e".to_string(), 9),
            (Kind::Background, "srv".to_string(), 12),
        ]
    );
}

#[test]
fn readme_commands_run_as_written() {
    let _g = serial();
    let t0 = Instant::now();
    let bins = bins().expect("binaries");
    let ws = workspace();
    assert_eq!(
        bins.dir().canonicalize().ok(),
        ws.join("target/release").canonicalize().ok(),
        "the README runs target/release/…: build into the workspace's target/ (no CARGO_TARGET_DIR)"
    );
    let readme = std::fs::read_to_string(ws.join("README.md")).expect("README.md");
    let cmds = commands(&readme);
    assert!(
        cmds.iter().any(|c| c.0 == Kind::Interrupt) && cmds.len() >= 8,
        "{cmds:?}"
    );
    let dir = scratch_clone();
    let mut background: Vec<(Child, PathBuf, String)> = Vec::new();
    for (n, (kind, cmd, line)) in cmds.iter().enumerate() {
        eprintln!("README:{line} [{kind:?}] {cmd}");
        let (mut child, log) = spawn(&dir, n, cmd);
        match kind {
            Kind::Background => {
                std::thread::sleep(Duration::from_secs(1));
                assert!(
                    child.try_wait().ok().flatten().is_none(),
                    "README:{line}: `{cmd}` exited at once\n{}",
                    tail(&log)
                );
                background.push((child, log, cmd.clone()));
                continue;
            }
            Kind::Interrupt => {
                if wait(&mut child, INTERRUPT_AFTER).is_none() {
                    signal_group(child.id(), "INT");
                }
            }
            Kind::Run => {}
        }
        let st = wait(&mut child, COMMAND_LIMIT);
        if st.is_none() {
            signal_group(child.id(), "KILL");
        }
        assert!(
            st.is_some_and(|s| s.success()),
            "README:{line}: `{cmd}` {}\n{}",
            st.map_or("did not finish".to_string(), |s| s.to_string()),
            tail(&log)
        );
        for (b, blog, bcmd) in background.iter_mut() {
            assert!(
                b.try_wait().ok().flatten().is_none(),
                "background `{bcmd}` died\n{}",
                tail(blog)
            );
        }
    }
    // The interrupted training left a usable policy, marked as not final.
    let p = deploy::policy::PolicyFile::load(dir.join("runs/forward_cpu/policy.safetensors"))
        .expect("the interrupted run's policy");
    assert!(!p.meta.is_final());
    for (mut b, _, _) in background {
        signal_group(b.id(), "TERM");
        if wait(&mut b, Duration::from_secs(10)).is_none() {
            signal_group(b.id(), "KILL");
            let _ = b.wait();
        }
    }
    eprintln!("README walk took {:.0} s", t0.elapsed().as_secs_f64());
}

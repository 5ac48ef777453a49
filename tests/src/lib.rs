//! Helpers shared by the end-to-end tests: the release binaries (built once per test
//! process with `cargo build --release -p actor -p learner -p broker -p deploy`), child
//! processes that are killed when dropped, free ports, small run configs, TLS certificates
//! (`configs/cluster/make-certs.sh`) and the learner's status file.

use anyhow::{bail, Context, Result};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

/// Paths of the binaries under test.
#[derive(Debug, Clone)]
pub struct Bins {
    /// `learner`.
    pub learner: PathBuf,
    /// `actor`.
    pub actor: PathBuf,
    /// `broker`.
    pub broker: PathBuf,
    /// `deploy`.
    pub deploy: PathBuf,
    /// `sim-a1`.
    pub sim_a1: PathBuf,
    /// `eval`.
    pub eval: PathBuf,
}

impl Bins {
    fn all(&self) -> [&PathBuf; 6] {
        [
            &self.learner,
            &self.actor,
            &self.broker,
            &self.deploy,
            &self.sim_a1,
            &self.eval,
        ]
    }

    /// The directory they are in (`<target>/release`).
    pub fn dir(&self) -> &Path {
        self.learner.parent().unwrap_or(Path::new("."))
    }
}

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Build (once) and locate the release binaries. The test executable lives in
/// `<target>/release/deps/`, so the binaries are two levels up; `cargo build` is run with the
/// same cargo that runs the tests (`$CARGO`), which is a no-op when they are fresh.
pub fn bins() -> Result<Bins> {
    static BINS: OnceLock<std::result::Result<Bins, String>> = OnceLock::new();
    BINS.get_or_init(|| {
        let exe = std::env::current_exe().map_err(|e| e.to_string())?;
        let dir = exe
            .parent()
            .and_then(Path::parent)
            .ok_or("no target dir")?
            .to_path_buf();
        let b = Bins {
            learner: dir.join("learner"),
            actor: dir.join("actor"),
            broker: dir.join("broker"),
            deploy: dir.join("deploy"),
            sim_a1: dir.join("sim-a1"),
            eval: dir.join("eval"),
        };
        if fresh(&b) {
            return Ok(b);
        }
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let target_dir = dir.parent().ok_or("no target dir")?.to_path_buf();
        let status = Command::new(cargo)
            .args([
                "build",
                "--release",
                "-p",
                "actor",
                "-p",
                "learner",
                "-p",
                "broker",
                "-p",
                "deploy",
            ])
            .arg("--manifest-path")
            .arg(workspace().join("Cargo.toml"))
            .env("CARGO_TARGET_DIR", &target_dir)
            .status()
            .map_err(|e| format!("running cargo: {e}"))?;
        if !status.success() {
            return Err(format!("cargo build failed: {status}"));
        }
        for p in b.all() {
            if !p.exists() {
                return Err(format!("{} missing", p.display()));
            }
        }
        Ok(b)
    })
    .clone()
    .map_err(anyhow::Error::msg)
}

fn newest_source() -> Option<std::time::SystemTime> {
    fn walk(p: &Path, best: &mut Option<std::time::SystemTime>) {
        if p.is_file() {
            if let Ok(t) = p.metadata().and_then(|m| m.modified()) {
                *best = Some(best.map_or(t, |b| b.max(t)));
            }
            return;
        }
        let Ok(rd) = std::fs::read_dir(p) else { return };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, best);
            } else if let Ok(t) = e.metadata().and_then(|m| m.modified()) {
                *best = Some(best.map_or(t, |b| b.max(t)));
            }
        }
    }
    let mut best = None;
    for c in ["broker", "deploy", "actor", "learner"] {
        walk(&workspace().join(c).join("src"), &mut best);
        walk(&workspace().join(c).join("Cargo.toml"), &mut best);
    }
    best
}

/// All binaries exist and are newer than every source file (then `cargo build` is skipped:
/// `-p actor -p learner -p broker -p deploy` unifies features differently from
/// `--workspace`, so it would relink them needlessly).
fn fresh(b: &Bins) -> bool {
    let Some(src) = newest_source() else {
        return false;
    };
    b.all().iter().all(|p| {
        p.metadata()
            .and_then(|m| m.modified())
            .is_ok_and(|t| t >= src)
    })
}

/// Cluster tests run one at a time (2 cores; timing assertions).
pub fn serial() -> MutexGuard<'static, ()> {
    static M: Mutex<()> = Mutex::new(());
    M.lock().unwrap_or_else(|e| e.into_inner())
}

/// A free port on 127.0.0.1.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port")
}

/// A fresh scratch directory under the target dir.
pub fn scratch(name: &str) -> PathBuf {
    let d = workspace()
        .join("target")
        .join("e2e")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// A small, fast training config: [32, 32] nets, `num_envs` envs × 8 steps.
pub fn small_config(dir: &Path, num_envs: usize, iterations: u64, save_interval: u64) -> PathBuf {
    let text = format!(
        r#"name = "e2e"
out_dir = "{out}"
num_envs = {num_envs}
num_steps_per_env = 8
threads = 2
max_iterations = {iterations}
save_interval = {save_interval}
seed = 3

[env]
action_space = "cpg"
obs = "full"

[ppo]
seed = 3
num_learning_epochs = 2
num_mini_batches = 2

[ppo.model]
actor_hidden_dims = [32, 32]
critic_hidden_dims = [32, 32]
"#,
        out = dir.join("run").display()
    );
    let p = dir.join("train.toml");
    std::fs::write(&p, text).expect("config");
    p
}

/// A child process, SIGKILLed on drop; stdout+stderr go to `log`.
pub struct Proc {
    /// The child.
    pub child: Child,
    /// Its log file.
    pub log: PathBuf,
    /// Label.
    pub name: String,
}

impl Proc {
    /// Spawn `program args…` with its output in `dir/<name>.log` (appended).
    pub fn spawn(dir: &Path, name: &str, program: &Path, args: &[String]) -> Result<Proc> {
        let log = dir.join(format!("{name}.log"));
        let f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)?;
        let child = Command::new(program)
            .args(args)
            .env("RUST_LOG", "info,zenoh=warn")
            .stdin(Stdio::null())
            .stdout(f.try_clone()?)
            .stderr(f)
            .spawn()
            .with_context(|| format!("spawning {}", program.display()))?;
        Ok(Proc {
            child,
            log,
            name: name.into(),
        })
    }

    /// Process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Send a signal by name (`KILL`, `STOP`, `CONT`, `TERM`).
    pub fn signal(&self, sig: &str) -> Result<()> {
        let s = Command::new("kill")
            .arg(format!("-{sig}"))
            .arg(self.pid().to_string())
            .stderr(Stdio::null())
            .status()?;
        if !s.success() {
            bail!("kill -{sig} {} failed", self.pid());
        }
        Ok(())
    }

    /// SIGKILL and reap.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Whether it still runs.
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// Wait for exit (bounded).
    pub fn wait_exit(&mut self, secs: u64) -> Result<std::process::ExitStatus> {
        let t = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait()? {
                return Ok(s);
            }
            if t.elapsed() > Duration::from_secs(secs) {
                bail!(
                    "{} did not exit within {secs} s\n{}",
                    self.name,
                    self.tail()
                );
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Wait until the log contains `needle` (bounded); fails early if the process exits.
    pub fn wait_log(&mut self, needle: &str, secs: u64) -> Result<()> {
        wait_for_log(&self.log, needle, secs, &mut self.child)
            .with_context(|| format!("{}\n{}", self.name, self.tail()))
    }

    /// Last lines of the log.
    pub fn tail(&self) -> String {
        let s = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = s.lines().collect();
        lines[lines.len().saturating_sub(30)..].join("\n")
    }
}

/// Wait until the file `log` contains `needle`, polled every 50 ms for up to `secs`;
/// fails early when `child`, the process writing it, has exited.
pub fn wait_for_log(log: &Path, needle: &str, secs: u64, child: &mut Child) -> Result<()> {
    let t = Instant::now();
    loop {
        if std::fs::read_to_string(log)
            .unwrap_or_default()
            .contains(needle)
        {
            return Ok(());
        }
        if let Some(s) = child.try_wait()? {
            bail!("exited ({s}) before logging {needle:?}");
        }
        if t.elapsed() > Duration::from_secs(secs) {
            bail!("did not log {needle:?} within {secs} s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.signal("CONT");
        self.kill9();
    }
}

/// The learner's `cluster_status.json` in `run_dir`, if written yet.
pub fn status(run_dir: &Path) -> Option<Value> {
    let s = std::fs::read_to_string(run_dir.join("cluster_status.json")).ok()?;
    serde_json::from_str(&s).ok()
}

/// Poll `status` until `pred` holds (bounded); returns the status that satisfied it.
pub fn wait_status(
    run_dir: &Path,
    secs: u64,
    what: &str,
    pred: impl Fn(&Value) -> bool,
) -> Result<Value> {
    let t = Instant::now();
    loop {
        if let Some(s) = status(run_dir) {
            if pred(&s) {
                return Ok(s);
            }
        }
        if t.elapsed() > Duration::from_secs(secs) {
            bail!(
                "timed out after {secs} s waiting for: {what}\nlast status: {}",
                status(run_dir).map_or("none".into(), |s| s.to_string())
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// `status.counters.<name>`.
pub fn counter(s: &Value, name: &str) -> u64 {
    s["counters"][name].as_u64().unwrap_or(0)
}

/// `status.policy_version`.
pub fn version(s: &Value) -> u64 {
    s["policy_version"].as_u64().unwrap_or(0)
}

/// Incarnation (hex) of live actor `id`, if live.
pub fn live_incarnation(s: &Value, id: u32) -> Option<String> {
    s["live_actors"][id.to_string()].as_str().map(str::to_owned)
}

/// The accounting identity of the learner.
pub fn balanced(s: &Value) -> bool {
    let c = |n| counter(s, n);
    c("received")
        == c("consumed") + c("dropped_stale") + c("rejected") + c("discarded_dead") + c("pending")
}

/// Arguments as owned strings.
pub fn args(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

/// A CA and one certificate per role in `dir` (`<role>.pem`, `<role>.key`, `ca.pem`), made by
/// `configs/cluster/make-certs.sh`; `Err` when openssl is unavailable.
pub fn make_certs(dir: &Path, roles: &[&str]) -> Result<broker::TlsLayout> {
    let out = Command::new("sh")
        .arg(workspace().join("configs/cluster/make-certs.sh"))
        .args(["--days", "2"])
        .arg(dir)
        .args(roles)
        .output()
        .context("running make-certs.sh")?;
    if !out.status.success() {
        bail!(
            "make-certs.sh failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(broker::TlsLayout {
        ca: dir.join("ca.pem"),
        dir: dir.to_owned(),
    })
}

/// Run `program args…` to completion (bounded), output in `dir/<name>.log`; returns the exit
/// status and stdout+stderr.
pub fn run_to_end(
    dir: &Path,
    name: &str,
    program: &Path,
    args: &[String],
    secs: u64,
) -> Result<(std::process::ExitStatus, String)> {
    let mut p = Proc::spawn(dir, name, program, args)?;
    let st = p.wait_exit(secs)?;
    Ok((st, std::fs::read_to_string(&p.log).unwrap_or_default()))
}

/// The last line of `text` that parses as a JSON object.
pub fn last_json(text: &str) -> Option<Value> {
    text.lines()
        .rev()
        .filter(|l| l.trim_start().starts_with('{'))
        .find_map(|l| serde_json::from_str(l).ok())
}

/// Send `sig` (`INT`, `TERM`, `KILL`) to the process group `pgid` (a child spawned with
/// `process_group(0)`), as a terminal's Ctrl-C does. procps' `kill -INT -<pgid>` reads the
/// group as an option and signals nothing; `kill -s INT -- -<pgid>` is the form that works.
pub fn signal_group(pgid: u32, sig: &str) {
    let _ = Command::new("kill")
        .args(["-s", sig, "--", &format!("-{pgid}")])
        .stderr(Stdio::null())
        .status();
}

/// A free UDP port on 127.0.0.1 (for `sim-a1 --bind`).
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("udp port")
}

/// The x distance the simulated robot's base travelled (first to last ground truth line)
/// and whether it fell.
pub fn travelled(log: &Path) -> (f64, bool) {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let truths: Vec<Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v.get("pos").is_some())
        .collect();
    let x = |v: &Value| v["pos"][0].as_f64().unwrap_or(0.0);
    let fell = truths.iter().any(|v| v["fallen"].as_bool() == Some(true));
    match (truths.first(), truths.last()) {
        (Some(a), Some(b)) => (x(b) - x(a), fell),
        _ => (0.0, false),
    }
}

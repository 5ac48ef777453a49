//! `deploy`: the robot process and its tools.
//!
//! `deploy run --policy p.safetensors --pubkey key.pub [--robot 192.168.123.10:8007]
//! [--local-port 8080] [--dry-run] [--log run.mcap] [--autostart] [--realtime
//! [--rt-priority 80] [--rt-cpu N]]` runs the 1 kHz / 100 Hz loop on the A1
//! (`deploy::runtime`; `--realtime`: SCHED_FIFO, mlockall, absolute-deadline sleeps,
//! `deploy::runtime::realtime`). Operator commands on stdin, one per line:
//! `stand`, `walk`, `passive`, `stop` (or `q`, or an empty/space line), `quit`,
//! `v vx vy wz`, `h m`, `gc m`. Ctrl-C is an operator stop followed by exit. The robot
//! refuses a policy whose signature (`<policy>.sig`, Ed25519) or SHA-256 fails;
//! `--insecure-no-signature` skips the signature for rehearsals (logged loudly).
//!
//! Over zenoh: `deploy run --zenoh tcp/<router>:7447 --run <run_id> --trusted-key <key>
//! [--policy-version final|latest|N] [--robot-id a1] [--zenoh-config client.json5]
//! [--tls-ca ca.pem --tls-cert deploy-a1.pem --tls-key deploy-a1.key] …` subscribes the run's
//! signed policy (and asks the router's policy store for it, so a robot started after
//! training ended gets it; a run the store has never seen is an error)
//! (`deploy::net`; without `--policy` it waits for the first verified one before it sends
//! anything) and the command key `cpgrl/<run>/robot/<robot_id>/cmd` (velocity, h, g_c,
//! stop → damping), next to stdin. Policies that arrive later are installed only in
//! Passive or StandUp (queued while walking or damping). Refused policies are logged with
//! the reason and counted in the final JSON line (`"zenoh"`).
//!
//! Logs go to stderr (`RUST_LOG`, default `info`); stdout carries the JSON results.
//!
//! Contacts: `deploy run` needs the robot's foot-force calibration (`--calibration
//! keys/a1.contacts.toml`, checked against `--robot-id`) or `--uncalibrated` (the raw
//! values taken as Newtons: rehearsals against `sim-a1`; logged loudly).
//! `deploy calibrate --policy p.safetensors … --out keys/a1.contacts.toml` measures it:
//! the feet unloaded in Passive (robot hung), then loaded after the stand-up ramp
//! (`deploy::calibration`), each step after Enter on stdin (`--yes`: no prompts).
//!
//! `deploy keygen --out key` writes `key` (secret seed, 0600) and `key.pub`;
//! `deploy sign --key key --policy p.safetensors` writes `p.safetensors.sig`.
//!
//! `deploy gait --gait trot --seconds 2 --csv out.csv` runs the open-loop coupled CPG
//! network through the foot mapping and IK, writes the joint targets at 1 kHz as CSV and
//! prints a JSON summary (ranges per joint, clamping counters) — a check of the robot model
//! before any learning.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use deploy::a1::{DryRunDriver, UdpDriver};
use deploy::command::{stdin_commands, CommandSource, MergedCommands};
use deploy::controller::{Controller, ControllerConfig};
use deploy::coupled::{CoupledCpg, CoupledParams, Gait};
use deploy::net::{LinkConfig, PolicyEvent, PolicySelect, RobotLink};
use deploy::policy::PolicyFile;
use deploy::runlog::{EventRecord, LogRecord, RunLog};
use deploy::runtime::{self, RuntimeConfig};
use deploy::signing::{self, load_policy};
use deploy::JOINT_NAMES;
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "deploy", about = "cpgrl robot process and controller tools")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum GaitArg {
    Trot,
    Walk,
    Pace,
    Bound,
}

#[derive(Subcommand)]
enum Cmd {
    /// Load a policy file (all checks), print its metadata summary and the action for one
    /// observation (zeros unless `--obs` gives a JSON list).
    Inspect {
        /// Policy file.
        policy: std::path::PathBuf,
        /// Observation as a JSON list of obs_dim numbers.
        #[arg(long)]
        obs: Option<String>,
    },
    /// Run a policy on the robot (or a simulated one).
    Run(Box<RunArgs>),
    /// Measure the robot's foot-force calibration (unloaded in Passive, then standing) and
    /// write it for `deploy run --calibration`.
    Calibrate(Box<CalibrateArgs>),
    /// Generate an Ed25519 key pair for signing policies.
    Keygen {
        /// Secret key path (`<out>.pub` gets the public key).
        #[arg(long)]
        out: PathBuf,
    },
    /// Sign a policy file (writes `<policy>.sig`).
    Sign {
        /// Secret key file.
        #[arg(long)]
        key: PathBuf,
        /// Policy file.
        #[arg(long)]
        policy: PathBuf,
    },
    /// Run an open-loop coupled-CPG gait through foot mapping and IK.
    Gait {
        #[arg(long, value_enum, default_value = "trot")]
        gait: GaitArg,
        /// Target amplitude μ.
        #[arg(long, default_value_t = 1.5)]
        mu: f64,
        /// Coupling weight.
        #[arg(long, default_value_t = 5.0)]
        coupling: f64,
        /// Body height h (m).
        #[arg(long, default_value_t = 0.30)]
        h: f64,
        /// Swing ground clearance g_c (m).
        #[arg(long, default_value_t = 0.07)]
        g_c: f64,
        /// Duration (s).
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// CSV output of the joint targets.
        #[arg(long)]
        csv: Option<std::path::PathBuf>,
    },
}

#[derive(clap::Args)]
struct RunArgs {
    /// Policy file (with `--zenoh`: the policy to start with; newer verified policies from
    /// zenoh replace it when the FSM allows).
    #[arg(long, required_unless_present_any = ["zenoh", "zenoh_config"])]
    policy: Option<PathBuf>,
    /// zenoh router endpoint(s) to connect to (e.g. `tcp/192.168.123.1:7447`).
    #[arg(long)]
    zenoh: Vec<String>,
    /// zenoh JSON5 client config file (e.g. configs/zenoh/client-tls.json5); `--zenoh` and
    /// the TLS flags replace its endpoints and certificate paths.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// mTLS identity (CN `deploy-<robot id>` for the router's ACL).
    #[command(flatten)]
    tls: broker::cli::TlsArgs,
    /// Run id (key namespace `cpgrl/<run>/…`).
    #[arg(long)]
    run: Option<String>,
    /// Robot id: commands come on `cpgrl/<run>/robot/<robot_id>/cmd`.
    #[arg(long, default_value = "a1")]
    robot_id: String,
    /// Which policy of the run: `final` (`policy/final`), `latest` (`policy/v/*` and the
    /// learner's `policy/latest`) or a version number.
    #[arg(long, default_value = "final")]
    policy_version: PolicySelect,
    /// Trusted Ed25519 public key for zenoh policies: a key file or 64 hex digits
    /// (repeatable).
    #[arg(long)]
    trusted_key: Vec<String>,
    /// Without `--policy`: give up after this many seconds without a verified policy.
    #[arg(long)]
    policy_wait: Option<f64>,
    /// zenoh lease (ms).
    #[arg(long, default_value_t = broker::session::DEFAULT_LEASE_MS)]
    lease_ms: u64,
    /// Length of the zenoh command queue (full: newest dropped and counted).
    #[arg(long, default_value_t = 64)]
    command_queue: usize,
    /// Public key that signed the policy.
    #[arg(long)]
    pubkey: Option<PathBuf>,
    /// Skip the signature check (rehearsal only; loudly logged).
    #[arg(long)]
    insecure_no_signature: bool,
    /// The robot's low-level address and the local UDP socket.
    #[command(flatten)]
    link: UdpArgs,
    /// Send nothing (DryRunDriver).
    #[arg(long)]
    dry_run: bool,
    /// MCAP log of the run.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Stand up when the first state arrives and start the policy when the ramp is done.
    #[arg(long)]
    autostart: bool,
    /// Stop after this many seconds.
    #[arg(long)]
    seconds: Option<f64>,
    /// Roll/pitch limit (rad).
    #[arg(long, default_value_t = 0.8)]
    max_tilt: f64,
    /// Largest LowState age before damping (ms).
    #[arg(long, default_value_t = 10.0)]
    state_timeout_ms: f64,
    /// Largest policy output age before damping, in policy periods.
    #[arg(long, default_value_t = 3.0)]
    policy_timeout_periods: f64,
    /// Stand-up ramp (s).
    #[arg(long, default_value_t = 2.0)]
    stand_up_s: f64,
    /// Outer integral loop on the velocity command (not in the paper; off by default):
    /// the policy sees command + trim, ḃ = k (command − measured), with the estimator's
    /// velocity and the gyro's yaw rate, |b| ≤ B_MAX (default 0.3). `K_VX,K_VY,K_YAW[,B_MAX]`
    /// in 1/s, e.g. `0,0,1` (yaw rate only) or `1,1,1` (docs/results.md, section 2d).
    #[arg(long = "command-feedback", value_name = "K_VX,K_VY,K_YAW[,B_MAX]")]
    command_feedback: Option<String>,
    /// The robot's foot-force calibration (`deploy calibrate`; its robot id must be
    /// `--robot-id`). Required unless `--uncalibrated` or `--dry-run`.
    #[arg(long, conflicts_with = "uncalibrated")]
    calibration: Option<PathBuf>,
    /// Take the raw foot forces as Newtons (contact above 20): only for `sim-a1`, which
    /// reports Newtons. Logged loudly.
    #[arg(long)]
    uncalibrated: bool,
    /// Real-time mode: SCHED_FIFO, locked memory, absolute-deadline sleeps with a short
    /// spin (docs/deploy.md, "Real-time mode"). Where the OS refuses it: one log line and
    /// normal mode; the final JSON line's `"realtime"` says which mode ran.
    #[arg(long)]
    realtime: bool,
    /// Its priority, CPU and spin.
    #[command(flatten)]
    rt: runtime::RealtimeArgs,
}

/// The A1 low-level UDP link of `deploy run` and `deploy calibrate`.
#[derive(clap::Args)]
struct UdpArgs {
    /// Robot low-level address.
    #[arg(long, default_value = "192.168.123.10:8007")]
    robot: SocketAddr,
    /// Local UDP port.
    #[arg(long, default_value_t = 8080)]
    local_port: u16,
    /// Local address to bind.
    #[arg(long, default_value = "0.0.0.0")]
    local_ip: std::net::IpAddr,
}

impl UdpArgs {
    /// Open the link (one log line names both ends).
    fn driver(&self) -> Result<UdpDriver> {
        let local = SocketAddr::new(self.local_ip, self.local_port);
        let driver = UdpDriver::new(self.robot, local)
            .with_context(|| format!("UDP {local} → {}", self.robot))?;
        tracing::info!(robot = %self.robot, %local, "A1 low-level link");
        Ok(driver)
    }
}

#[derive(clap::Args)]
struct CalibrateArgs {
    /// Policy file: its standing pose and gains are used to stand up.
    #[arg(long)]
    policy: PathBuf,
    /// Public key that signed the policy.
    #[arg(long)]
    pubkey: Option<PathBuf>,
    /// Skip the signature check (rehearsal only; loudly logged).
    #[arg(long)]
    insecure_no_signature: bool,
    /// Robot id written into the file (`deploy run --robot-id`).
    #[arg(long, default_value = "a1")]
    robot_id: String,
    /// Output file (written atomically), e.g. `keys/a1.contacts.toml`.
    #[arg(long)]
    out: PathBuf,
    /// Seconds averaged for each reading.
    #[arg(long, default_value_t = 2.0)]
    seconds: f64,
    /// Seconds to wait after the stand-up ramp before measuring.
    #[arg(long, default_value_t = 1.0)]
    settle_s: f64,
    /// Contact threshold in Newtons, written as each foot's raw equivalent.
    #[arg(long, default_value_t = deploy::calibration::CONTACT_THRESHOLD_N)]
    threshold_n: f64,
    /// Do not wait for Enter between the steps.
    #[arg(long)]
    yes: bool,
    /// The robot's low-level address and the local UDP socket.
    #[command(flatten)]
    link: UdpArgs,
    /// Stand-up ramp (s).
    #[arg(long, default_value_t = 2.0)]
    stand_up_s: f64,
    /// Largest LowState age before damping (ms).
    #[arg(long, default_value_t = 10.0)]
    state_timeout_ms: f64,
}

/// `deploy inspect`'s output line (a struct, so the keys keep this order).
#[derive(serde::Serialize)]
struct InspectLine<'a> {
    policy_version: u64,
    action_space: String,
    obs_dim: usize,
    layers: usize,
    trained_env_steps: u64,
    #[serde(rename = "final")]
    final_policy: bool,
    sha256: &'a str,
    observation: String,
    action: [f32; 12],
}

/// `deploy gait`'s output line (a struct, so the keys keep this order).
#[derive(serde::Serialize)]
struct GaitLine<'a> {
    gait: String,
    ticks: usize,
    ik_clamped: u64,
    joint_clamped: u64,
    ranges: JointRanges<'a>,
}

/// Joint name → `[min, max]` (rad), a JSON object in SDK joint order.
struct JointRanges<'a>(&'a [(&'a str, [f64; 2])]);

impl serde::Serialize for JointRanges<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_map(self.0.iter().map(|(name, range)| (name, range)))
    }
}

/// `x` rounded to 4 decimals (what `deploy gait` reports).
fn round4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

/// Set by SIGINT ([`install_sigint`]).
static CTRL_C: std::sync::LazyLock<std::sync::Arc<std::sync::atomic::AtomicBool>> =
    std::sync::LazyLock::new(Default::default);

/// SIGINT → operator stop: `signal_hook::flag` sets [`CTRL_C`] (an atomic store, which is
/// async-signal-safe) instead of the default termination.
fn install_sigint() {
    if let Err(e) = signal_hook::flag::register(signal_hook::consts::SIGINT, CTRL_C.clone()) {
        tracing::warn!(error = %e, "installing the SIGINT handler failed: Ctrl-C terminates");
    }
}

/// How often [`first_policy`] asks the store again while nothing has answered.
const POLICY_REQUERY: std::time::Duration = std::time::Duration::from_secs(2);

/// Wait for the first verified policy from zenoh. Until a policy (accepted or refused)
/// arrives, the store is asked again every [`POLICY_REQUERY`]
/// ([`RobotLink::recv_event_asking`]).
fn first_policy(link: &RobotLink, wait: Option<f64>, log: Option<&RunLog>) -> Result<PolicyFile> {
    let deadline = wait.map(|s| std::time::Instant::now() + std::time::Duration::from_secs_f64(s));
    tracing::info!("waiting for a verified policy over zenoh");
    loop {
        let ev = match link.recv_event_asking(std::time::Duration::from_millis(100), POLICY_REQUERY)
        {
            Ok(ev) => ev,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                anyhow::ensure!(
                    !CTRL_C.load(std::sync::atomic::Ordering::SeqCst),
                    "interrupted"
                );
                if let Some(d) = deadline {
                    anyhow::ensure!(
                        std::time::Instant::now() < d,
                        "no verified policy within --policy-wait {} s",
                        wait.unwrap_or_default()
                    );
                }
                continue;
            }
            Err(e) => anyhow::bail!("zenoh link closed: {e}"),
        };
        match ev {
            PolicyEvent::Accepted(p) => {
                if let Some(l) = log {
                    l.sink().record(LogRecord::Event(EventRecord::fmt(
                        0.0,
                        2,
                        format_args!(
                            "policy v{} accepted from {} (signer {})",
                            p.header_version, p.key, p.signer
                        ),
                    )));
                }
                return Ok(p.file);
            }
            PolicyEvent::Refused { key, reason } => {
                if let Some(l) = log {
                    l.sink().record(LogRecord::Event(EventRecord::fmt(
                        0.0,
                        3,
                        format_args!("policy refused from {key}: {reason}"),
                    )));
                }
            }
        }
    }
}

/// Hand later zenoh policies to the runtime until quit (an identical file, or an older
/// header version than the newest offered, is skipped: newest wins).
fn feed_policies(link: &RobotLink, shared: &runtime::Shared, mut current_sha: String) {
    use std::sync::atomic::Ordering;
    let mut newest: Option<u64> = None;
    while !shared.hooks.quit.load(Ordering::Relaxed) {
        let ev = match link.recv_event(std::time::Duration::from_millis(50)) {
            Ok(ev) => ev,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
            Err(_) => return,
        };
        match ev {
            PolicyEvent::Refused { key, reason } => {
                shared.event(3, &format!("policy refused from {key}: {reason}"));
            }
            PolicyEvent::Accepted(p) => {
                let sha = p.file.meta.sha256_of_tensors.clone();
                if sha == current_sha {
                    tracing::debug!(key = %p.key, "policy already in use");
                    continue;
                }
                if newest.is_some_and(|v| p.header_version < v) {
                    tracing::info!(key = %p.key, version = p.header_version, newest = ?newest, "older policy ignored");
                    continue;
                }
                newest = Some(p.header_version);
                match runtime::prepare_policy(&p.file).and_then(|pp| shared.offer_policy(pp)) {
                    Ok(replaced) => {
                        let mode = shared.status().mode;
                        tracing::info!(
                            version = p.file.meta.policy_version,
                            replaced_queued = ?replaced,
                            mode = mode.name(),
                            "policy queued: installed in Passive or StandUp only"
                        );
                        shared.event(
                            2,
                            &format!(
                                "policy v{} from {} queued (robot in {})",
                                p.file.meta.policy_version,
                                p.key,
                                mode.name()
                            ),
                        );
                        current_sha = sha;
                    }
                    Err(e) => {
                        tracing::warn!(key = %p.key, reason = %e, "policy refused");
                        shared.event(3, &format!("policy refused from {}: {e}", p.key));
                    }
                }
            }
        }
    }
}

fn run(a: RunArgs) -> Result<()> {
    // Bad flags fail before anything is opened or awaited.
    let feedback = a
        .command_feedback
        .as_deref()
        .map(deploy::feedback::FeedbackConfig::parse)
        .transpose()
        .context("--command-feedback")?;
    let contacts = contact_sensing(&a)?;
    let log = match &a.log {
        Some(p) => Some(RunLog::create(p, 8192).with_context(|| format!("log {}", p.display()))?),
        None => None,
    };
    install_sigint();
    let (link, zenoh_cmds) = if a.zenoh.is_empty() && a.zenoh_config.is_none() {
        anyhow::ensure!(a.run.is_none(), "--run needs --zenoh or --zenoh-config");
        (None, None)
    } else {
        let run_id = a.run.clone().context("--zenoh needs --run <run_id>")?;
        let trusted = a
            .trusted_key
            .iter()
            .map(|k| signing::parse_trusted_key(k).with_context(|| format!("--trusted-key {k}")))
            .collect::<Result<Vec<_>>>()?;
        anyhow::ensure!(
            !trusted.is_empty(),
            "--zenoh needs at least one --trusted-key"
        );
        let tls = a.tls.files();
        let (link, cmds) = RobotLink::open(&LinkConfig {
            connect: a.zenoh.clone(),
            zenoh_config: a.zenoh_config.clone(),
            tls,
            run_id,
            robot_id: a.robot_id.clone(),
            select: a.policy_version,
            trusted,
            lease_ms: a.lease_ms,
            command_queue: a.command_queue,
        })?;
        if a.policy.is_none() {
            link.fetch_existing_checked(std::time::Duration::from_secs(2))?;
        } else {
            link.fetch_existing(std::time::Duration::from_secs(2));
        }
        (Some(link), Some(cmds))
    };
    let policy = match (&a.policy, &link) {
        (Some(path), _) => {
            let (policy, how) = load_policy(path, a.pubkey.as_deref(), a.insecure_no_signature)
                .with_context(|| format!("refusing policy {}", path.display()))?;
            tracing::info!(
                policy = %path.display(),
                version = policy.meta.policy_version,
                sha256 = %policy.meta.sha256_of_tensors,
                verified = ?how,
                "policy loaded"
            );
            policy
        }
        (None, Some(link)) => first_policy(link, a.policy_wait, log.as_ref())?,
        (None, None) => anyhow::bail!("give --policy or --zenoh"),
    };
    let policy_final = policy.meta.is_final();
    if !policy_final {
        tracing::warn!(
            version = policy.meta.policy_version,
            "this policy was written by an interrupted training run (\"final\": false)"
        );
    }
    let mut cfg = RuntimeConfig {
        autostart: a.autostart,
        max_seconds: a.seconds,
        feedback,
        contacts,
        realtime: a.realtime.then(|| a.rt.request()),
        ..RuntimeConfig::default()
    };
    let sensing = cfg.contacts.name();
    cfg.safety.max_tilt = a.max_tilt;
    cfg.safety.state_timeout_s = a.state_timeout_ms * 1e-3;
    cfg.safety.policy_timeout_periods = a.policy_timeout_periods;
    cfg.safety.stand_up_s = a.stand_up_s;
    let sink = log.as_ref().map(|l| l.sink());
    let hz = policy.meta.control.policy_hz;
    let mut sources: Vec<Box<dyn CommandSource>> = vec![Box::new(stdin_commands())];
    if let Some(z) = zenoh_cmds {
        sources.push(Box::new(z));
    }
    let commands = Box::new(MergedCommands(sources));
    let sha = policy.meta.sha256_of_tensors.clone();
    let report = std::thread::scope(|scope| -> Result<_> {
        let start_feeder = |shared: std::sync::Arc<runtime::Shared>| {
            if let Some(link) = &link {
                let sha = sha.clone();
                scope.spawn(move || feed_policies(link, &shared, sha));
            }
        };
        Ok(if a.dry_run {
            tracing::warn!("dry run: nothing is sent to the robot");
            let (rt, worker, shared) =
                runtime::build(DryRunDriver::new(), &policy, commands, cfg, sink)?;
            watch_ctrl_c(shared.clone());
            start_feeder(shared);
            rt.run(worker, hz)
        } else {
            let driver = a.link.driver()?;
            let (rt, worker, shared) = runtime::build(driver, &policy, commands, cfg, sink)?;
            watch_ctrl_c(shared.clone());
            start_feeder(shared);
            rt.run(worker, hz)
        })
    })?;
    let zenoh = link.map(|l| {
        let s = l.snapshot();
        l.close();
        s
    });
    let summary = match log {
        Some(l) => Some(l.finish()?),
        None => None,
    };
    let t = &report.ticks;
    println!(
        "{}",
        serde_json::json!({
            "ticks": t.ticks,
            "overruns": t.overruns,
            "tick_period_us": {"p50": t.period.quantile(0.5), "p99": t.period.quantile(0.99), "max": t.period.max()},
            "inference_us": {"p50": report.inference.quantile(0.5), "p99": report.inference.quantile(0.99)},
            "final_mode": report.mode.name(),
            "realtime": report.realtime_json(),
            "transitions": report.transitions.iter().map(|t| t.to_string()).collect::<Vec<_>>(),
            "driver": format!("{:?}", report.driver),
            "log_messages": summary.map(|s| s.messages),
            "log_dropped": report.log_dropped,
            "policy_version": report.policy_version,
            "policy_final": policy_final,
            "policy_loads": report.policy_loads,
            "contacts": {
                "sensing": sensing,
                "stance_fraction": t.stance_fraction(),
                "est_vx_mean": t.est_vx_mean(),
                "policy_ticks": t.policy_ticks,
            },
            "zenoh": zenoh,
        })
    );
    Ok(())
}

/// The contact sensing `deploy run` may use: a calibration for this robot, or the raw
/// values with `--uncalibrated` (or `--dry-run`, which sends nothing).
fn contact_sensing(a: &RunArgs) -> Result<deploy::calibration::ContactSensing> {
    use deploy::calibration::{ContactCalibration, ContactSensing};
    match (&a.calibration, a.uncalibrated) {
        (Some(p), _) => {
            let c = ContactCalibration::load(p, &a.robot_id)
                .with_context(|| format!("--calibration {}", p.display()))?;
            tracing::info!(file = %p.display(), offset = ?c.offset, threshold = ?c.threshold, "contact calibration");
            Ok(ContactSensing::Calibrated(c))
        }
        (None, true) => {
            tracing::warn!(
                "UNCALIBRATED CONTACTS: the raw foot forces are taken as Newtons (contact above {} N). Right for sim-a1 only; on a real A1 run `deploy calibrate` first",
                deploy::calibration::CONTACT_THRESHOLD_N
            );
            Ok(ContactSensing::default())
        }
        (None, false) if a.dry_run => Ok(ContactSensing::default()),
        (None, false) => anyhow::bail!(
            "no contact calibration for robot {id:?}: measure one with `deploy calibrate --robot-id {id} --out keys/{id}.contacts.toml …` and pass --calibration keys/{id}.contacts.toml, or pass --uncalibrated for a rehearsal against sim-a1",
            id = a.robot_id
        ),
    }
}

/// Wait for Enter (unless `yes`), after saying what to do.
fn prompt(yes: bool, what: &str) -> Result<()> {
    eprintln!("{what}");
    if !yes {
        eprintln!("  press Enter to continue (Ctrl-C aborts)");
        let mut line = String::new();
        std::io::stdin().read_line(&mut line)?;
    }
    Ok(())
}

/// Mean and standard deviation of each foot's raw reading over `seconds` of new LowStates,
/// failing if the mode leaves `mode` meanwhile.
fn sample_feet(
    shared: &runtime::Shared,
    seconds: f64,
    mode: deploy::safety::Mode,
) -> Result<([f64; 4], [f64; 4])> {
    let end = std::time::Instant::now() + std::time::Duration::from_secs_f64(seconds);
    let (mut n, mut sum, mut sq) = (0u64, [0.0f64; 4], [0.0f64; 4]);
    let mut last = None;
    while std::time::Instant::now() < end {
        anyhow::ensure!(
            !CTRL_C.load(std::sync::atomic::Ordering::SeqCst),
            "interrupted"
        );
        let s = shared.status();
        anyhow::ensure!(
            s.mode == mode,
            "the robot left {} while measuring (now {})",
            mode.name(),
            s.mode.name()
        );
        if last != Some(s.state_tick) {
            last = Some(s.state_tick);
            n += 1;
            for i in 0..4 {
                sum[i] += s.foot_force_raw[i];
                sq[i] += s.foot_force_raw[i] * s.foot_force_raw[i];
            }
        }
        std::thread::sleep(std::time::Duration::from_micros(500));
    }
    anyhow::ensure!(
        n >= 10,
        "only {n} LowStates in {seconds} s: is the robot streaming?"
    );
    let mean = sum.map(|s| s / n as f64);
    let std = std::array::from_fn(|i| (sq[i] / n as f64 - mean[i] * mean[i]).max(0.0).sqrt());
    Ok((mean, std))
}

fn calibrate(a: CalibrateArgs) -> Result<()> {
    use deploy::calibration::ContactCalibration;
    use deploy::command::{ChannelCommands, Command};
    use deploy::safety::Mode;
    anyhow::ensure!(
        a.seconds.is_finite() && a.seconds > 0.0,
        "--seconds must be positive"
    );
    let (policy, _) = load_policy(&a.policy, a.pubkey.as_deref(), a.insecure_no_signature)
        .with_context(|| format!("refusing policy {}", a.policy.display()))?;
    install_sigint();
    let driver = a.link.driver()?;
    let (tx, cmds) = ChannelCommands::new();
    let mut cfg = RuntimeConfig::default();
    cfg.safety.state_timeout_s = a.state_timeout_ms * 1e-3;
    cfg.safety.stand_up_s = a.stand_up_s;
    let hz = policy.meta.control.policy_hz;
    let (rt, worker, shared) = runtime::build(driver, &policy, Box::new(cmds), cfg, None)?;
    watch_ctrl_c(shared.clone());
    let (measured, report) = std::thread::scope(|scope| {
        let robot = scope.spawn(|| rt.run(worker, hz));
        let measured = (|| -> Result<ContactCalibration> {
            let t0 = std::time::Instant::now();
            while shared.status().state_tick == 0 {
                anyhow::ensure!(
                    t0.elapsed().as_secs_f64() < 5.0,
                    "no LowState from {} within 5 s",
                    a.link.robot
                );
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            prompt(
                a.yes,
                "step 1/2: the robot is in Passive (damping). Hang it with its feet free (or lay it down, legs folded, feet unloaded).",
            )?;
            let (offset, offset_std) = sample_feet(&shared, a.seconds, Mode::Passive)?;
            eprintln!("unloaded: {offset:.1?} (std {offset_std:.2?})");
            prompt(
                a.yes,
                "step 2/2: put the robot on the ground on its feet, clear around it; it stands up next.",
            )?;
            tx.send(Command::Stand)?;
            let wait = a.stand_up_s + a.settle_s;
            let t0 = std::time::Instant::now();
            while t0.elapsed().as_secs_f64() < wait {
                let m = shared.status().mode;
                anyhow::ensure!(
                    m == Mode::StandUp || t0.elapsed().as_secs_f64() < 0.2,
                    "the robot did not stand (mode {}): see the log above",
                    m.name()
                );
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            let (loaded, loaded_std) = sample_feet(&shared, a.seconds, Mode::StandUp)?;
            eprintln!("standing: {loaded:.1?} (std {loaded_std:.2?})");
            Ok(ContactCalibration::from_readings(
                &a.robot_id,
                offset,
                offset_std,
                loaded,
                a.threshold_n,
            )?)
        })();
        let _ = tx.send(Command::Quit);
        (measured, robot.join())
    });
    let report = report.map_err(|_| anyhow::anyhow!("the robot thread panicked"))?;
    let c = measured?;
    c.write_atomic(&a.out)
        .with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "{}",
        serde_json::json!({
            "calibration": a.out,
            "robot_id": c.robot_id,
            "offset": c.offset,
            "offset_std": c.offset_std,
            "loaded": c.loaded,
            "threshold": c.threshold,
            "standing_load_n": c.standing_load_n,
            "final_mode": report.mode.name(),
        })
    );
    Ok(())
}

fn watch_ctrl_c(shared: std::sync::Arc<runtime::Shared>) {
    std::thread::spawn(move || loop {
        if CTRL_C.swap(false, std::sync::atomic::Ordering::SeqCst) {
            tracing::warn!("Ctrl-C: operator stop");
            shared
                .hooks
                .stop
                .store(true, std::sync::atomic::Ordering::SeqCst);
            std::thread::sleep(std::time::Duration::from_millis(20));
            shared
                .hooks
                .quit
                .store(true, std::sync::atomic::Ordering::SeqCst);
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    });
}

fn main() -> Result<()> {
    // Logs on stderr (default `info`, zenoh's own at `warn`; `RUST_LOG` overrides), so
    // stdout carries only the machine-readable JSON results.
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().cmd {
        Cmd::Inspect { policy, obs } => {
            let p = deploy::policy::PolicyFile::load(&policy)
                .with_context(|| format!("loading {}", policy.display()))?;
            let mut mlp = deploy::policy::Mlp::new(&p)?;
            let d = mlp.obs_dim();
            let o: Vec<f32> = match obs {
                Some(j) => {
                    serde_json::from_str(&j).context("--obs must be a JSON list of numbers")?
                }
                None => vec![0.0; d],
            };
            anyhow::ensure!(
                o.len() == d,
                "--obs has {} values, the policy expects {d}",
                o.len()
            );
            let mut a = [0.0f32; 12];
            mlp.act(&o, &mut a);
            let terms: Vec<String> = p
                .meta
                .observation
                .iter()
                .map(|t| format!("{:?}", t.name))
                .collect();
            let line = InspectLine {
                policy_version: p.meta.policy_version,
                action_space: format!("{:?}", p.meta.action_space),
                obs_dim: d,
                layers: p.layers.len(),
                trained_env_steps: p.meta.trained_env_steps,
                final_policy: p.meta.is_final(),
                sha256: &p.meta.sha256_of_tensors,
                observation: terms.join(" "),
                action: a,
            };
            println!("{}", serde_json::to_string(&line)?);
        }
        Cmd::Run(a) => run(*a)?,
        Cmd::Calibrate(a) => calibrate(*a)?,
        Cmd::Keygen { out } => {
            let key = signing::generate_key()?;
            let pubp = signing::write_keypair(&key, &out)
                .with_context(|| format!("writing {}", out.display()))?;
            println!("{}", serde_json::json!({"secret": out, "public": pubp}));
        }
        Cmd::Sign { key, policy } => {
            let k = signing::read_secret_key(&key)?;
            // Refuse to sign something the robot would refuse anyway.
            let bytes = std::fs::read(&policy).with_context(|| policy.display().to_string())?;
            deploy::policy::PolicyFile::from_bytes(&bytes)
                .with_context(|| format!("{} is not a valid policy", policy.display()))?;
            let sig = signing::sign_file(&policy, &k)?;
            println!("{}", serde_json::json!({"signature": sig}));
        }
        Cmd::Gait {
            gait,
            mu,
            coupling,
            h,
            g_c,
            seconds,
            csv,
        } => {
            anyhow::ensure!(
                seconds.is_finite() && seconds > 0.0,
                "--seconds must be positive"
            );
            anyhow::ensure!((1.0..=2.0).contains(&mu), "--mu must be in [1, 2]");
            let gait = match gait {
                GaitArg::Trot => Gait::Trot,
                GaitArg::Walk => Gait::Walk,
                GaitArg::Pace => Gait::Pace,
                GaitArg::Bound => Gait::Bound,
            };
            let net = CoupledCpg::new(
                CoupledParams::gait(gait, mu, coupling),
                gait.phase_offsets(),
            );
            let mut c = Controller::open_loop(ControllerConfig::default(), net);
            c.set_height(h);
            c.set_clearance(g_c);
            let mut out = match &csv {
                Some(p) => Some(std::io::BufWriter::new(
                    std::fs::File::create(p)
                        .with_context(|| format!("creating {}", p.display()))?,
                )),
                None => None,
            };
            if let Some(w) = out.as_mut() {
                writeln!(w, "t,{}", JOINT_NAMES.join(","))?;
            }
            let dt = 1e-3;
            let n = (seconds / dt).round() as usize;
            let mut lo = [f64::MAX; 12];
            let mut hi = [f64::MIN; 12];
            for k in 0..n {
                let q = *c.tick(dt);
                for j in 0..12 {
                    lo[j] = lo[j].min(q[j]);
                    hi[j] = hi[j].max(q[j]);
                }
                if let Some(w) = out.as_mut() {
                    let row: Vec<String> = q.iter().map(|v| format!("{v:.6}")).collect();
                    writeln!(w, "{:.3},{}", k as f64 * dt, row.join(","))?;
                }
            }
            let ranges: Vec<(&str, [f64; 2])> = (0..12)
                .map(|j| (JOINT_NAMES[j], [round4(lo[j]), round4(hi[j])]))
                .collect();
            let line = GaitLine {
                gait: format!("{gait:?}"),
                ticks: n,
                ik_clamped: c.stats.ik_clamped,
                joint_clamped: c.stats.joint_clamped,
                ranges: JointRanges(&ranges),
            };
            println!("{}", serde_json::to_string(&line)?);
        }
    }
    Ok(())
}

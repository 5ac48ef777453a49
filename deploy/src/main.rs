//! `deploy`: the robot process and its tools.
//!
//! `deploy run --policy p.safetensors --pubkey key.pub [--robot 192.168.123.10:8007]
//! [--local-port 8080] [--dry-run] [--log run.mcap] [--autostart]` runs the 1 kHz / 100 Hz
//! loop on the A1 (`deploy::runtime`). Operator commands on stdin, one per line:
//! `stand`, `walk`, `passive`, `stop` (or `q`, or an empty/space line), `quit`,
//! `v vx vy wz`, `h m`, `gc m`. Ctrl-C is an operator stop followed by exit. The robot
//! refuses a policy whose signature (`<policy>.sig`, Ed25519) or SHA-256 fails;
//! `--insecure-no-signature` skips the signature for rehearsals (logged loudly).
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
use deploy::command::stdin_commands;
use deploy::controller::{Controller, ControllerConfig};
use deploy::coupled::{CoupledCpg, CoupledParams, Gait};
use deploy::runlog::RunLog;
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
    Run(RunArgs),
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
    /// Policy file.
    #[arg(long)]
    policy: PathBuf,
    /// Public key that signed the policy.
    #[arg(long)]
    pubkey: Option<PathBuf>,
    /// Skip the signature check (rehearsal only; loudly logged).
    #[arg(long)]
    insecure_no_signature: bool,
    /// Robot low-level address.
    #[arg(long, default_value = "192.168.123.10:8007")]
    robot: SocketAddr,
    /// Local UDP port.
    #[arg(long, default_value_t = 8080)]
    local_port: u16,
    /// Local address to bind.
    #[arg(long, default_value = "0.0.0.0")]
    local_ip: std::net::IpAddr,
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
}

static CTRL_C: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_sigint(_: i32) {
    CTRL_C.store(true, std::sync::atomic::Ordering::SeqCst);
}

/// SIGINT → operator stop. `signal(2)` from the C library (no extra crate); the handler
/// only stores an atomic, which is async-signal-safe.
fn install_sigint() {
    extern "C" {
        fn signal(signum: i32, handler: extern "C" fn(i32)) -> usize;
    }
    const SIGINT: i32 = 2;
    // SAFETY: installs a handler that only performs an atomic store.
    unsafe {
        signal(SIGINT, on_sigint);
    }
}

fn run(a: RunArgs) -> Result<()> {
    let (policy, how) = load_policy(&a.policy, a.pubkey.as_deref(), a.insecure_no_signature)
        .with_context(|| format!("refusing policy {}", a.policy.display()))?;
    tracing::info!(
        policy = %a.policy.display(),
        version = policy.meta.policy_version,
        sha256 = %policy.meta.sha256_of_tensors,
        verified = ?how,
        "policy loaded"
    );
    let mut cfg = RuntimeConfig {
        autostart: a.autostart,
        max_seconds: a.seconds,
        ..RuntimeConfig::default()
    };
    cfg.safety.max_tilt = a.max_tilt;
    let log = match &a.log {
        Some(p) => Some(RunLog::create(p, 8192).with_context(|| format!("log {}", p.display()))?),
        None => None,
    };
    let sink = log.as_ref().map(|l| l.sink());
    let hz = policy.meta.control.policy_hz;
    install_sigint();
    let report = if a.dry_run {
        tracing::warn!("dry run: nothing is sent to the robot");
        let (rt, worker, shared) = runtime::build(
            DryRunDriver::new(),
            &policy,
            Box::new(stdin_commands()),
            cfg,
            sink,
        )?;
        watch_ctrl_c(shared);
        rt.run(worker, hz)
    } else {
        let local = SocketAddr::new(a.local_ip, a.local_port);
        let driver =
            UdpDriver::new(a.robot, local).with_context(|| format!("UDP {local} → {}", a.robot))?;
        tracing::info!(robot = %a.robot, %local, "A1 low-level link");
        let (rt, worker, shared) =
            runtime::build(driver, &policy, Box::new(stdin_commands()), cfg, sink)?;
        watch_ctrl_c(shared);
        rt.run(worker, hz)
    };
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
            "transitions": report.transitions.iter().map(|t| t.to_string()).collect::<Vec<_>>(),
            "driver": format!("{:?}", report.driver),
            "log_messages": summary.map(|s| s.messages),
            "log_dropped": report.log_dropped,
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
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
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
            println!(
                "{{\"policy_version\":{},\"action_space\":\"{:?}\",\"obs_dim\":{d},\"layers\":{},\"trained_env_steps\":{},\"sha256\":\"{}\",\"observation\":\"{}\",\"action\":{:?}}}",
                p.meta.policy_version,
                p.meta.action_space,
                p.layers.len(),
                p.meta.trained_env_steps,
                p.meta.sha256_of_tensors,
                terms.join(" "),
                a
            );
        }
        Cmd::Run(a) => run(a)?,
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
            let ranges: Vec<String> = (0..12)
                .map(|j| format!("\"{}\":[{:.4},{:.4}]", JOINT_NAMES[j], lo[j], hi[j]))
                .collect();
            println!(
                "{{\"gait\":\"{gait:?}\",\"ticks\":{n},\"ik_clamped\":{},\"joint_clamped\":{},\"ranges\":{{{}}}}}",
                c.stats.ik_clamped,
                c.stats.joint_clamped,
                ranges.join(",")
            );
        }
    }
    Ok(())
}

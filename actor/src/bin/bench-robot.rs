//! `bench-robot [--seconds 10] [--hidden 512,256,128]`: the robot runtime against the
//! simulated A1 over UDP on 127.0.0.1 (spawns the sibling `sim-a1 --lockstep` binary on an
//! ephemeral port), autostart (stand up 2 s, then a random-weight policy on the full
//! observation space). Prints ONE JSON line: 1 kHz tick period p50/p99/max, overruns,
//! tick work p50/p99, inference p50/p99 (µs).

use anyhow::{Context, Result};
use clap::Parser;
use deploy::a1::UdpDriver;
use deploy::command::NoCommands;
use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, PolicyFile, PolicyMeta};
use deploy::runtime::{self, RuntimeConfig};
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Command, Stdio};

#[derive(Parser)]
struct Args {
    /// Duration (s).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Hidden layer sizes.
    #[arg(long, default_value = "512,256,128", value_delimiter = ',')]
    hidden: Vec<usize>,
}

fn policy(hidden: &[usize]) -> PolicyFile {
    let layout = ObsSpace::Full.layout();
    let d = layout.dim();
    let meta = PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
    let mut sizes = vec![d];
    sizes.extend_from_slice(hidden);
    sizes.push(12);
    let mut s = 12345u64;
    let mut rnd = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 33) as f64 / (1u64 << 31) as f64 * 2.0 - 1.0) as f32 * 0.01
    };
    let n = sizes.len() - 1;
    let layers = sizes
        .windows(2)
        .enumerate()
        .map(|(k, w)| {
            let wts = (0..w[0] * w[1]).map(|_| rnd()).collect();
            let b = if k == n - 1 {
                (0..12).map(|i| [-1.0, -0.9, 0.0][i / 4]).collect()
            } else {
                vec![0.0; w[1]]
            };
            (wts, b)
        })
        .collect();
    PolicyFile {
        meta,
        layers,
        obs_mean: vec![0.0; d],
        obs_std: vec![1.0; d],
    }
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let a = Args::parse();
    let exe = std::env::current_exe()?.with_file_name("sim-a1");
    let mut child = Command::new(&exe)
        .args(["--bind", "127.0.0.1:0", "--lockstep"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .with_context(|| {
            format!(
                "spawning {} (build it: cargo build --release -p actor --bin sim-a1)",
                exe.display()
            )
        })?;
    let mut line = String::new();
    BufReader::new(child.stdout.take().context("stdout")?).read_line(&mut line)?;
    let v: serde_json::Value = serde_json::from_str(&line)?;
    let addr: SocketAddr = v["ready"].as_str().context("ready line")?.parse()?;
    let p = policy(&a.hidden);
    let driver = UdpDriver::new(addr, "127.0.0.1:0".parse()?)?;
    let cfg = RuntimeConfig {
        autostart: true,
        max_seconds: Some(a.seconds),
        ..RuntimeConfig::default()
    };
    let (rt, worker, _shared) = runtime::build(driver, &p, Box::new(NoCommands), cfg, None)?;
    let report = rt.run(worker, p.meta.control.policy_hz);
    let _ = child.kill();
    let _ = child.wait();
    let t = &report.ticks;
    println!(
        "{}",
        serde_json::json!({
            "bench": "robot_runtime_vs_sim_a1_udp",
            "seconds": a.seconds,
            "hidden": a.hidden,
            "ticks": t.ticks,
            "overruns": t.overruns,
            "tick_period_us": {"p50": t.period.quantile(0.5), "p99": t.period.quantile(0.99), "max": t.period.max()},
            "tick_work_us": {"p50": t.work.quantile(0.5), "p99": t.work.quantile(0.99), "max": t.work.max()},
            "inference_us": {"p50": report.inference.quantile(0.5), "p99": report.inference.quantile(0.99), "n": report.inference.count()},
            "final_mode": report.mode.name(),
            "transitions": report.transitions.iter().map(|t| t.to_string()).collect::<Vec<_>>(),
        })
    );
    Ok(())
}

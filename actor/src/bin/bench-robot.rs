//! `bench-robot [--seconds 10] [--hidden 512,256,128] [--mode both|normal|realtime]
//! [--rt-priority 80] [--rt-cpu N] [--rt-spin-us 50]`: the robot runtime against the
//! simulated A1 over UDP on 127.0.0.1 (spawns the sibling `sim-a1 --lockstep` binary on an
//! ephemeral port, a fresh one per measurement), autostart (stand up 2 s, then a
//! random-weight policy on the full observation space).
//!
//! `--mode both` (the default) measures `--seconds` in normal mode, then `--seconds` in
//! real-time mode (`deploy::runtime::realtime`: SCHED_FIFO, mlockall, absolute-deadline
//! sleeps), and prints ONE JSON line with both results side by side under `"normal"` and
//! `"realtime"` and `p99_ratio_realtime_vs_normal`. Each result: 1 kHz tick period
//! p50/p99/max, overruns, tick work p50/p99/max, inference p50/p99 (µs), final FSM mode and
//! the `"realtime"` object saying which mode actually ran (a refused real-time request runs
//! in normal mode and says why). `--mode normal` or `--mode realtime` measures one mode and
//! prints that result's fields at the top level of the line.

use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};
use deploy::a1::UdpDriver;
use deploy::command::NoCommands;
use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, PolicyFile, PolicyMeta};
use deploy::runtime::{self, RealtimeRequest, RuntimeConfig};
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
    /// Which scheduling to measure (`both`: normal, then real-time, `--seconds` each).
    #[arg(long, value_enum, default_value = "both")]
    mode: Mode,
    /// Real-time mode's priority, CPU and spin.
    #[command(flatten)]
    rt: deploy::runtime::RealtimeArgs,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    Both,
    Normal,
    Realtime,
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
    let rt = a.rt.request();
    let head = serde_json::json!({
        "bench": "robot_runtime_vs_sim_a1_udp",
        "seconds": a.seconds,
        "hidden": a.hidden,
    });
    let mut line = head.as_object().cloned().context("head")?;
    match a.mode {
        Mode::Both => {
            let (normal, normal_p99) = measure(&a, None)?;
            let (realtime, realtime_p99) = measure(&a, Some(rt))?;
            line.insert("mode".into(), "both".into());
            let ran = realtime["realtime"]["mode"].clone();
            line.insert("normal".into(), normal);
            line.insert("realtime".into(), realtime);
            line.insert("realtime_actual_mode".into(), ran);
            line.insert(
                "p99_ratio_realtime_vs_normal".into(),
                serde_json::json!((normal_p99 > 0.0).then_some(realtime_p99 / normal_p99)),
            );
        }
        Mode::Normal | Mode::Realtime => {
            let req = (a.mode == Mode::Realtime).then_some(rt);
            let (result, _) = measure(&a, req)?;
            line.insert(
                "mode".into(),
                if req.is_some() { "realtime" } else { "normal" }.into(),
            );
            line.extend(result.as_object().cloned().context("result")?);
        }
    }
    println!("{}", serde_json::Value::Object(line));
    Ok(())
}

/// One measurement of `--seconds` against a fresh `sim-a1 --lockstep` (`rt`: real-time
/// mode requested). Returns the result object and its tick-period p99 (µs).
fn measure(a: &Args, rt: Option<RealtimeRequest>) -> Result<(serde_json::Value, f64)> {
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
        realtime: rt,
        ..RuntimeConfig::default()
    };
    let (robot, worker, _shared) = runtime::build(driver, &p, Box::new(NoCommands), cfg, None)?;
    let report = robot.run(worker, p.meta.control.policy_hz);
    let _ = child.kill();
    let _ = child.wait();
    let t = &report.ticks;
    let p99 = t.period.quantile(0.99);
    Ok((
        serde_json::json!({
            "ticks": t.ticks,
            "overruns": t.overruns,
            "tick_period_us": {"p50": t.period.quantile(0.5), "p99": t.period.quantile(0.99), "max": t.period.max()},
            "tick_work_us": {"p50": t.work.quantile(0.5), "p99": t.work.quantile(0.99), "max": t.work.max()},
            "inference_us": {"p50": report.inference.quantile(0.5), "p99": report.inference.quantile(0.99), "n": report.inference.count()},
            "final_mode": report.mode.name(),
            "transitions": report.transitions.iter().map(|t| t.to_string()).collect::<Vec<_>>(),
            "realtime": report.realtime_json(),
        }),
        p99,
    ))
}

//! `bench-cluster`: the single-node mode end to end (in-process router + learner, actor
//! processes) on `configs/train/forward.toml`, with 1 and then 2 actor processes. Prints one
//! JSON line:
//! - `samples_per_s`: consumed samples per second of training wall time (first iteration
//!   excluded: start-up and the first policy load);
//! - `actor_comm_fraction`: share of the actors' busy time (stepping + policy loading +
//!   conversion/encode/put) spent converting, encoding and putting chunks (goal ≤ 3 %);
//! - `policy_latency_ms`: from the learner's `policy/v/<v>` put to a subscriber on another
//!   session of the same router (median and max over the run);
//! - the learner's counters.
//!
//! `bench-cluster [--iterations 8] [--config configs/train/forward.toml]`

use anyhow::{Context, Result};
use learner::cluster::ServeOptions;
use learner::runner::TrainConfig;
use std::sync::Arc;
use std::time::Instant;
use zenoh::Wait;

fn arg(name: &str) -> Option<String> {
    let a: Vec<String> = std::env::args().collect();
    a.iter()
        .position(|x| x == name)
        .and_then(|i| a.get(i + 1))
        .cloned()
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn one(actors: u32, iterations: u64, config: &str) -> Result<serde_json::Value> {
    let path = actor::resolve_path(std::path::Path::new(config));
    let mut cfg = TrainConfig::from_file(&path).context("config")?;
    cfg.max_iterations = iterations;
    cfg.save_interval = 1_000_000;
    let out = std::env::temp_dir().join(format!(
        "cpgrl-bench-cluster-{}-{actors}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&out);
    cfg.out_dir = Some(out.clone());
    let mut o = ServeOptions::new(cfg);
    o.run_id = format!("bench-{actors}");
    let published: learner::cluster::PublishLog = Arc::default();
    o.publish_times = Some(published.clone());
    let port = learner::local::free_port()?;
    o.listen = vec![format!("tcp/127.0.0.1:{port}")];
    // A subscriber on its own session (connects once the router is up).
    let received: learner::cluster::PublishLog = Arc::default();
    let keys = broker::RunKeys::new(&o.run_id)?;
    {
        let received = received.clone();
        let ep = format!("tcp/127.0.0.1:{port}");
        let keys = keys.clone();
        std::thread::spawn(move || -> Result<()> {
            let cfg = broker::session::client_config(&[ep.as_str()])?;
            let s = zenoh::open(cfg)
                .wait()
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let k2 = keys.clone();
            let _sub = s
                .declare_subscriber(keys.policy_versions())
                .callback(move |sample| {
                    if let Some(v) = k2.parse_policy_version(sample.key_expr().as_str()) {
                        received
                            .lock()
                            .unwrap_or_else(|e| e.into_inner())
                            .push((v, Instant::now()));
                    }
                })
                .wait()
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            std::thread::sleep(std::time::Duration::from_secs(3600));
            Ok(())
        });
    }
    let outcome = learner::local::run_local_on(o, actors, port)?;
    let h = &outcome.history;
    let sps = if h.len() >= 2 {
        let (a, b) = (&h[0], &h[h.len() - 1]);
        (b.env_steps - a.env_steps) as f64 / (b.wall_s - a.wall_s)
    } else {
        f64::NAN
    };
    let (mut step, mut comm, mut load, mut chunks) = (0.0, 0.0, 0.0, 0u64);
    for id in 0..actors {
        let log = std::fs::read_to_string(out.join(format!("actor-{id}.log"))).unwrap_or_default();
        if let Some(j) = log
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        {
            step += j["step_s"].as_f64().unwrap_or(0.0);
            comm += j["comm_s"].as_f64().unwrap_or(0.0);
            load += j["policy_load_s"].as_f64().unwrap_or(0.0);
            chunks += j["chunks_sent"].as_u64().unwrap_or(0);
        }
    }
    let pubs = published.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let recv = received.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let mut lat: Vec<f64> = pubs
        .iter()
        .filter_map(|(v, t)| {
            recv.iter()
                .find(|(w, _)| w == v)
                .map(|(_, r)| r.duration_since(*t).as_secs_f64() * 1e3)
        })
        .collect();
    let n_lat = lat.len();
    let median = quantile(&mut lat, 0.5);
    let max = quantile(&mut lat, 1.0);
    let _ = std::fs::remove_dir_all(&out);
    Ok(serde_json::json!({
        "actors": actors,
        "iterations": outcome.status.iteration,
        "samples_per_s": (sps * 10.0).round() / 10.0,
        "actor_comm_fraction": if step + comm + load > 0.0 { ((comm / (step + comm + load)) * 1e4).round() / 1e4 } else { f64::NAN },
        "actor_chunks": chunks,
        "actor_step_s": (step * 100.0).round() / 100.0,
        "actor_comm_s": (comm * 1000.0).round() / 1000.0,
        "actor_policy_load_s": (load * 1000.0).round() / 1000.0,
        "policy_latency_ms": {"median": (median * 100.0).round() / 100.0, "max": (max * 100.0).round() / 100.0, "n": n_lat},
        "counters": outcome.status.counters,
    }))
}

fn main() -> Result<()> {
    // PPO updates reuse MB-sized buffers: keep them mapped (learner::alloc).
    learner::alloc::keep_freed_memory();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_ansi(false)
        .with_writer(std::io::stderr)
        .init();
    let iterations: u64 = arg("--iterations").map_or(Ok(8), |s| s.parse())?;
    let config = arg("--config").unwrap_or_else(|| "configs/train/forward.toml".into());
    let r1 = one(1, iterations, &config)?;
    let r2 = one(2, iterations, &config)?;
    println!(
        "{}",
        serde_json::json!({"bench": "cluster", "config": config, "single_node": [r1, r2]})
    );
    Ok(())
}

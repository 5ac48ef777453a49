//! `bench-learner`: the learner's capacity. The distributed learner (`learner serve`, in
//! this process, its own zenoh router) is fed synthetic trajectory chunks by N fake actors
//! (threads, one zenoh session each) that send as fast as their credits allow, so the
//! learner, not the actors, sets the pace. Prints ONE JSON line with, per actor count,
//! the samples per second it consumed (decode, GAE, update; the first `--warmup`
//! iterations excluded), its update and wait times, and its counters.
//!
//! ```text
//! bench-learner [--actors 1,2,4,8] [--iterations 12] [--warmup 2]
//!     [--config configs/train/forward_cpu.toml] [--max-policy-lag 1]
//! ```
//!
//! Each actor sends chunks of `num_envs / actors` environments, as the real actors' share
//! of the batch (the learner grants each actor credit for a few chunks in flight). The
//! chunks are random but well-formed (observations, actions, log-probs, rewards,
//! resets), generated once per actor and re-sent with the newest policy version the actor
//! has seen, so generating them costs the actors next to nothing.

use anyhow::{Context, Result};
use broker::msg::{
    new_incarnation, Codec, Credit, Limits, Outbox, Policy, RejectCounters, TrajectoryChunk,
};
use broker::{session, RunKeys};
use clap::Parser;
use learner::cluster::{serve, ServeOptions};
use learner::runner::TrainConfig;
use rand::{Rng, SeedableRng};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;
use zenoh::Wait;

#[derive(Parser)]
#[command(
    name = "bench-learner",
    about = "Samples/s one learner consumes from N fast actors"
)]
struct Args {
    /// Actor counts to measure, one learner run each.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    actors: Vec<u32>,
    /// Learner iterations per run.
    #[arg(long, default_value_t = 12)]
    iterations: u64,
    /// Iterations left out of the rate (start-up, first policy load).
    #[arg(long, default_value_t = 2)]
    warmup: u64,
    /// Run config (batch size, update).
    #[arg(long, default_value = "configs/train/forward_cpu.toml")]
    config: std::path::PathBuf,
    /// The learner's `--max-policy-lag`.
    #[arg(long, default_value_t = 1)]
    max_policy_lag: u64,
}

fn synthetic_chunk(seed: u64, steps: u32, envs: u32, obs_dim: u32) -> TrajectoryChunk {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (n, d, a) = (envs as usize, obs_dim as usize, 12usize);
    let m = steps as usize * n;
    let flags: Vec<u8> = (0..m)
        .map(|_| {
            if rng.random::<f32>() < 0.002 {
                broker::msg::FLAG_TERMINATED
            } else {
                0
            }
        })
        .collect();
    let episodes = flags.iter().filter(|f| **f != 0).count();
    TrajectoryChunk {
        n_steps: steps,
        n_envs: envs,
        obs_dim,
        act_dim: a as u32,
        obs: (0..m * d).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
        actions: (0..m * a).map(|_| rng.random_range(-0.5f32..0.5)).collect(),
        log_probs: (0..m).map(|_| rng.random_range(-8.0f32..-2.0)).collect(),
        values: vec![0.0; m],
        rewards: (0..m).map(|_| rng.random_range(0.0f32..0.02)).collect(),
        reward_term_sums: vec![0.0; actor::wire::NUM_TERM_SUMS],
        flags,
        bootstrap_obs: (0..n * d).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
        timeout_index: Vec::new(),
        timeout_obs: Vec::new(),
        episode_returns: vec![1.0; episodes],
        episode_lengths: vec![500; episodes],
    }
}

/// One fake actor: live token, credits, newest version, chunks while credit lasts.
fn fake_actor(
    ep: String,
    run: String,
    id: u32,
    chunk: TrajectoryChunk,
    stop: Arc<AtomicBool>,
    sent: Arc<AtomicU64>,
) -> Result<()> {
    let keys = RunKeys::new(&run)?;
    let codec = Codec::new(&run, Limits::default());
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let s = loop {
        match zenoh::open(session::client_config(&[ep.as_str()])?).wait() {
            Ok(s) => break s,
            Err(_) if !stop.load(Ordering::Relaxed) => {
                std::thread::sleep(Duration::from_millis(100))
            }
            Err(e) => anyhow::bail!("connect: {e}"),
        }
    };
    let grant = Arc::new(AtomicU64::new(0));
    let version = Arc::new(AtomicU64::new(0));
    let _credits = {
        let (codec, grant) = (codec.clone(), grant.clone());
        s.declare_subscriber(keys.credit(id))
            .callback(move |smp| {
                let c = RejectCounters::new();
                if let Ok((_, cr)) =
                    codec.decode_as_counted::<Credit>(&smp.payload().to_bytes(), &c)
                {
                    grant.fetch_max(cr.grant, Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?
    };
    let _versions = {
        let (codec, version) = (codec.clone(), version.clone());
        s.declare_subscriber(keys.policy_versions())
            .callback(move |smp| {
                let c = RejectCounters::new();
                if let Ok((h, _)) = codec.decode_as_counted::<Policy>(&smp.payload().to_bytes(), &c)
                {
                    version.fetch_max(h.policy_version, Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(|e| anyhow::anyhow!("{e}"))?
    };
    let incarnation = new_incarnation();
    let _token = rt
        .block_on(session::declare_alive(
            &s,
            keys.alive_actor(id, incarnation),
        ))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let publisher = rt
        .block_on(session::trajectory_publisher(&s, keys.traj(id)))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut outbox = Outbox::new(codec, id, incarnation);
    let mut n = 0u64;
    while !stop.load(Ordering::Relaxed) {
        if n < grant.load(Ordering::Relaxed) {
            let bytes = outbox.encode_to_vec(version.load(Ordering::Relaxed), &chunk)?;
            publisher
                .put(bytes)
                .wait()
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            n += 1;
            sent.fetch_add(1, Ordering::Relaxed);
        } else {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    Ok(())
}

fn one(a: &Args, actors: u32) -> Result<serde_json::Value> {
    let path = actor::resolve_path(&a.config);
    let mut cfg = TrainConfig::from_file(&path).context("config")?;
    cfg.max_iterations = a.iterations;
    cfg.max_minutes = 0.0;
    let out = std::env::temp_dir().join(format!(
        "cpgrl-bench-learner-{}-{actors}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&out);
    cfg.out_dir = Some(out.clone());
    let probe = actor::vec_env::VecEnv::from_config(cfg.env.clone(), 1, 1, 1)?;
    let obs_dim = probe.obs_dim() as u32;
    drop(probe);
    let run = format!("bench-learner-{}-{actors}", std::process::id());
    let ep = format!("tcp/127.0.0.1:{}", learner::local::free_port()?);
    let mut o = ServeOptions::new(cfg.clone());
    o.run_id = run.clone();
    o.listen = vec![ep.clone()];
    o.max_policy_lag = a.max_policy_lag;
    let steps = cfg.num_steps_per_env as u32;
    let envs_per_chunk = (cfg.num_envs as u32 / actors).max(1);
    let learner = std::thread::spawn(move || serve(o));
    let stop = Arc::new(AtomicBool::new(false));
    let sent = Arc::new(AtomicU64::new(0));
    let handles: Vec<_> = (0..actors)
        .map(|id| {
            let chunk = synthetic_chunk(id as u64 + 1, steps, envs_per_chunk, obs_dim);
            let (ep, run, stop, sent) = (ep.clone(), run.clone(), stop.clone(), sent.clone());
            std::thread::spawn(move || fake_actor(ep, run, id, chunk, stop, sent))
        })
        .collect();
    let outcome = learner
        .join()
        .map_err(|_| anyhow::anyhow!("learner panicked"))??;
    stop.store(true, Ordering::Relaxed);
    for h in handles {
        h.join().map_err(|_| anyhow::anyhow!("actor panicked"))??;
    }
    let _ = std::fs::remove_dir_all(&out);
    let h = &outcome.history;
    let w = (a.warmup as usize).min(h.len().saturating_sub(2));
    let (first, last) = (&h[w], &h[h.len() - 1]);
    let samples_per_s = (last.env_steps - first.env_steps) as f64 / (last.wall_s - first.wall_s);
    let median = |f: &dyn Fn(&learner::metrics::IterationMetrics) -> f64| {
        let mut v: Vec<f64> = h[w + 1..].iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let c = &outcome.status.counters;
    Ok(serde_json::json!({
        "actors": actors,
        "envs_per_chunk": envs_per_chunk,
        "samples_per_s": samples_per_s,
        "batch_samples": cfg.num_envs * cfg.num_steps_per_env,
        "update_s_median": median(&|m| m.update_s),
        "wait_s_median": median(&|m| m.collect_s),
        "chunks_sent": sent.load(Ordering::Relaxed),
        "received": c.received,
        "consumed": c.consumed,
        "dropped_stale": c.dropped_stale,
        "rejected": c.rejected,
    }))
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
    anyhow::ensure!(
        a.iterations > a.warmup + 1,
        "--iterations must exceed --warmup + 1"
    );
    let mut rows = Vec::new();
    for &n in &a.actors {
        let r = one(&a, n)?;
        eprintln!("{r}");
        rows.push(r);
    }
    let best = rows
        .iter()
        .filter_map(|r| r["samples_per_s"].as_f64())
        .fold(0.0, f64::max);
    println!(
        "{}",
        serde_json::json!({
            "bench": "learner_capacity",
            "config": a.config,
            "max_policy_lag": a.max_policy_lag,
            "iterations": a.iterations,
            "warmup": a.warmup,
            "threads": candle_core::utils::get_num_threads(),
            "runs": rows,
            "max_samples_per_s": best,
        })
    );
    Ok(())
}

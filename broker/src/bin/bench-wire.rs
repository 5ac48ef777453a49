//! `bench-wire`: prints ONE JSON line with medians for a typical trajectory chunk
//! (T = 24, N = 64, obs_dim 80, act_dim 12):
//! - encode and decode time (µs) and throughput (MB/s, 1 MB = 10⁶ bytes), with a plain
//!   `memcpy` of the same number of bytes as the baseline (ratios = cost / memcpy cost);
//! - the checksum alone: CRC-32 (used) vs SHA-256 (the alternative) over the same bytes;
//! - zenoh loopback put → receive latency (one message in flight) and throughput (a burst),
//!   between two client sessions in one process through an in-process router on 127.0.0.1.
//!
//! `bench-wire [--iters 200] [--messages 200]`

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use broker::keys::RunKeys;
use broker::msg::{new_incarnation, Codec, Limits, Outbox, TrajectoryChunk, FLAG_TRUNCATED};
use broker::session;
use clap::Parser;
use serde_json::json;
use sha2::Digest;

#[derive(Debug, Parser)]
struct Args {
    /// Codec iterations (median).
    #[arg(long, default_value_t = 200)]
    iters: usize,
    /// zenoh messages for latency and for throughput (≥ 100).
    #[arg(long, default_value_t = 200)]
    messages: usize,
}

fn chunk() -> TrajectoryChunk {
    let (t, n, o, a) = (24u32, 64u32, 80u32, 12u32);
    let tn = (t * n) as usize;
    let mut flags = vec![0u8; tn];
    for i in (0..tn).step_by(97) {
        flags[i] = FLAG_TRUNCATED;
    }
    let timeout_index: Vec<u32> = (0..tn).step_by(97).map(|i| i as u32).collect();
    TrajectoryChunk {
        n_steps: t,
        n_envs: n,
        obs_dim: o,
        act_dim: a,
        obs: (0..tn * o as usize)
            .map(|i| ((i * 7919) % 1000) as f32 * 1e-3 - 0.5)
            .collect(),
        actions: (0..tn * a as usize)
            .map(|i| ((i * 31) % 200) as f32 * 1e-2 - 1.0)
            .collect(),
        log_probs: vec![-3.2; tn],
        values: vec![1.5; tn],
        rewards: vec![0.02; tn],
        reward_term_sums: vec![0.5; 10],
        flags,
        bootstrap_obs: vec![0.1; (n * o) as usize],
        timeout_obs: vec![0.2; timeout_index.len() * o as usize],
        timeout_index,
        episode_returns: vec![20.0; 8],
        episode_lengths: vec![1000; 8],
    }
}

async fn recv(
    rx: &mut tokio::sync::mpsc::UnboundedReceiver<(Instant, usize)>,
) -> Result<(Instant, usize)> {
    tokio::time::timeout(Duration::from_secs(10), rx.recv())
        .await
        .ok()
        .flatten()
        .context("message not received within 10 s")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn time_us(iters: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..iters.min(10) {
        f();
    }
    median(
        (0..iters)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e6
            })
            .collect(),
    )
}

fn mbps(bytes: usize, us: f64) -> f64 {
    bytes as f64 / us
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> Result<()> {
    let args = Args::parse();
    anyhow::ensure!(args.messages >= 100, "--messages must be ≥ 100");
    let run = "bench-wire";
    let codec = Codec::new(run, Limits::default());
    let c = chunk();
    let mut buf = Vec::new();
    let meta = broker::msg::Meta::default();
    codec.encode(&meta, &c, &mut buf)?;
    let len = buf.len();

    let encode_us = time_us(args.iters, || {
        codec.encode(&meta, &c, &mut buf).unwrap();
        std::hint::black_box(&buf);
    });
    let decode_us = time_us(args.iters, || {
        std::hint::black_box(codec.decode_as::<TrajectoryChunk>(&buf).unwrap());
    });
    let mut dst = vec![0u8; len];
    let memcpy_us = time_us(args.iters, || {
        dst.copy_from_slice(std::hint::black_box(&buf));
        std::hint::black_box(&dst);
    });
    let crc_us = time_us(args.iters, || {
        std::hint::black_box(crc32fast::hash(std::hint::black_box(&buf)));
    });
    let sha_us = time_us(args.iters.min(50), || {
        std::hint::black_box(sha2::Sha256::digest(std::hint::black_box(&buf)));
    });

    // zenoh: in-process router + two clients on loopback.
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let _router = session::open(session::router_config(&[&ep])?).await?;
    let actor = session::open(session::client_config(&[&ep])?).await?;
    let learner = session::open(session::client_config(&[&ep])?).await?;
    let keys = RunKeys::new(run)?;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<(Instant, usize)>();
    let _sub = learner
        .declare_subscriber(keys.traj_all())
        .callback(move |s| {
            let _ = tx.send((Instant::now(), s.payload().len()));
        })
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let publisher = session::trajectory_publisher(&actor, keys.traj(0)).await?;
    let t0 = Instant::now();
    while !publisher
        .matching_status()
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .matching()
    {
        anyhow::ensure!(
            t0.elapsed() < Duration::from_secs(10),
            "no subscriber match"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let mut outbox = Outbox::new(codec.clone(), 0, new_incarnation());

    // Latency: one message in flight; encoded before the timer starts, so the timer covers
    // put → subscriber callback only (10 warm-up messages dropped).
    let mut lat = Vec::with_capacity(args.messages);
    for _ in 0..args.messages + 10 {
        let bytes = outbox.encode_to_vec(0, &c)?;
        let sent = Instant::now();
        publisher
            .put(bytes)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let (at, n) = recv(&mut rx).await?;
        anyhow::ensure!(n == len, "received {n} bytes, sent {len}");
        lat.push((at - sent).as_secs_f64() * 1e6);
    }
    let lat: Vec<f64> = lat.split_off(10);
    let mut sorted = lat.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let p99 = sorted[(sorted.len() * 99 / 100).min(sorted.len() - 1)];

    // Throughput: a burst of pre-encoded messages (ZBytes clones are cheap).
    let payload = zenoh::bytes::ZBytes::from(outbox.encode_to_vec(0, &c)?);
    let start = Instant::now();
    for _ in 0..args.messages {
        publisher
            .put(payload.clone())
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let mut last = start;
    for _ in 0..args.messages {
        last = recv(&mut rx).await?.0;
    }
    let burst_s = (last - start).as_secs_f64();

    let out = json!({
        "bench": "bench-wire",
        "chunk": {"T": 24, "N": 64, "obs_dim": 80, "act_dim": 12, "message_bytes": len},
        "encode_us": encode_us,
        "decode_us": decode_us,
        "memcpy_us": memcpy_us,
        "encode_MBps": mbps(len, encode_us),
        "decode_MBps": mbps(len, decode_us),
        "memcpy_MBps": mbps(len, memcpy_us),
        "encode_vs_memcpy": encode_us / memcpy_us,
        "decode_vs_memcpy": decode_us / memcpy_us,
        "crc32_us": crc_us,
        "sha256_us": sha_us,
        "sha256_vs_crc32": sha_us / crc_us,
        "zenoh_latency_us_p50": median(lat.clone()),
        "zenoh_latency_us_p99": p99,
        "zenoh_latency_messages": lat.len(),
        "zenoh_throughput_msgs_per_s": args.messages as f64 / burst_s,
        "zenoh_throughput_MBps": (args.messages * len) as f64 / burst_s / 1e6,
        "zenoh_throughput_messages": args.messages,
        "topology": "2 clients via in-process router, tcp/127.0.0.1, Block, one process",
        "iters": args.iters,
    });
    println!("{out}");
    Ok(())
}

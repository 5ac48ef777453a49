//! `actor`: one cpgrl actor process (see `actor::worker`).
//!
//! ```text
//! actor --connect tcp/127.0.0.1:7447 --run <run_id> --id <u32> [--envs N] [--threads T]
//!       [--seed S] [--lease-ms 3000] [--zenoh-config client.json5]
//!       [--tls-ca ca.pem --tls-cert c.pem --tls-key k.pem]
//!       [--trust-key <hex public key>]… [--max-chunks K] [--parent-pid PID]
//! ```
//! `--zenoh-config` is a zenoh JSON5 client config (e.g. `configs/zenoh/client-tls.json5`);
//! `--connect` and the TLS flags, when given, replace its endpoints and certificate paths.
//! Needs no config file: the environment comes from the learner's run spec. Retries forever
//! while the router or the learner is away. Exits cleanly on SIGINT / SIGTERM.

mod stop;

use actor::worker::{self, WorkerArgs};
use anyhow::{Context, Result};
use clap::Parser;
use std::path::PathBuf;

/// Command line of an actor (shared with `learner actor`).
#[derive(Debug, Parser)]
#[command(
    name = "actor",
    about = "cpgrl actor: streams rollouts to the learner over zenoh"
)]
struct Cli {
    /// Router endpoint(s), e.g. tcp/127.0.0.1:7447 (repeatable; default: the zenoh config
    /// file's).
    #[arg(long, required_unless_present = "zenoh_config")]
    connect: Vec<String>,
    /// zenoh JSON5 client config file (TLS, lease, retry; e.g. configs/zenoh/client-tls.json5).
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// Run id.
    #[arg(long)]
    run: String,
    /// Actor id (unique per run).
    #[arg(long)]
    id: u32,
    /// Environments (default: the run spec's envs_per_actor).
    #[arg(long)]
    envs: Option<usize>,
    /// Environment threads (default: the run spec's threads_per_actor).
    #[arg(long)]
    threads: Option<usize>,
    /// Environment seed (default: from the run seed, the id and the incarnation).
    #[arg(long)]
    seed: Option<u64>,
    /// zenoh link lease (ms).
    #[arg(long, default_value_t = broker::session::DEFAULT_LEASE_MS)]
    lease_ms: u64,
    #[command(flatten)]
    tls: broker::cli::TlsArgs,
    /// Trusted policy-signing public key (hex; repeatable). Without any, unsigned policies
    /// are accepted.
    #[arg(long)]
    trust_key: Vec<String>,
    /// Stop after this many chunks.
    #[arg(long)]
    max_chunks: Option<u64>,
    /// Stop when the process with this id is no longer this one's parent (`learner local`
    /// passes its own, so its actors end with it even when it is killed).
    #[arg(long)]
    parent_pid: Option<u32>,
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let tls = cli.tls.files();
    let trusted_keys = cli
        .trust_key
        .iter()
        .map(|k| broker::signing::public_key_from_hex(k))
        .collect::<Result<Vec<_>, _>>()
        .context("--trust-key")?;
    let args = WorkerArgs {
        connect: cli.connect,
        zenoh_config: cli.zenoh_config,
        run: cli.run,
        id: cli.id,
        envs: cli.envs,
        threads: cli.threads,
        seed: cli.seed,
        lease_ms: cli.lease_ms,
        tls,
        trusted_keys,
        max_chunks: cli.max_chunks,
    };
    // SIGINT / SIGTERM: the worker checks the flag between steps.
    let stop = stop::actor_stop(cli.parent_pid)?;
    let stats = worker::run(&args, stop).context("actor")?;
    eprintln!("{}", serde_json::to_string(&stats)?);
    Ok(())
}

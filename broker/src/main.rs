//! `broker`: cpgrl's zenoh router on the pinned zenoh (no plugin ABI to match).
//!
//! ```text
//! broker --listen tcp/0.0.0.0:7447 [--config configs/zenoh/router-tcp.json5] [--lease-ms 3000]
//!        [--store /var/lib/cpgrl/store]
//! ```
//! The router keeps every run's last `policy/final` and `policy/latest` and answers queries
//! for them (`broker::store`), so a robot started after the learner exited gets the final
//! weights; with `--store DIR` they are kept on disk and survive a router restart.
//! With `--config`, the file is loaded first (unknown keys are errors) and `--listen`, if
//! given, replaces its listen endpoints. The mode is forced to `router` and multicast
//! scouting is always off. Logs go through `tracing` (`RUST_LOG`, default `info`). Exits
//! cleanly (closing the zenoh session) on Ctrl-C / SIGINT or SIGTERM.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use tracing::info;

use broker::session;
use broker::store::{self, PolicyStore};

#[derive(Debug, Parser)]
#[command(name = "broker", about = "cpgrl zenoh router")]
struct Args {
    /// Endpoint(s) to listen on, e.g. tcp/0.0.0.0:7447 (repeatable). Default: the config
    /// file's endpoints, or tcp/127.0.0.1:7447 without a config file.
    #[arg(long)]
    listen: Vec<String>,
    /// zenoh JSON5 config file (e.g. configs/zenoh/router-tcp.json5).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Link lease in ms (overrides the config file).
    #[arg(long)]
    lease_ms: Option<u64>,
    /// Directory where the router keeps each run's last policy/final and policy/latest
    /// (kept across restarts). Without it they are kept in memory only.
    #[arg(long)]
    store: Option<PathBuf>,
}

fn build_config(args: &Args) -> Result<zenoh::Config> {
    Ok(session::router_config_from(
        args.config.as_deref(),
        &args.listen,
        args.lease_ms,
        None,
    )?)
}

/// Handlers are installed before the router opens, so a signal that arrives while it starts
/// is not lost.
struct Signals {
    term: tokio::signal::unix::Signal,
    int: tokio::signal::unix::Signal,
}

impl Signals {
    fn install() -> Result<Signals> {
        use tokio::signal::unix::{signal, SignalKind};
        Ok(Signals {
            term: signal(SignalKind::terminate()).context("installing SIGTERM handler")?,
            int: signal(SignalKind::interrupt()).context("installing SIGINT handler")?,
        })
    }

    async fn wait(&mut self) -> &'static str {
        tokio::select! {
            _ = self.int.recv() => "SIGINT",
            _ = self.term.recv() => "SIGTERM",
        }
    }
}

#[tokio::main]
async fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let cfg = build_config(&args)?;
    let store = std::sync::Arc::new(match &args.store {
        Some(dir) => PolicyStore::open(dir)?,
        None => PolicyStore::in_memory(),
    });
    let mut signals = Signals::install()?;
    let listen = cfg.get_json("listen/endpoints").unwrap_or_default();
    let session = session::open(cfg).await.context("opening zenoh router")?;
    let _store = store::serve(&session, store.clone())?;
    info!(
        zid = %session.zid(),
        %listen,
        store = %args.store.as_deref().map_or("memory".into(), |d| d.display().to_string()),
        runs = ?store.runs(),
        "broker router up"
    );
    let why = signals.wait().await;
    info!(signal = why, "shutting down");
    session
        .close()
        .await
        .map_err(|e| anyhow::anyhow!("closing session: {e}"))?;
    info!("broker stopped");
    Ok(())
}

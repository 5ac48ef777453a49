//! The single-node test mode (`learner local`): the learner hosts the zenoh router
//! in-process on a free 127.0.0.1 port — or, given `connect` endpoints, joins an existing
//! router (a `broker` that keeps the final policy for robots started later) — spawns N actor
//! **processes** on the same endpoint, zenoh config file and TLS layout
//! (`<dir>/actor-<id>.{pem,key}`), supervises them (an actor that exits is restarted with a
//! new incarnation; an actor stops when the learner is gone, even after a SIGKILL) and trains with [`crate::cluster::serve()`]. Actors run the `actor` binary next to the learner binary
//! (`target/release/actor`); when it is missing and the learner was started by
//! `cargo run`, it is built first (`$CARGO build --release -p actor`); failing that the
//! learner runs its own `learner actor` subcommand (same code, `actor::worker`).

use crate::cluster::{serve, ClusterError, ServeOptions, ServeOutcome};
use broker::TlsLayout;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How to start one actor process.
#[derive(Debug, Clone)]
pub struct ActorCommand {
    /// Program.
    pub program: PathBuf,
    /// Leading arguments (e.g. `actor` when the learner binary plays the actor).
    pub prefix: Vec<String>,
}

/// How the actors reach the router.
#[derive(Debug, Clone)]
pub struct ActorLink {
    /// Router endpoint.
    pub endpoint: String,
    /// zenoh JSON5 config file (`--zenoh-config`).
    pub zenoh_config: Option<PathBuf>,
    /// TLS layout: actor k uses `<dir>/actor-<k>.{pem,key}`.
    pub tls: Option<TlsLayout>,
}

impl ActorCommand {
    /// A command line for actor `id` of `run`; the actor stops when this process is gone
    /// (`--parent-pid`).
    pub fn command(&self, link: &ActorLink, run: &str, id: u32, threads: usize) -> Command {
        let mut c = Command::new(&self.program);
        c.args(&self.prefix)
            .args(["--connect", &link.endpoint, "--run", run, "--id"])
            .arg(id.to_string())
            .args(["--threads", &threads.to_string()])
            .args(["--parent-pid", &std::process::id().to_string()]);
        if let Some(f) = &link.zenoh_config {
            c.arg("--zenoh-config").arg(f);
        }
        if let Some(t) = &link.tls {
            let f = t.files(&format!("actor-{id}"));
            c.arg("--tls-ca")
                .arg(f.root_ca)
                .arg("--tls-cert")
                .arg(f.cert)
                .arg("--tls-key")
                .arg(f.key);
        }
        c
    }
}

/// Find (or build) the actor binary; see the module doc.
pub fn locate_actor() -> ActorCommand {
    let me = std::env::current_exe().ok();
    let dir = me.as_deref().and_then(Path::parent).map(Path::to_path_buf);
    if let Some(dir) = &dir {
        let cand = dir.join("actor");
        let fresh = |p: &Path| {
            let (Ok(a), Some(Ok(b))) = (
                p.metadata().and_then(|m| m.modified()),
                me.as_deref()
                    .map(|e| e.metadata().and_then(|m| m.modified())),
            ) else {
                return false;
            };
            // an actor binary much older than the learner is probably from another checkout state
            a + Duration::from_secs(3600) >= b
        };
        if !(cand.exists() && fresh(&cand)) {
            if let Ok(cargo) = std::env::var("CARGO") {
                tracing::info!("building the actor binary: {cargo} build --release -p actor");
                let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
                let ok = Command::new(cargo)
                    .args(["build", "--release", "-p", "actor", "--manifest-path"])
                    .arg(manifest)
                    .status()
                    .map(|s| s.success())
                    .unwrap_or(false);
                if !ok {
                    tracing::warn!("building the actor binary failed");
                }
            }
        }
        if cand.exists() {
            return ActorCommand {
                program: cand,
                prefix: vec![],
            };
        }
    }
    tracing::warn!("no actor binary next to the learner: using `learner actor`");
    ActorCommand {
        program: me.unwrap_or_else(|| PathBuf::from("learner")),
        prefix: vec!["actor".into()],
    }
}

/// A free TCP port on 127.0.0.1 (bound and released; tiny race with other processes).
pub fn free_port() -> std::io::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// Spawns and supervises the actor processes.
pub struct Supervisor {
    children: Arc<Mutex<Vec<Option<Child>>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Restarts done.
    pub restarts: Arc<std::sync::atomic::AtomicU64>,
}

impl Supervisor {
    /// Start `n` actors (ids 0..n) with logs in `log_dir/actor-<id>.log`.
    pub fn start(
        cmd: ActorCommand,
        link: ActorLink,
        run: String,
        n: u32,
        threads: usize,
        log_dir: PathBuf,
    ) -> Self {
        let spawn = {
            let (cmd, link, run, log_dir) = (cmd, link, run, log_dir);
            move |id: u32| -> Option<Child> {
                let log = std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(log_dir.join(format!("actor-{id}.log")))
                    .ok()?;
                let err = log.try_clone().ok()?;
                match cmd
                    .command(&link, &run, id, threads)
                    .stdin(Stdio::null())
                    .stdout(log)
                    .stderr(err)
                    .spawn()
                {
                    Ok(c) => Some(c),
                    Err(e) => {
                        tracing::error!(error = %e, "spawning actor {id}");
                        None
                    }
                }
            }
        };
        let children: Arc<Mutex<Vec<Option<Child>>>> =
            Arc::new(Mutex::new((0..n).map(&spawn).collect()));
        let stop = Arc::new(AtomicBool::new(false));
        let restarts = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let thread = {
            let (children, stop, restarts) = (children.clone(), stop.clone(), restarts.clone());
            std::thread::spawn(move || {
                let mut backoff = vec![Instant::now(); n as usize];
                while !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(200));
                    let mut ch = children.lock().unwrap_or_else(|e| e.into_inner());
                    for (id, c) in ch.iter_mut().enumerate() {
                        let exited = match c {
                            Some(child) => !matches!(child.try_wait(), Ok(None)),
                            None => true,
                        };
                        if exited && !stop.load(Ordering::Relaxed) && backoff[id] <= Instant::now()
                        {
                            tracing::warn!(id, "actor process exited: restarting");
                            *c = spawn(id as u32);
                            restarts.fetch_add(1, Ordering::Relaxed);
                            backoff[id] = Instant::now() + Duration::from_secs(1);
                        }
                    }
                }
            })
        };
        Self {
            children,
            stop,
            thread: Some(thread),
            restarts,
        }
    }

    /// Stop supervising and end every actor: SIGTERM (an actor finishes its chunk, logs its
    /// statistics and closes its session), SIGKILL after 5 s.
    pub fn shutdown(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        let mut ch = self.children.lock().unwrap_or_else(|e| e.into_inner());
        for c in ch.iter_mut().flatten() {
            let _ = Command::new("kill")
                .args(["-TERM", &c.id().to_string()])
                .stderr(Stdio::null())
                .status();
        }
        let deadline = Instant::now() + Duration::from_secs(5);
        for c in ch.iter_mut().flatten() {
            while matches!(c.try_wait(), Ok(None)) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
        ch.clear();
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Run the single-node mode: `actors` actor processes and training, with the router
/// in-process (`opts.connect` empty) or the router at `opts.connect`.
pub fn run_local(opts: ServeOptions, actors: u32) -> Result<ServeOutcome, ClusterError> {
    if !opts.connect.is_empty() {
        let endpoint = opts.connect[0].clone();
        return run_local_with(opts, actors, endpoint);
    }
    run_local_on(opts, actors, free_port()?)
}

/// [`run_local`] with the router in-process on 127.0.0.1:`port`.
pub fn run_local_on(
    mut opts: ServeOptions,
    actors: u32,
    port: u16,
) -> Result<ServeOutcome, ClusterError> {
    let endpoint = format!("tcp/127.0.0.1:{port}");
    opts.listen = vec![endpoint.clone()];
    opts.connect.clear();
    run_local_with(opts, actors, endpoint)
}

fn run_local_with(
    mut opts: ServeOptions,
    actors: u32,
    endpoint: String,
) -> Result<ServeOutcome, ClusterError> {
    if actors == 0 {
        return Err(ClusterError::Options("need at least one actor".into()));
    }
    opts.envs_per_actor = (opts.cfg.num_envs / actors as usize).max(1);
    let threads = (opts.cfg.threads / actors as usize).max(1);
    opts.threads_per_actor = threads;
    let out = opts.cfg.out_dir();
    std::fs::create_dir_all(&out)?;
    let cmd = locate_actor();
    tracing::info!(%endpoint, actors, program = %cmd.program.display(), "single-node mode");
    let link = ActorLink {
        endpoint,
        zenoh_config: opts.zenoh_config.clone(),
        tls: opts.tls_layout.clone(),
    };
    let mut sup = Supervisor::start(cmd, link, opts.run_id.clone(), actors, threads, out);
    let r = serve(opts);
    sup.shutdown();
    r
}

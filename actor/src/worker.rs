//! The actor process: a zenoh client that steps its VecEnv with the learner's latest policy
//! and streams [`TrajectoryChunk`]s while it holds credits.
//!
//! Protocol (keys from [`RunKeys`]):
//! 1. open a client session (`connect/timeout_ms = -1`: retries forever; after a loss of the
//!    router zenoh reconnects by itself and re-declares everything below);
//! 2. declare the liveliness token `alive/actor/<id>/<incarnation>` (incarnation random per
//!    process start, [`new_incarnation`]);
//! 3. `get` the run spec (`spec`) until the learner answers, build the environments from it;
//! 4. subscribe to `policy/v/*` and `credit/<id>`; `get` `policy/latest` until one arrives;
//! 5. loop: wait for a credit → adopt the newest policy (only here, between chunks) →
//!    collect T steps → encode → put on `traj/<id>`.
//!
//! Choices:
//! - **No credit, no stepping.** The actor pauses while it holds no credit (learner slow,
//!   dead or unreachable) instead of stepping ahead: data collected without a credit would be
//!   stale by the time it could be sent. A credit is taken *before* collecting, so a chunk is
//!   always collected with the newest policy known at that point. With the synchronous
//!   schedule (`spec.sync`) the actor also waits, credit in hand, until it holds the
//!   version the credit's header names.
//! - **Policies**: accepted when newer than the current one from the same learner incarnation,
//!   or from a learner incarnation never seen before (a restarted learner is the authority; its
//!   versions are monotonic when it resumed). Policies of an older incarnation are ignored.
//!   The learner stamps its current version on every credit's header; an actor that sees a
//!   newer version there than it holds (it missed a `policy/v` put, e.g. during a router
//!   restart) re-fetches `policy/latest`.
//! - The exploration std comes with the policy message ([`Policy::action_std`]).
//! - Signed policies are verified when trusted keys are given ([`crate::worker::WorkerArgs`]);
//!   a policy failing verification is dropped and counted.

use crate::rollout::{collect, Chunk, GaussianPolicy};
use crate::spec::ActorSpec;
use crate::vec_env::VecEnv;
use crate::wire::chunk_to_wire;
use broker::msg::{
    new_incarnation, Codec, Credit, Header, Limits, Outbox, Policy, RejectCounters, RunSpec,
    TrajectoryChunk,
};
use broker::session::{self, CreditGate, TlsFiles};
use broker::{signing, RunKeys};
use deploy::action::NUM_ACTIONS;
use deploy::policy::PolicyFile;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use thiserror::Error;
use zenoh::Wait;

/// Actor failures (all of them fatal for the process; the supervisor restarts it).
#[derive(Debug, Error)]
pub enum WorkerError {
    /// zenoh / session.
    #[error(transparent)]
    Session(#[from] session::SessionError),
    /// zenoh call.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// Key.
    #[error(transparent)]
    Key(#[from] broker::KeyError),
    /// The spec.
    #[error(transparent)]
    Spec(#[from] crate::spec::SpecError),
    /// Environments.
    #[error(transparent)]
    Env(#[from] crate::vec_env::VecEnvError),
    /// Policy file.
    #[error(transparent)]
    Policy(#[from] deploy::policy::PolicyError),
    /// Encoding our own chunk failed (a bug or a NaN from the simulator).
    #[error(transparent)]
    Encode(#[from] broker::EncodeError),
    /// I/O.
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
    /// Stopped before the actor was set up.
    #[error("stopped")]
    Stopped,
}

fn zerr(e: zenoh::Error) -> WorkerError {
    WorkerError::Zenoh(e.to_string())
}

/// How to run one actor.
#[derive(Debug, Clone)]
pub struct WorkerArgs {
    /// Router endpoints (empty: the zenoh config file's).
    pub connect: Vec<String>,
    /// zenoh JSON5 client config file the session starts from.
    pub zenoh_config: Option<std::path::PathBuf>,
    /// Run id.
    pub run: String,
    /// Actor id.
    pub id: u32,
    /// Environments (default: the spec's `envs_per_actor`).
    pub envs: Option<usize>,
    /// Threads (default: the spec's `threads_per_actor`).
    pub threads: Option<usize>,
    /// Environment seed (default: from the spec's seed, the id and the incarnation).
    pub seed: Option<u64>,
    /// zenoh link lease (ms).
    pub lease_ms: u64,
    /// TLS client identity.
    pub tls: Option<TlsFiles>,
    /// Trusted policy-signing public keys (empty: accept unsigned policies).
    pub trusted_keys: Vec<[u8; 32]>,
    /// Stop after sending this many chunks (benchmarks); None: run until stopped.
    pub max_chunks: Option<u64>,
}

/// What an actor did (logged at exit; the time split feeds `bench-cluster`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct WorkerStats {
    /// Incarnation.
    pub incarnation: u64,
    /// Chunks sent.
    pub chunks_sent: u64,
    /// Samples sent.
    pub samples_sent: u64,
    /// Policies adopted.
    pub policies_adopted: u64,
    /// Policy messages rejected (decode, signature, file).
    pub policies_rejected: u64,
    /// Seconds stepping environments (collect).
    pub step_s: f64,
    /// Seconds converting, encoding and putting chunks (zenoh + serialization).
    pub comm_s: f64,
    /// Seconds loading policies.
    pub policy_load_s: f64,
    /// Seconds waiting for credits.
    pub wait_s: f64,
    /// Versions adopted, in order.
    pub policy_versions: Vec<u64>,
}

#[derive(Default)]
struct Inbox {
    gate: CreditGate,
    learner_version: u64,
    newest: Option<(Header, Policy)>,
    seen_learners: Vec<u64>,
    current_learner: u64,
    current_version: Option<u64>,
    rejected_policies: u64,
}

impl Inbox {
    /// Policy acceptance rule (see the module doc).
    fn offer(&mut self, h: Header, p: Policy) {
        let newer = match &self.newest {
            Some((nh, _)) => {
                (nh.incarnation == h.incarnation && h.policy_version > nh.policy_version)
                    || (nh.incarnation != h.incarnation
                        && !self.seen_learners.contains(&h.incarnation))
            }
            None => match self.current_version {
                Some(v) => {
                    (self.current_learner == h.incarnation && h.policy_version > v)
                        || (self.current_learner != h.incarnation
                            && !self.seen_learners.contains(&h.incarnation))
                }
                None => true,
            },
        };
        if newer {
            self.newest = Some((h, p));
        }
    }
}

struct Shared {
    inbox: Mutex<Inbox>,
    cv: Condvar,
}

fn lock(s: &Shared) -> std::sync::MutexGuard<'_, Inbox> {
    s.inbox.lock().unwrap_or_else(|e| e.into_inner())
}

/// Mix for seeds.
fn mix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn handle_policy(
    bytes: &[u8],
    codec: &Codec,
    counters: &RejectCounters,
    trusted: &[[u8; 32]],
    shared: &Shared,
) {
    let Ok((h, p)) = codec.decode_as_counted::<Policy>(bytes, counters) else {
        lock(shared).rejected_policies += 1;
        return;
    };
    if !trusted.is_empty() {
        if let Err(e) = signing::verify(&p, trusted) {
            tracing::warn!(error = %e, version = h.policy_version, "policy refused");
            lock(shared).rejected_policies += 1;
            return;
        }
    }
    if p.action_std.len() != NUM_ACTIONS {
        tracing::warn!(
            len = p.action_std.len(),
            "policy without a 12-dim std refused"
        );
        lock(shared).rejected_policies += 1;
        return;
    }
    let mut g = lock(shared);
    g.offer(h, p);
    drop(g);
    shared.cv.notify_all();
}

fn fetch_policy(
    session: &zenoh::Session,
    keys: &RunKeys,
    codec: &Codec,
    counters: &RejectCounters,
    trusted: &[[u8; 32]],
    shared: &Shared,
) {
    match session
        .get(keys.policy_latest())
        .timeout(Duration::from_secs(2))
        .wait()
    {
        Ok(replies) => {
            while let Ok(reply) = replies.recv() {
                if let Ok(sample) = reply.result() {
                    handle_policy(
                        &sample.payload().to_bytes(),
                        codec,
                        counters,
                        trusted,
                        shared,
                    );
                }
            }
        }
        Err(e) => tracing::debug!(error = %e, "policy/latest query failed"),
    }
}

fn fetch_spec(
    session: &zenoh::Session,
    keys: &RunKeys,
    codec: &Codec,
    counters: &RejectCounters,
    stop: &AtomicBool,
) -> Result<ActorSpec, WorkerError> {
    let mut warned = Instant::now();
    loop {
        if stop.load(Ordering::Relaxed) {
            return Err(WorkerError::Stopped);
        }
        if let Ok(replies) = session
            .get(keys.spec())
            .timeout(Duration::from_secs(2))
            .wait()
        {
            while let Ok(reply) = replies.recv() {
                let Ok(sample) = reply.result() else { continue };
                match codec.decode_as_counted::<RunSpec>(&sample.payload().to_bytes(), counters) {
                    Ok((_, spec)) => match ActorSpec::from_json(&spec.text) {
                        Ok(s) => return Ok(s),
                        Err(e) => tracing::warn!(error = %e, "bad run spec"),
                    },
                    Err(e) => tracing::warn!(error = %e, "run spec rejected"),
                }
            }
        }
        if warned.elapsed() > Duration::from_secs(10) {
            tracing::info!("waiting for the learner's run spec");
            warned = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Run one actor until `stop` is set (or `max_chunks` were sent).
pub fn run(args: &WorkerArgs, stop: Arc<AtomicBool>) -> Result<WorkerStats, WorkerError> {
    let incarnation = new_incarnation();
    let keys = RunKeys::new(&args.run)?;
    let codec = Codec::new(&args.run, Limits::default());
    let counters = Arc::new(RejectCounters::new());
    let mut stats = WorkerStats {
        incarnation,
        ..Default::default()
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let cfg = session::client_config_from(
        args.zenoh_config.as_deref(),
        &args.connect,
        Some(args.lease_ms),
        args.tls.as_ref(),
    )?;
    tracing::info!(id = args.id, incarnation = format!("{incarnation:016x}"), connect = ?args.connect, "actor connecting");
    let session = zenoh::open(cfg).wait().map_err(zerr)?;
    let _token = rt.block_on(session::declare_alive(
        &session,
        keys.alive_actor(args.id, incarnation),
    ))?;
    let shared = Arc::new(Shared {
        inbox: Mutex::new(Inbox::default()),
        cv: Condvar::new(),
    });
    let trusted = Arc::new(args.trusted_keys.clone());
    let _policy_sub = {
        let (shared, codec, counters, trusted) = (
            shared.clone(),
            codec.clone(),
            counters.clone(),
            trusted.clone(),
        );
        session
            .declare_subscriber(keys.policy_versions())
            .callback(move |s| {
                handle_policy(
                    &s.payload().to_bytes(),
                    &codec,
                    &counters,
                    &trusted,
                    &shared,
                )
            })
            .wait()
            .map_err(zerr)?
    };
    let _credit_sub = {
        let (shared, codec, counters, id) =
            (shared.clone(), codec.clone(), counters.clone(), args.id);
        session
            .declare_subscriber(keys.credit(args.id))
            .callback(move |s| {
                if let Ok((h, c)) =
                    codec.decode_as_counted::<Credit>(&s.payload().to_bytes(), &counters)
                {
                    if c.actor_id == id {
                        let mut g = lock(&shared);
                        let before = g.gate.learner_incarnation();
                        g.gate.on_credit(&c);
                        if before != c.learner_incarnation {
                            tracing::info!(
                                learner = format!("{:016x}", c.learner_incarnation),
                                "credits from a new learner incarnation"
                            );
                        }
                        g.learner_version = h.policy_version;
                        drop(g);
                        shared.cv.notify_all();
                    }
                }
            })
            .wait()
            .map_err(zerr)?
    };
    let publisher = rt.block_on(session::trajectory_publisher(&session, keys.traj(args.id)))?;

    let spec = fetch_spec(&session, &keys, &codec, &counters, &stop)?;
    let envs = args.envs.unwrap_or(spec.envs_per_actor);
    let threads = args
        .threads
        .unwrap_or(spec.threads_per_actor)
        .min(envs)
        .max(1);
    let seed = args
        .seed
        .unwrap_or_else(|| mix(spec.seed ^ mix(u64::from(args.id)) ^ mix(incarnation)));
    let urdf: PathBuf =
        std::env::temp_dir().join(format!("cpgrl-actor-{}-{incarnation:016x}.urdf", args.id));
    std::fs::write(&urdf, &spec.urdf_text)?;
    let mut env_cfg = spec.env.clone();
    env_cfg.urdf = urdf.clone();
    let venv = VecEnv::from_config(env_cfg, envs, threads, seed);
    let _ = std::fs::remove_file(&urdf);
    let mut venv = venv?;
    if spec.stagger_episodes {
        venv.stagger_episodes();
    }
    tracing::info!(
        envs,
        threads,
        steps = spec.num_steps,
        "actor environments ready"
    );

    let mut samplers: Vec<GaussianPolicy> = Vec::new();
    let mut std = [1.0f32; NUM_ACTIONS];
    let mut version = 0u64;
    let mut chunk = Chunk::default();
    let mut wire = TrajectoryChunk::default();
    let mut outbox = Outbox::new(codec.clone(), args.id, incarnation);
    let mut last_fetch = Instant::now() - Duration::from_secs(10);
    while !stop.load(Ordering::Relaxed) {
        if args.max_chunks.is_some_and(|m| stats.chunks_sent >= m) {
            break;
        }
        // 1. a credit (pause while there is none)
        let t0 = Instant::now();
        let mut g = lock(&shared);
        loop {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            let need_policy = samplers.is_empty() && g.newest.is_none();
            let behind = !samplers.is_empty() && g.learner_version > version && g.newest.is_none();
            if (need_policy || behind) && last_fetch.elapsed() > Duration::from_millis(500) {
                drop(g);
                last_fetch = Instant::now();
                fetch_policy(&session, &keys, &codec, &counters, &trusted, &shared);
                g = lock(&shared);
                continue;
            }
            // The policy this chunk would be collected with; with the synchronous schedule
            // it must be at least the version the credits name (same learner incarnation).
            let ready = match &g.newest {
                Some((h, _)) => Some((h.incarnation, h.policy_version)),
                None if !samplers.is_empty() => Some((g.current_learner, version)),
                None => None,
            };
            let fresh = ready.is_some_and(|(inc, v)| {
                !spec.sync || inc != g.gate.learner_incarnation() || v >= g.learner_version
            });
            if fresh && g.gate.try_take() {
                break;
            }
            g = shared
                .cv
                .wait_timeout(g, Duration::from_millis(100))
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
        // 2. the newest policy, between chunks only
        let newest = g.newest.take();
        drop(g);
        stats.wait_s += t0.elapsed().as_secs_f64();
        if let Some((h, p)) = newest {
            let t = Instant::now();
            let fits = |file: &PolicyFile| -> Result<(), String> {
                match file.meta.obs_layout() {
                    Ok(l) if &l == venv.batches()[0].layout() => Ok(()),
                    Ok(l) => Err(format!(
                        "its observation layout ({} values) is not these environments' policy \
                         layout ({} values)",
                        l.dim(),
                        venv.policy_obs_dim()
                    )),
                    Err(e) => Err(e.to_string()),
                }
            };
            match PolicyFile::from_bytes(&p.file)
                .map_err(|e| e.to_string())
                .and_then(|f| fits(&f).map(|()| f))
            {
                Ok(file) => {
                    std.copy_from_slice(&p.action_std);
                    samplers = GaussianPolicy::per_thread(
                        &file,
                        std,
                        seed ^ mix(h.policy_version),
                        threads,
                    )?;
                    version = h.policy_version;
                    let mut g = lock(&shared);
                    g.current_version = Some(version);
                    if g.current_learner != h.incarnation {
                        g.current_learner = h.incarnation;
                        g.seen_learners.push(h.incarnation);
                    }
                    drop(g);
                    stats.policies_adopted += 1;
                    stats.policy_versions.push(version);
                    tracing::info!(version, "policy adopted");
                }
                Err(e) => {
                    tracing::warn!(error = %e, "policy file refused");
                    stats.policies_rejected += 1;
                }
            }
            stats.policy_load_s += t.elapsed().as_secs_f64();
            if samplers.is_empty() {
                continue;
            }
        }
        // 3. collect
        let t1 = Instant::now();
        collect(
            &mut venv,
            &mut samplers,
            spec.num_steps,
            version,
            &std,
            &mut chunk,
        );
        let t2 = Instant::now();
        stats.step_s += (t2 - t1).as_secs_f64();
        // 4. convert, encode, put
        chunk_to_wire(&chunk, &mut wire);
        let bytes = outbox.encode_to_vec(version, &wire)?;
        if let Err(e) = publisher.put(bytes).wait() {
            tracing::warn!(error = %e, "trajectory put failed");
        }
        stats.comm_s += t2.elapsed().as_secs_f64();
        stats.chunks_sent += 1;
        stats.samples_sent += chunk.len() as u64;
    }
    stats.policies_rejected += lock(&shared).rejected_policies;
    tracing::info!(?stats.chunks_sent, stats.step_s, stats.comm_s, stats.wait_s, "actor stopping");
    drop(publisher);
    let _ = session.close().wait();
    Ok(stats)
}

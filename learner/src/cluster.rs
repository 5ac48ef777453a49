//! The distributed learner (`learner serve`): the same PPO iteration as [`crate::runner`],
//! with the rollouts coming from actor processes over zenoh.
//!
//! What it publishes (keys from [`RunKeys`]):
//! - `spec` (put once + queryable): the [`ActorSpec`] as JSON — env config, URDF text, T, seeds;
//! - `policy/v/<v>` on every version and the `policy/latest` queryable (late joiners), the
//!   message carrying the exploration std and, with a signing key, an Ed25519 signature;
//! - `policy/final` once at the end; `credit/<id>` for each live actor; `metrics` (Drop).
//!
//! **Credits** (cumulative, per actor incarnation, [`broker::msg::Credit`]): an actor may
//! have at most `credit_window` chunks collected-but-not-processed (in flight + waiting in the
//! learner's buffer): `grant = processed + reclaimed + window`, where processed counts the
//! chunks that left the buffer (consumed or dropped). A slow learner therefore pauses its
//! actors instead of buffering without bound or holding zenoh in Block. Grants are re-sent
//! every second (idempotent), so lost credits and router restarts heal; chunks lost in flight
//! (router restart) are reclaimed after `credit_timeout` without arrivals. Credit headers carry
//! the learner's current policy version, so an actor that missed a policy re-fetches it.
//!
//! **Accounting** (every trajectory sample that reaches the subscriber lands in exactly one
//! bucket): `received = consumed + dropped_stale + rejected + discarded_dead + pending`.
//! - rejected: undecodable ([`RejectCounters`] reason), key/sender mismatch, duplicate or
//!   reordered sequence number, wrong shape for this run, or a policy version the learner
//!   never published;
//! - discarded_dead: from an incarnation that is not (or no longer) live — a dead actor's
//!   buffered chunks are discarded when its liveliness token goes away, and a restarted actor
//!   (new incarnation) supersedes the old one;
//! - dropped_stale: older than `max_policy_lag` versions when it arrives or when a batch is
//!   assembled;
//! - consumed: used in a PPO batch. A batch is the smallest run of whole chunks (arrival
//!   order) with at least `num_envs` environments × T steps; chunks are never split.
//!
//! Behaviour policy: PPO needs the behaviour means for its KL; the wire carries only
//! log-probs, so the learner keeps the last `max_policy_lag + 1` policies it published and
//! recomputes μ with the deploy crate's inference — the exact function the actor ran.
//!
//! Versions stay monotonic across restarts: every published version is recorded
//! (`published_version`, atomic), and `--resume` continues from
//! `max(checkpoint version, last published + 1)`.

use crate::checkpoint;
use crate::metrics::{IterationMetrics, MetricsLog};
use crate::ppo::{Ppo, PpoError};
use crate::runner::{policy_meta, RunnerError, TrainConfig};
use crate::storage::{RolloutStorage, Transition};
use actor::reward::MAX_TERMS;
use actor::spec::ActorSpec;
use actor::wire::{term_sum_names, wire_to_chunk};
use broker::msg::{
    new_incarnation, Codec, Credit, Limits, Outbox, Policy, RejectCounters, RejectSnapshot,
    RunSpec, SeqFilter, SpecEncoding, TrajectoryChunk,
};
use broker::session::{self, TlsFiles};
use broker::signing::{PolicySigner, UNSIGNED};
use broker::RunKeys;
use candle_core::Device;
use deploy::action::NUM_ACTIONS;
use deploy::policy::{write_atomic_bytes, Mlp, PolicyFile, PolicyMeta};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use thiserror::Error;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;
use zenoh::Wait;

/// `(version, instant just before its put)` of every published policy.
pub type PublishLog = Arc<Mutex<Vec<(u64, Instant)>>>;

/// Distributed-learner errors.
#[derive(Debug, Error)]
pub enum ClusterError {
    /// From the shared runner pieces.
    #[error(transparent)]
    Runner(#[from] RunnerError),
    /// PPO.
    #[error(transparent)]
    Ppo(#[from] PpoError),
    /// Session.
    #[error(transparent)]
    Session(#[from] session::SessionError),
    /// zenoh call.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// Key.
    #[error(transparent)]
    Key(#[from] broker::KeyError),
    /// Encoding our own message.
    #[error(transparent)]
    Encode(#[from] broker::EncodeError),
    /// Spec.
    #[error(transparent)]
    Spec(#[from] actor::spec::SpecError),
    /// Signing key.
    #[error(transparent)]
    Signing(#[from] broker::signing::SigningError),
    /// Policy file.
    #[error(transparent)]
    Policy(#[from] deploy::policy::PolicyError),
    /// Checkpoint.
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    /// Metrics.
    #[error(transparent)]
    Metrics(#[from] crate::metrics::MetricsError),
    /// Storage.
    #[error(transparent)]
    Storage(#[from] crate::storage::StorageError),
    /// I/O.
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
    /// Options.
    #[error("options: {0}")]
    Options(String),
    /// The evaluation during training.
    #[error(transparent)]
    Selection(#[from] crate::selection::SelectionError),
}

fn zerr(e: zenoh::Error) -> ClusterError {
    ClusterError::Zenoh(e.to_string())
}

/// How to serve one run.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// The training config (PPO, env, `num_envs` = batch width, T, iterations, …).
    pub cfg: TrainConfig,
    /// Run id (key namespace).
    pub run_id: String,
    /// Host the router in-process, listening here (router mode) …
    pub listen: Vec<String>,
    /// … or connect to a router as a client.
    pub connect: Vec<String>,
    /// Resume from `out_dir/checkpoint.safetensors`.
    pub resume: bool,
    /// Chunks older than this many versions are dropped.
    pub max_policy_lag: u64,
    /// Chunks an actor may have outstanding.
    pub credit_window: u64,
    /// Reclaim an actor's outstanding credits after this long without a chunk from it.
    pub credit_timeout: Duration,
    /// zenoh link lease (ms).
    pub lease_ms: u64,
    /// Spec default for actors.
    pub envs_per_actor: usize,
    /// Spec default for actors.
    pub threads_per_actor: usize,
    /// Ed25519 signing key file (64 hex digits).
    pub signing_key: Option<PathBuf>,
    /// TLS identity (listener in router mode, client otherwise).
    pub tls: Option<TlsFiles>,
    /// Progress bar.
    pub progress: bool,
    /// Set to stop after the current iteration (checkpoint, final policy).
    pub stop: Arc<AtomicBool>,
    /// When set, `(version, instant just before the put)` of every published policy
    /// (`bench-cluster` measures the broadcast latency with it).
    pub publish_times: Option<PublishLog>,
}

impl ServeOptions {
    /// Defaults for a config: listen on 127.0.0.1:7447, lag 4, window 2, lease 3 s,
    /// 2 actors' worth of envs.
    pub fn new(cfg: TrainConfig) -> Self {
        let envs_per_actor = (cfg.num_envs / 2).max(1);
        Self {
            run_id: cfg.name.clone(),
            cfg,
            listen: vec!["tcp/127.0.0.1:7447".into()],
            connect: vec![],
            resume: false,
            max_policy_lag: 4,
            credit_window: 2,
            credit_timeout: Duration::from_secs(20),
            lease_ms: session::DEFAULT_LEASE_MS,
            envs_per_actor,
            threads_per_actor: 1,
            signing_key: None,
            tls: None,
            progress: false,
            stop: Arc::new(AtomicBool::new(false)),
            publish_times: None,
        }
    }
}

/// Trajectory accounting (see the module doc for the identity).
#[derive(Debug, Clone, Default, Serialize, PartialEq, Eq)]
pub struct Counters {
    /// Samples that reached the trajectory subscriber.
    pub received: u64,
    /// Used in a batch.
    pub consumed: u64,
    /// Older than `max_policy_lag`.
    pub dropped_stale: u64,
    /// Malformed or unusable.
    pub rejected: u64,
    /// From a dead / unknown / superseded incarnation.
    pub discarded_dead: u64,
    /// Waiting in the buffer.
    pub pending: u64,
    /// Credits given back after `credit_timeout` (chunks presumed lost in flight).
    pub credits_reclaimed: u64,
    /// Largest policy lag of a consumed chunk.
    pub max_consumed_lag: u64,
    /// Σ lag of consumed chunks (mean = / consumed).
    pub sum_consumed_lag: u64,
}

impl Counters {
    /// Whether the accounting identity holds.
    pub fn balanced(&self) -> bool {
        self.received
            == self.consumed
                + self.dropped_stale
                + self.rejected
                + self.discarded_dead
                + self.pending
    }
}

/// A live actor incarnation (state kept after it dies, so a revived session of the same
/// incarnation continues its cumulative grant).
#[derive(Debug, Clone)]
struct Member {
    arrived: u64,
    in_pending: u64,
    reclaimed: u64,
    sent_grant: u64,
    last_sent: Option<Instant>,
    last_arrival: Instant,
}

impl Member {
    fn new() -> Self {
        Self {
            arrived: 0,
            in_pending: 0,
            reclaimed: 0,
            sent_grant: 0,
            last_sent: None,
            last_arrival: Instant::now(),
        }
    }
    fn grant(&self, window: u64) -> u64 {
        self.arrived - self.in_pending + self.reclaimed + window
    }
}

struct Pending {
    actor: u32,
    incarnation: u64,
    version: u64,
    chunk: TrajectoryChunk,
}

struct State {
    live: HashMap<u32, u64>,
    members: HashMap<(u32, u64), Member>,
    pending: VecDeque<Pending>,
    counters: Counters,
    seq: SeqFilter,
    version: u64,
    oldest_known_version: u64,
}

struct Shared {
    state: Mutex<State>,
    cv: Condvar,
    rejects: RejectCounters,
}

fn lock(s: &Shared) -> MutexGuard<'_, State> {
    s.state.lock().unwrap_or_else(|e| e.into_inner())
}

/// The dimensions a chunk must have in this run.
#[derive(Debug, Clone, Copy)]
struct Expect {
    steps: u32,
    obs_dim: u32,
    max_envs: u32,
    max_lag: u64,
}

impl State {
    fn member_mut(&mut self, id: u32, inc: u64) -> Option<&mut Member> {
        self.members.get_mut(&(id, inc))
    }

    fn discard_pending_of(&mut self, id: u32, inc: u64) {
        let before = self.pending.len();
        self.pending
            .retain(|p| !(p.actor == id && p.incarnation == inc));
        let n = (before - self.pending.len()) as u64;
        self.counters.discarded_dead += n;
        self.counters.pending -= n;
        if let Some(m) = self.member_mut(id, inc) {
            m.in_pending -= n;
        }
    }

    /// Drop buffered chunks that became too old.
    fn purge_stale(&mut self, max_lag: u64) {
        let v = self.version;
        let mut dropped: Vec<(u32, u64)> = Vec::new();
        self.pending.retain(|p| {
            let keep = v.saturating_sub(p.version) <= max_lag;
            if !keep {
                dropped.push((p.actor, p.incarnation));
            }
            keep
        });
        for (id, inc) in dropped {
            self.counters.dropped_stale += 1;
            self.counters.pending -= 1;
            if let Some(m) = self.member_mut(id, inc) {
                m.in_pending -= 1;
            }
        }
    }
}

fn on_trajectory(
    shared: &Shared,
    keys: &RunKeys,
    codec: &Codec,
    exp: Expect,
    sample: &zenoh::sample::Sample,
) {
    let bytes = sample.payload().to_bytes();
    let key_id = keys.parse_traj(sample.key_expr().as_str());
    let decoded = codec.decode_as_counted::<TrajectoryChunk>(&bytes, &shared.rejects);
    let mut st = lock(shared);
    st.counters.received += 1;
    let (h, chunk) = match (key_id, decoded) {
        (Some(id), Ok((h, c))) if h.sender == id => (h, c),
        (_, Ok(_)) | (None, Err(_)) => {
            st.counters.rejected += 1;
            return;
        }
        (Some(_), Err(_)) => {
            st.counters.rejected += 1;
            return;
        }
    };
    if let Err(e) = st.seq.check(&h) {
        shared.rejects.record(&e);
        st.counters.rejected += 1;
        return;
    }
    let (id, inc) = (h.sender, h.incarnation);
    if st.live.get(&id) != Some(&inc) {
        st.counters.discarded_dead += 1;
        return;
    }
    let version = st.version;
    let oldest = st.oldest_known_version;
    let Some(m) = st.member_mut(id, inc) else {
        // Live members always have state; treat the impossible case as unknown.
        st.counters.discarded_dead += 1;
        return;
    };
    m.arrived += 1;
    m.last_arrival = Instant::now();
    let shape_ok = chunk.n_steps == exp.steps
        && chunk.obs_dim == exp.obs_dim
        && chunk.act_dim as usize == NUM_ACTIONS
        && chunk.n_envs <= exp.max_envs;
    if !shape_ok || h.policy_version > version || h.policy_version < oldest {
        // Wrong shape, or a version this learner incarnation cannot reproduce μ for.
        if shape_ok && h.policy_version < oldest {
            st.counters.dropped_stale += 1;
        } else {
            tracing::debug!(id, version = h.policy_version, "unusable chunk");
            st.counters.rejected += 1;
        }
        return;
    }
    if version - h.policy_version > exp.max_lag {
        st.counters.dropped_stale += 1;
        return;
    }
    m.in_pending += 1;
    st.counters.pending += 1;
    st.pending.push_back(Pending {
        actor: id,
        incarnation: inc,
        version: h.policy_version,
        chunk,
    });
    drop(st);
    shared.cv.notify_all();
}

fn on_liveliness(shared: &Shared, keys: &RunKeys, sample: &zenoh::sample::Sample) {
    let Some((id, inc)) = keys.parse_alive_actor(sample.key_expr().as_str()) else {
        return;
    };
    let mut st = lock(shared);
    match sample.kind() {
        SampleKind::Put => {
            if let Some(old) = st.live.insert(id, inc) {
                if old != inc {
                    tracing::info!(
                        id,
                        old = format!("{old:016x}"),
                        new = format!("{inc:016x}"),
                        "actor restarted: new incarnation supersedes the old"
                    );
                    st.discard_pending_of(id, old);
                    st.seq.forget(id, old);
                }
            }
            st.members.entry((id, inc)).or_insert_with(Member::new);
            tracing::info!(id, incarnation = format!("{inc:016x}"), "actor alive");
        }
        SampleKind::Delete => {
            if st.live.get(&id) == Some(&inc) {
                st.live.remove(&id);
            }
            st.discard_pending_of(id, inc);
            tracing::info!(id, incarnation = format!("{inc:016x}"), "actor gone");
        }
    }
    // Keep the state of at most 64 dead incarnations.
    if st.members.len() > 64 + st.live.len() {
        let live: Vec<(u32, u64)> = st.live.iter().map(|(a, b)| (*a, *b)).collect();
        let mut dead: Vec<((u32, u64), Instant)> = st
            .members
            .iter()
            .filter(|(k, _)| !live.contains(k))
            .map(|(k, m)| (*k, m.last_arrival))
            .collect();
        dead.sort_by_key(|(_, t)| *t);
        for (k, _) in dead.iter().take(dead.len().saturating_sub(64)) {
            st.members.remove(k);
        }
    }
    drop(st);
    shared.cv.notify_all();
}

/// Status file written (atomically) after every iteration: `out_dir/cluster_status.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Status {
    /// Learner incarnation.
    pub learner_incarnation: String,
    /// Updates done.
    pub iteration: u64,
    /// Current policy version.
    pub policy_version: u64,
    /// Live actors: id → incarnation (hex).
    pub live_actors: BTreeMap<u32, String>,
    /// Trajectory accounting.
    pub counters: Counters,
    /// Decode rejections by reason.
    pub rejects: RejectSnapshot,
    /// Done (final policy written).
    pub finished: bool,
}

/// Outcome of [`serve`].
#[derive(Debug, Clone)]
pub struct ServeOutcome {
    /// Final policy file.
    pub policy_path: PathBuf,
    /// Metrics of every iteration of this process.
    pub history: Vec<IterationMetrics>,
    /// Final status.
    pub status: Status,
    /// Seconds.
    pub wall_s: f64,
}

struct Broadcaster {
    session: zenoh::Session,
    keys: RunKeys,
    outbox: Outbox,
    latest: Arc<Mutex<Option<Vec<u8>>>>,
    signer: Option<PolicySigner>,
    meta: PolicyMeta,
    ring: VecDeque<(u64, Mlp, [f32; NUM_ACTIONS])>,
    ring_len: usize,
    out: PathBuf,
    publish_times: Option<PublishLog>,
}

fn std12(ppo: &Ppo) -> Result<[f32; NUM_ACTIONS], ClusterError> {
    let v = ppo.model.std_vec().map_err(PpoError::from)?;
    let mut s = [0.0f32; NUM_ACTIONS];
    for (d, x) in s.iter_mut().zip(v) {
        *d = if x.is_finite() { x.max(1e-6) } else { 1e-6 };
    }
    Ok(s)
}

impl Broadcaster {
    /// Export, sign, publish `policy/v/<v>`, update `policy/latest`, remember it.
    /// The signature and signer key id of a policy file's bytes (`UNSIGNED` without a key).
    fn sign(&self, bytes: &[u8]) -> ([u8; 64], [u8; 32]) {
        match &self.signer {
            Some(s) => s.sign(bytes),
            None => UNSIGNED,
        }
    }

    fn publish(&mut self, ppo: &Ppo) -> Result<(PolicyFile, Policy), ClusterError> {
        let file = ppo.export_policy(self.meta.clone())?;
        let bytes = file.to_bytes()?;
        let std = std12(ppo)?;
        let (signature, signer_key_id) = self.sign(&bytes);
        let policy = Policy {
            signature,
            signer_key_id,
            action_std: std.to_vec(),
            file: bytes,
        };
        let v = ppo.policy_version;
        let enc = self.outbox.encode_to_vec(v, &policy)?;
        *self.latest.lock().unwrap_or_else(|e| e.into_inner()) = Some(enc.clone());
        if let Some(t) = &self.publish_times {
            t.lock()
                .unwrap_or_else(|e| e.into_inner())
                .push((v, Instant::now()));
        }
        // The policy traffic class of `broker::session::policy_publisher` (a put per version
        // key instead of one declared publisher, since the key changes every version).
        self.session
            .put(self.keys.policy_version(v), enc)
            .congestion_control(CongestionControl::Block)
            .priority(Priority::DataHigh)
            .wait()
            .map_err(zerr)?;
        self.ring.push_back((v, Mlp::new(&file)?, std));
        while self.ring.len() > self.ring_len {
            self.ring.pop_front();
        }
        write_atomic_bytes(
            &self.out.join("published_version"),
            v.to_string().as_bytes(),
        )?;
        tracing::debug!(version = v, "policy published");
        Ok((file, policy))
    }
}

/// Build the run spec actors receive.
pub fn actor_spec(opts: &ServeOptions) -> Result<ActorSpec, ClusterError> {
    let cfg = &opts.cfg;
    let urdf = actor::resolve_path(&cfg.env.urdf);
    let urdf_text = std::fs::read_to_string(&urdf)
        .map_err(|e| ClusterError::Options(format!("URDF {}: {e}", urdf.display())))?;
    let spec = ActorSpec {
        run_id: opts.run_id.clone(),
        num_steps: cfg.num_steps_per_env,
        envs_per_actor: opts.envs_per_actor,
        threads_per_actor: opts.threads_per_actor,
        seed: cfg.seed,
        max_policy_lag: opts.max_policy_lag,
        stagger_episodes: cfg.stagger_episodes,
        reward_terms: term_sum_names(cfg.env.reward.term_names()),
        env: cfg.env.clone(),
        urdf_text,
    };
    spec.validate()?;
    Ok(spec)
}

fn open_session(opts: &ServeOptions) -> Result<zenoh::Session, ClusterError> {
    let mut cfg = if !opts.connect.is_empty() {
        let mut c = session::client_config(&opts.connect)?;
        if let Some(tls) = &opts.tls {
            session::apply_tls_client(&mut c, tls)?;
        }
        c
    } else {
        let mut c = session::router_config(&opts.listen)?;
        if let Some(tls) = &opts.tls {
            session::apply_tls_listener(&mut c, tls, true)?;
        }
        c
    };
    session::set_lease(&mut cfg, opts.lease_ms)?;
    tracing::info!(listen = ?opts.listen, connect = ?opts.connect, "learner opening zenoh session");
    zenoh::open(cfg).wait().map_err(zerr)
}

/// Train one run with remote actors until `max_iterations`, `max_minutes` or `stop`.
pub fn serve(opts: ServeOptions) -> Result<ServeOutcome, ClusterError> {
    let cfg = opts.cfg.clone();
    cfg.validate()?;
    if opts.credit_window == 0 {
        return Err(ClusterError::Options("credit_window must be ≥ 1".into()));
    }
    if opts.listen.is_empty() == opts.connect.is_empty() {
        return Err(ClusterError::Options(
            "give exactly one of listen (host the router) or connect".into(),
        ));
    }
    let started = Instant::now();
    let out = cfg.out_dir();
    std::fs::create_dir_all(&out)?;
    let spec = actor_spec(&opts)?;
    let keys = RunKeys::new(&opts.run_id)?;
    let codec = Codec::new(&opts.run_id, Limits::default());
    let incarnation = new_incarnation();
    let signer = opts
        .signing_key
        .as_ref()
        .map(PolicySigner::from_file)
        .transpose()?;

    // PPO: fresh or resumed; the obs dim from a probe environment.
    let probe = actor::vec_env::VecEnv::from_config(cfg.env.clone(), 1, 1, cfg.seed)
        .map_err(RunnerError::from)?;
    let d = probe.obs_dim();
    let d_actor = probe.policy_obs_dim();
    let layout = probe.batches()[0].layout().clone();
    drop(probe);
    let meta = policy_meta(&cfg.env, &layout);
    let ckpt = out.join("checkpoint.safetensors");
    let mut ppo = if opts.resume && ckpt.exists() {
        let (mut p, _) = checkpoint::load(&ckpt, &Device::Cpu)?;
        if let Some(why) = crate::runner::resume_mismatch(&p, d, d_actor) {
            return Err(ClusterError::Options(why));
        }
        let published = std::fs::read_to_string(out.join("published_version"))
            .ok()
            .and_then(|s| s.trim().parse::<u64>().ok());
        let resumed_at = p.policy_version;
        if let Some(v) = published {
            p.policy_version = p.policy_version.max(v + 1);
        }
        tracing::info!(
            iteration = p.iteration,
            checkpoint_version = resumed_at,
            version = p.policy_version,
            "resumed"
        );
        p
    } else {
        if opts.resume {
            tracing::warn!(path = %ckpt.display(), "no checkpoint to resume from: starting fresh");
        }
        crate::runner::fresh_learner(&cfg, d, d_actor, &meta)?
    };

    let session = open_session(&opts)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let shared = Arc::new(Shared {
        state: Mutex::new(State {
            live: HashMap::new(),
            members: HashMap::new(),
            pending: VecDeque::new(),
            counters: Counters::default(),
            seq: SeqFilter::new(),
            version: ppo.policy_version,
            oldest_known_version: ppo.policy_version,
        }),
        cv: Condvar::new(),
        rejects: RejectCounters::new(),
    });
    let exp = Expect {
        steps: cfg.num_steps_per_env as u32,
        obs_dim: d as u32,
        max_envs: cfg.num_envs.max(opts.envs_per_actor) as u32 * 4,
        max_lag: opts.max_policy_lag,
    };

    // Spec: put + queryable.
    let spec_bytes = Outbox::new(codec.clone(), 0, incarnation).encode_to_vec(
        ppo.policy_version,
        &RunSpec {
            encoding: SpecEncoding::Json,
            text: spec.to_json()?,
        },
    )?;
    let _spec_q = {
        let (bytes, key) = (spec_bytes.clone(), keys.spec());
        session
            .declare_queryable(keys.spec())
            .callback(move |q| {
                if let Err(e) = q.reply(key.clone(), bytes.clone()).wait() {
                    tracing::debug!(error = %e, "spec reply failed");
                }
            })
            .wait()
            .map_err(zerr)?
    };
    session.put(keys.spec(), spec_bytes).wait().map_err(zerr)?;
    let latest: Arc<Mutex<Option<Vec<u8>>>> = Arc::new(Mutex::new(None));
    let _latest_q = {
        let (latest, key) = (latest.clone(), keys.policy_latest());
        session
            .declare_queryable(keys.policy_latest())
            .callback(move |q| {
                let bytes = latest.lock().unwrap_or_else(|e| e.into_inner()).clone();
                if let Some(b) = bytes {
                    if let Err(e) = q.reply(key.clone(), b).wait() {
                        tracing::debug!(error = %e, "policy/latest reply failed");
                    }
                }
            })
            .wait()
            .map_err(zerr)?
    };
    let _traj_sub = {
        let (shared, keys2, codec) = (shared.clone(), keys.clone(), codec.clone());
        session
            .declare_subscriber(keys.traj_all())
            .callback(move |s| on_trajectory(&shared, &keys2, &codec, exp, &s))
            .wait()
            .map_err(zerr)?
    };
    let alive_sub = {
        let (shared, keys2) = (shared.clone(), keys.clone());
        session
            .liveliness()
            .declare_subscriber(keys.alive_actors())
            .history(true)
            .callback(move |s| on_liveliness(&shared, &keys2, &s))
            .wait()
            .map_err(zerr)?
    };

    let mut bc = Broadcaster {
        session: session.clone(),
        keys: keys.clone(),
        outbox: Outbox::new(codec.clone(), 0, incarnation),
        latest,
        signer,
        meta,
        ring: VecDeque::new(),
        ring_len: opts.max_policy_lag as usize + 1,
        out: out.clone(),
        publish_times: opts.publish_times.clone(),
    };
    bc.publish(&ppo)?;

    // Credits: a thread that re-evaluates grants every 100 ms.
    let credit_stop = Arc::new(AtomicBool::new(false));
    let credit_thread = {
        let (shared, keys, codec, session) =
            (shared.clone(), keys.clone(), codec.clone(), session.clone());
        let (window, timeout, stop) =
            (opts.credit_window, opts.credit_timeout, credit_stop.clone());
        let publishers = HashMap::new();
        std::thread::Builder::new()
            .name("credits".into())
            .spawn(move || {
                credit_loop(
                    &shared,
                    &keys,
                    &codec,
                    &session,
                    &rt,
                    incarnation,
                    window,
                    timeout,
                    &stop,
                    publishers,
                )
            })?
    };

    let mut log = MetricsLog::open(&out, ppo.iteration)?;
    let mut sel =
        crate::selection::Selector::open(cfg.eval.clone(), cfg.env.clone(), &out, ppo.iteration)?;
    std::fs::write(
        out.join("config.toml"),
        toml::to_string(&cfg).unwrap_or_default(),
    )?;
    let mut counters_csv = std::io::BufWriter::new(std::fs::File::create(out.join("cluster.csv"))?);
    use std::io::Write as _;
    writeln!(
        counters_csv,
        "iteration,policy_version,live_actors,received,consumed,dropped_stale,rejected,discarded_dead,pending,max_consumed_lag,batch_chunks,batch_envs,wait_s,update_s"
    )?;
    let todo = cfg.max_iterations.saturating_sub(ppo.iteration);
    let bar = if opts.progress {
        indicatif::ProgressBar::new(todo)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} it  ETA {eta}  {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let metrics_pub = rt_block(&session, &keys)?;
    let status_from = |st: &State, ppo: &Ppo, finished: bool| -> Status {
        Status {
            learner_incarnation: format!("{incarnation:016x}"),
            iteration: ppo.iteration,
            policy_version: ppo.policy_version,
            live_actors: st
                .live
                .iter()
                .map(|(k, v)| (*k, format!("{v:016x}")))
                .collect(),
            counters: st.counters.clone(),
            rejects: shared.rejects.snapshot(),
            finished,
        }
    };
    let status_of =
        |ppo: &Ppo, finished: bool| -> Status { status_from(&lock(&shared), ppo, finished) };
    let write_status = |s: &Status| -> Result<(), ClusterError> {
        let json =
            serde_json::to_vec_pretty(s).map_err(|e| ClusterError::Options(e.to_string()))?;
        write_atomic_bytes(&out.join("cluster_status.json"), &json)?;
        Ok(())
    };
    write_status(&status_of(&ppo, false))?;

    let t_steps = cfg.num_steps_per_env;
    let mut last_wait_log = Instant::now();
    let mut last_status = Instant::now();
    let mut result: Result<(), ClusterError> = Ok(());
    'train: while ppo.iteration < cfg.max_iterations {
        if opts.stop.load(Ordering::Relaxed) {
            tracing::info!("stop requested");
            break;
        }
        if cfg.max_minutes > 0.0 && started.elapsed().as_secs_f64() > 60.0 * cfg.max_minutes {
            tracing::info!("time limit reached");
            break;
        }
        // 1. wait for a batch
        let t0 = Instant::now();
        let taken: Vec<Pending> = {
            let mut st = lock(&shared);
            loop {
                st.purge_stale(opts.max_policy_lag);
                let cols: usize = st.pending.iter().map(|p| p.chunk.n_envs as usize).sum();
                if cols >= cfg.num_envs {
                    let mut got = Vec::new();
                    let mut n = 0usize;
                    while n < cfg.num_envs {
                        let Some(p) = st.pending.pop_front() else {
                            break;
                        };
                        n += p.chunk.n_envs as usize;
                        st.counters.pending -= 1;
                        st.counters.consumed += 1;
                        let lag = st.version - p.version;
                        st.counters.max_consumed_lag = st.counters.max_consumed_lag.max(lag);
                        st.counters.sum_consumed_lag += lag;
                        if let Some(m) = st.member_mut(p.actor, p.incarnation) {
                            m.in_pending -= 1;
                        }
                        got.push(p);
                    }
                    break got;
                }
                if opts.stop.load(Ordering::Relaxed) {
                    break 'train;
                }
                // Keep the status file current while training waits (membership changes).
                if last_status.elapsed() > Duration::from_millis(500) {
                    let _ = write_status(&status_from(&st, &ppo, false));
                    last_status = Instant::now();
                }
                if last_wait_log.elapsed() > Duration::from_secs(10) {
                    tracing::info!(
                        live = st.live.len(),
                        pending_envs = cols,
                        need = cfg.num_envs,
                        "waiting for trajectories"
                    );
                    last_wait_log = Instant::now();
                }
                st = shared
                    .cv
                    .wait_timeout(st, Duration::from_millis(200))
                    .unwrap_or_else(|e| e.into_inner())
                    .0;
            }
        };
        shared.cv.notify_all();
        let wait_s = t0.elapsed().as_secs_f64();
        // 2. values, GAE, update
        let t1 = Instant::now();
        let m = match iteration(&mut ppo, &bc, &taken, t_steps, d, &cfg, started) {
            Ok(m) => m,
            Err(e) => {
                result = Err(e);
                break;
            }
        };
        let update_s = t1.elapsed().as_secs_f64();
        {
            let mut st = lock(&shared);
            st.version = ppo.policy_version;
            st.oldest_known_version = ppo
                .policy_version
                .saturating_sub(opts.max_policy_lag)
                .max(bc.ring.front().map_or(0, |r| r.0));
        }
        if let Err(e) = bc.publish(&ppo) {
            result = Err(e);
            break;
        }
        {
            let mut st = lock(&shared);
            st.oldest_known_version = bc.ring.front().map_or(0, |r| r.0);
        }
        shared.cv.notify_all();
        let mut m = m;
        m.collect_s = wait_s;
        let status = status_of(&ppo, false);
        let c = &status.counters;
        let batch_envs: u32 = taken.iter().map(|p| p.chunk.n_envs).sum();
        writeln!(
            counters_csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{:.4},{:.4}",
            ppo.iteration,
            ppo.policy_version,
            status.live_actors.len(),
            c.received,
            c.consumed,
            c.dropped_stale,
            c.rejected,
            c.discarded_dead,
            c.pending,
            c.max_consumed_lag,
            taken.len(),
            batch_envs,
            wait_s,
            update_s
        )?;
        counters_csv.flush()?;
        write_status(&status)?;
        if let Ok(json) = serde_json::to_string(&status) {
            let enc = Outbox::new(codec.clone(), 0, incarnation)
                .encode_to_vec(ppo.policy_version, &broker::msg::Metrics { json });
            if let Ok(b) = enc {
                let _ = metrics_pub.put(b).wait();
            }
        }
        bar.set_message(format!(
            "v{} ret {:.3}  actors {}  lag≤{}  {:.0} samples/s",
            ppo.policy_version,
            m.mean_return,
            status.live_actors.len(),
            c.max_consumed_lag,
            (t_steps as f64 * batch_envs as f64) / (wait_s + update_s).max(1e-9)
        ));
        log.push(m)?;
        bar.inc(1);
        if ppo.iteration % cfg.save_interval == 0 {
            save(&ppo, &cfg, &out, &bc)?;
        }
        // The deterministic evaluation ([`crate::selection`]); the actors keep
        // collecting meanwhile (their chunks wait in the inbox).
        if sel.due(ppo.iteration) {
            let policy = ppo.export_policy(bc.meta.clone())?;
            sel.evaluate(&policy, ppo.iteration, log.wall_s())?;
        }
    }
    bar.finish();
    credit_stop.store(true, Ordering::Relaxed);
    let _ = credit_thread.join();
    result?;
    save(&ppo, &cfg, &out, &bc)?;
    if sel.due_final(ppo.iteration) {
        let policy = ppo.export_policy(bc.meta.clone())?;
        sel.evaluate(&policy, ppo.iteration, log.wall_s())?;
    }
    // Final policy: file + `policy/final` (with `average_snapshots`, the weight average
    // of the last save points; the last version's own file is `policy_final`).
    let (file, mut policy) = bc.publish(&ppo)?;
    let policy_path = out.join("policy.safetensors");
    if let Some(avg) = crate::runner::write_final_policy(&cfg, &out, ppo.iteration, &file)? {
        policy.file = avg.to_bytes()?;
        (policy.signature, policy.signer_key_id) = bc.sign(&policy.file);
    }
    let enc = bc.outbox.encode_to_vec(ppo.policy_version, &policy)?;
    session
        .put(keys.policy_final(), enc)
        .congestion_control(CongestionControl::Block)
        .priority(Priority::DataHigh)
        .wait()
        .map_err(zerr)?;
    let png = log.finish()?;
    let status = status_of(&ppo, true);
    write_status(&status)?;
    tracing::info!(policy = %policy_path.display(), plot = %png.display(), counters = ?status.counters, "training done");
    drop(alive_sub);
    let _ = session.close().wait();
    Ok(ServeOutcome {
        policy_path,
        history: log.history.clone(),
        status,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

fn rt_block(
    session: &zenoh::Session,
    keys: &RunKeys,
) -> Result<zenoh::pubsub::Publisher<'static>, ClusterError> {
    session
        .declare_publisher(keys.metrics())
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::DataLow)
        .wait()
        .map_err(zerr)
}

fn save(ppo: &Ppo, cfg: &TrainConfig, out: &Path, bc: &Broadcaster) -> Result<(), ClusterError> {
    checkpoint::save(
        out.join("checkpoint.safetensors"),
        ppo,
        serde_json::json!({"config": cfg, "mode": "cluster"}),
    )?;
    let policy = ppo.export_policy(bc.meta.clone())?;
    policy.write_atomic(out.join("policy_latest.safetensors"))?;
    crate::runner::keep_snapshot(cfg, &policy, out, ppo.iteration)?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn credit_loop(
    shared: &Shared,
    keys: &RunKeys,
    codec: &Codec,
    session: &zenoh::Session,
    rt: &tokio::runtime::Runtime,
    incarnation: u64,
    window: u64,
    timeout: Duration,
    stop: &AtomicBool,
    mut publishers: HashMap<u32, zenoh::pubsub::Publisher<'static>>,
) {
    let mut outbox = Outbox::new(codec.clone(), 0, incarnation);
    while !stop.load(Ordering::Relaxed) {
        let mut sends: Vec<(u32, Credit, u64)> = Vec::new();
        {
            let mut st = lock(shared);
            let version = st.version;
            let live: Vec<(u32, u64)> = st.live.iter().map(|(a, b)| (*a, *b)).collect();
            let mut reclaimed = 0;
            for (id, inc) in live {
                let Some(m) = st.member_mut(id, inc) else {
                    continue;
                };
                let inflight = m.sent_grant.saturating_sub(m.arrived + m.reclaimed);
                if inflight > 0 && m.in_pending == 0 && m.last_arrival.elapsed() > timeout {
                    tracing::warn!(id, inflight, "no chunk for too long: reclaiming credits");
                    m.reclaimed += inflight;
                    m.last_arrival = Instant::now();
                    reclaimed += inflight;
                }
                let grant = m.grant(window);
                let due = m
                    .last_sent
                    .is_none_or(|t| t.elapsed() > Duration::from_secs(1));
                if grant != m.sent_grant || due {
                    m.sent_grant = grant;
                    m.last_sent = Some(Instant::now());
                    sends.push((
                        id,
                        Credit {
                            actor_id: id,
                            grant,
                            learner_incarnation: incarnation,
                        },
                        version,
                    ));
                }
            }
            st.counters.credits_reclaimed += reclaimed;
        }
        for (id, credit, version) in sends {
            if let std::collections::hash_map::Entry::Vacant(e) = publishers.entry(id) {
                match rt.block_on(session::credit_publisher(session, keys.credit(id))) {
                    Ok(p) => {
                        e.insert(p);
                    }
                    Err(err) => {
                        tracing::warn!(error = %err, "credit publisher");
                        continue;
                    }
                }
            }
            if let (Some(p), Ok(bytes)) =
                (publishers.get(&id), outbox.encode_to_vec(version, &credit))
            {
                if let Err(e) = p.put(bytes).wait() {
                    tracing::debug!(error = %e, "credit put failed");
                }
            }
        }
        let st = lock(shared);
        let _ = shared
            .cv
            .wait_timeout(st, Duration::from_millis(100))
            .unwrap_or_else(|e| e.into_inner());
    }
}

/// One PPO iteration on whole chunks (time-major batch of N_b = Σ n_envs columns).
fn iteration(
    ppo: &mut Ppo,
    bc: &Broadcaster,
    taken: &[Pending],
    t_steps: usize,
    d: usize,
    cfg: &TrainConfig,
    started: Instant,
) -> Result<IterationMetrics, ClusterError> {
    let a = NUM_ACTIONS;
    let nb: usize = taken.iter().map(|p| p.chunk.n_envs as usize).sum();
    let m = t_steps * nb;
    let mut obs = vec![0.0f32; m * d];
    let mut actions = vec![0.0f32; m * a];
    let mut log_probs = vec![0.0f32; m];
    let mut rewards = vec![0.0f32; m];
    let mut mu = vec![0.0f32; m * a];
    let mut sigma = vec![0.0f32; m * a];
    let mut terminated = vec![false; m];
    let mut truncated = vec![false; m];
    let mut timeout_obs = vec![0.0f32; m * d];
    let mut bootstrap = vec![0.0f32; nb * d];
    let mut episodes = Vec::new();
    let mut term_sums = [0.0f64; MAX_TERMS];
    let mut off = 0usize;
    for p in taken {
        let c =
            wire_to_chunk(&p.chunk, p.version).map_err(|e| ClusterError::Options(e.to_string()))?;
        let n = c.num_envs;
        // Behaviour μ and σ of the version that produced the chunk.
        let (_, mlp, std) =
            bc.ring.iter().find(|r| r.0 == p.version).ok_or_else(|| {
                ClusterError::Options(format!("no policy {} in the ring", p.version))
            })?;
        let mut mlp = mlp.clone();
        let mut mu_c = vec![0.0f32; t_steps * n * a];
        mlp.act_batch_rows(&c.obs, t_steps * n, c.obs_dim, &mut mu_c);
        for t in 0..t_steps {
            let (src, dst) = (t * n, t * nb + off);
            obs[dst * d..(dst + n) * d].copy_from_slice(&c.obs[src * d..(src + n) * d]);
            timeout_obs[dst * d..(dst + n) * d]
                .copy_from_slice(&c.timeout_obs[src * d..(src + n) * d]);
            actions[dst * a..(dst + n) * a].copy_from_slice(&c.actions[src * a..(src + n) * a]);
            mu[dst * a..(dst + n) * a].copy_from_slice(&mu_c[src * a..(src + n) * a]);
            for k in 0..n {
                sigma[(dst + k) * a..(dst + k + 1) * a].copy_from_slice(std);
                terminated[dst + k] = c.terminated[src + k] != 0;
                truncated[dst + k] = c.truncated[src + k] != 0;
            }
            log_probs[dst..dst + n].copy_from_slice(&c.log_probs[src..src + n]);
            rewards[dst..dst + n].copy_from_slice(&c.rewards[src..src + n]);
        }
        bootstrap[off * d..(off + n) * d].copy_from_slice(&c.bootstrap_obs);
        for (s, v) in term_sums.iter_mut().zip(&c.term_sums) {
            *s += v;
        }
        episodes.extend(c.episodes);
        off += n;
    }
    let values = ppo.values(&obs)?;
    let mut storage = RolloutStorage::new(t_steps, nb, d, a);
    for t in 0..t_steps {
        let (x, y) = (t * nb, (t + 1) * nb);
        storage.add(&Transition {
            obs: &obs[x * d..y * d],
            actions: &actions[x * a..y * a],
            log_probs: &log_probs[x..y],
            values: &values[x..y],
            mu: &mu[x * a..y * a],
            sigma: &sigma[x * a..y * a],
            rewards: &rewards[x..y],
            terminated: &terminated[x..y],
            truncated: &truncated[x..y],
            timeout_obs: &timeout_obs[x * d..y * d],
        })?;
    }
    ppo.compute_returns(&mut storage, &bootstrap)?;
    let t_up = Instant::now();
    let stats = ppo.update(&storage)?;
    let update_s = t_up.elapsed().as_secs_f64();
    let samples = m as f64;
    let ne = episodes.len() as f64;
    let pdt = cfg.env.policy_dt();
    let mean = |f: &dyn Fn(&actor::env::EpisodeInfo) -> f64| {
        if episodes.is_empty() {
            f64::NAN
        } else {
            episodes.iter().map(f).sum::<f64>() / ne
        }
    };
    let mut terms = BTreeMap::new();
    for (k, name) in cfg
        .env
        .reward
        .term_names()
        .iter()
        .enumerate()
        .take(MAX_TERMS)
    {
        terms.insert(name.to_string(), term_sums[k] / samples);
    }
    let std = std12(ppo)?;
    Ok(IterationMetrics {
        iteration: ppo.iteration,
        policy_version: ppo.policy_version,
        env_steps: ppo.env_steps,
        wall_s: started.elapsed().as_secs_f64(),
        mean_return: mean(&|e| e.ret),
        mean_episode_s: mean(&|e| e.len as f64 * pdt),
        fall_rate: mean(&|e| e.terminated as u8 as f64),
        episodes: episodes.len() as u64,
        mean_reward: rewards.iter().map(|r| *r as f64).sum::<f64>() / samples,
        vx_error: mean(&|e| e.vx_error),
        terms,
        kl: stats.kl,
        learning_rate: stats.learning_rate,
        entropy: stats.entropy,
        action_std: std.iter().map(|s| *s as f64).sum::<f64>() / NUM_ACTIONS as f64,
        value_loss: stats.value_loss,
        surrogate_loss: stats.surrogate_loss,
        grad_cosine: stats.grad_cosine,
        collect_samples_per_s: 0.0,
        update_samples_per_s: samples / update_s.max(1e-9),
        collect_s: 0.0,
        update_s,
    })
}

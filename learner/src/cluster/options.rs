//! How to serve one run ([`ServeOptions`]), the distributed learner's errors, the run spec
//! actors receive, and the learner's zenoh session.

use crate::ppo::PpoError;
use crate::runner::{RunnerError, TrainConfig};
use actor::spec::ActorSpec;
use actor::wire::term_sum_names;
use broker::session::{self, TlsFiles, TlsLayout};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use thiserror::Error;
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
    /// Policy file.
    #[error(transparent)]
    Policy(#[from] deploy::policy::PolicyError),
    /// Signing key.
    #[error(transparent)]
    Signing(#[from] broker::signing::SigningError),
    /// Spec.
    #[error(transparent)]
    Spec(#[from] actor::spec::SpecError),
    /// Encoding our own message.
    #[error(transparent)]
    Encode(#[from] broker::EncodeError),
    /// Key.
    #[error(transparent)]
    Key(#[from] broker::KeyError),
    /// Session.
    #[error(transparent)]
    Session(#[from] session::SessionError),
    /// zenoh call.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// I/O.
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
    /// Options.
    #[error("options: {0}")]
    Options(String),
}

pub(crate) fn zerr(e: zenoh::Error) -> ClusterError {
    ClusterError::Zenoh(e.to_string())
}

/// When actors collect relative to the learner's update.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Schedule {
    /// Actors keep collecting while the learner updates, up to `credit_window` chunks
    /// each; a chunk is as old as the versions published while it waited (bounded by
    /// `max_policy_lag`). For actors on their own hosts.
    #[default]
    Overlap,
    /// Credits are held while the learner updates and released after it publishes the
    /// next version, just enough for one batch (`num_envs` environments); an actor
    /// collects a chunk only with the policy version its credit names. Every chunk is
    /// collected with the newest policy (lag 0) and none is collected to be dropped; on
    /// a shared node the update and collection then take turns on the cores.
    Sync,
}

impl std::fmt::Display for Schedule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Overlap => "overlap",
            Self::Sync => "sync",
        })
    }
}

impl std::str::FromStr for Schedule {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "overlap" => Ok(Self::Overlap),
            "sync" => Ok(Self::Sync),
            _ => Err(format!("schedule {s:?}: expected \"sync\" or \"overlap\"")),
        }
    }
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
    /// Chunks an actor may have outstanding ([`Schedule::Overlap`]).
    pub credit_window: u64,
    /// Overlapped or synchronous collection.
    pub schedule: Schedule,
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
    /// zenoh JSON5 config file the session starts from (client or router,
    /// `broker::session::{client,router}_config_from`).
    pub zenoh_config: Option<PathBuf>,
    /// TLS identity (listener in router mode, client otherwise).
    pub tls: Option<TlsFiles>,
    /// The cluster's TLS layout, for the actor processes `learner local` starts
    /// (`<dir>/actor-<id>.{pem,key}`).
    pub tls_layout: Option<TlsLayout>,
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
            schedule: Schedule::Overlap,
            credit_timeout: Duration::from_secs(20),
            lease_ms: session::DEFAULT_LEASE_MS,
            envs_per_actor,
            threads_per_actor: 1,
            signing_key: None,
            zenoh_config: None,
            tls: None,
            tls_layout: None,
            progress: false,
            stop: Arc::new(AtomicBool::new(false)),
            publish_times: None,
        }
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
        sync: opts.schedule == Schedule::Sync,
        stagger_episodes: cfg.stagger_episodes,
        reward_terms: term_sum_names(cfg.env.reward.term_names()),
        env: cfg.env.clone(),
        urdf_text,
    };
    spec.validate()?;
    Ok(spec)
}

pub(crate) fn open_session(opts: &ServeOptions) -> Result<zenoh::Session, ClusterError> {
    let file = opts.zenoh_config.as_deref();
    let lease = Some(opts.lease_ms);
    let cfg = if !opts.connect.is_empty() {
        session::client_config_from(file, &opts.connect, lease, opts.tls.as_ref())?
    } else {
        session::router_config_from(file, &opts.listen, lease, opts.tls.as_ref())?
    };
    tracing::info!(listen = ?opts.listen, connect = ?opts.connect, "learner opening zenoh session");
    zenoh::open(cfg).wait().map_err(zerr)
}

//! The robot process's zenoh link: signed policies in, operator commands in.
//!
//! - **Policies** ([`PolicySelect`]): by default the run's `policy/final` (subscribed, and
//!   queried once at start so a storage or any queryable that holds it answers; the learner
//!   itself only *puts* `policy/final` once, at the end of training, so a robot must be
//!   connected by then — or load the learner's `policy.safetensors` with `--policy`);
//!   `Version(n)`: `policy/v/<n>` plus one query of the learner's `policy/latest` queryable
//!   (accepted only if it is version n); `Latest`: `policy/v/*` plus the `policy/latest`
//!   query (newest wins). Every sample goes through [`check_policy_sample`]: the broker
//!   [`Codec`] (bounded decode, rejects counted in [`RejectCounters`], never a panic), the
//!   Ed25519 signature by one of the trusted keys and the tensors' SHA-256
//!   ([`crate::signing::check_policy_message`]). A refusal is logged (tracing `warn`, with
//!   the reason), counted ([`PolicyCounters`]) and reported as a [`PolicyEvent::Refused`];
//!   an accepted policy becomes a [`PolicyEvent::Accepted`]. When it is *installed* is the
//!   runtime's business ([`crate::runtime::Shared::offer_policy`]: only in Passive or StandUp).
//! - **Commands**: `robot/<robot_id>/cmd` carries [`RobotCommand`]s; the callback decodes
//!   them (rejects counted) and queues them with `try_send` into the bounded queue of
//!   [`crate::command::robot_commands`] (full: dropped and counted), which the 1 kHz thread
//!   polls as a [`crate::command::CommandSource`] — it never blocks on zenoh.
//!
//! The session is a zenoh client of the run's router
//! (`broker::session::client_config_from`: the `--zenoh-config` file or the defaults — retry
//! forever, multicast scouting off — and the TLS identity). The router's policy store
//! (`broker::store`) answers the start-up query with the run's stored `policy/final`, or
//! says the run is unknown ([`LinkError::UnknownRun`]) or not finished yet.

use crate::command::{robot_commands, RobotCommandCounters, RobotCommands};
use crate::policy::PolicyFile;
use crate::signing::{check_policy_message, SigningError};
use broker::msg::DecodeError;
use broker::session::{self, SessionError};
use broker::{Codec, KeyError, Limits, Policy, RejectCounters, RobotCommand, RunKeys};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;
use tracing::{debug, info, warn};
use zenoh::Wait;

/// Which policy of the run the robot takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicySelect {
    /// `policy/final`.
    Final,
    /// The newest of `policy/v/*` (and `policy/latest`).
    Latest,
    /// Exactly version n (`policy/v/<n>`, or `policy/latest` if it is n).
    Version(u64),
}

impl std::str::FromStr for PolicySelect {
    type Err = String;
    /// `final`, `latest` or a version number.
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "final" => Ok(Self::Final),
            "latest" => Ok(Self::Latest),
            n => n
                .parse()
                .map(Self::Version)
                .map_err(|_| format!("{s:?} is not final, latest or a version number")),
        }
    }
}

/// Setting up the link failed.
#[derive(Debug, Error)]
pub enum LinkError {
    /// Bad run or robot id.
    #[error("key: {0}")]
    Key(#[from] KeyError),
    /// Session configuration.
    #[error("session: {0}")]
    Session(#[from] SessionError),
    /// A zenoh call.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// No trusted key: every policy would be refused.
    #[error("no trusted key given: every policy would be refused")]
    NoTrustedKey,
    /// The router's policy store has never seen the run.
    #[error("{0}")]
    UnknownRun(String),
}

fn zerr(e: zenoh::Error) -> LinkError {
    LinkError::Zenoh(e.to_string())
}

/// Why a policy sample was not taken.
#[derive(Debug, Error)]
pub enum Refusal {
    /// The broker codec rejected the bytes.
    #[error("undecodable policy message: {0}")]
    Decode(#[from] DecodeError),
    /// Signature, trust or the policy file itself (SHA-256, format).
    #[error("{0}")]
    Check(#[from] SigningError),
    /// A valid message, but not the version the robot was told to take.
    #[error("version {got} is not the selected version {want}")]
    NotSelected {
        /// Selected version.
        want: u64,
        /// Header version.
        got: u64,
    },
}

/// A policy that passed every check.
#[derive(Debug, Clone)]
pub struct ReceivedPolicy {
    /// Key it came on.
    pub key: String,
    /// Message header's policy version.
    pub header_version: u64,
    /// The parsed, SHA-checked file.
    pub file: PolicyFile,
    /// Signer public key (hex).
    pub signer: String,
}

/// What the link reports to the robot process.
#[derive(Debug)]
pub enum PolicyEvent {
    /// Verified.
    Accepted(Box<ReceivedPolicy>),
    /// Refused (already logged and counted).
    Refused {
        /// Key it came on.
        key: String,
        /// Why.
        reason: String,
    },
}

/// Policy outcomes.
#[derive(Debug, Default)]
pub struct PolicyCounters {
    /// Verified and handed on.
    pub accepted: AtomicU64,
    /// Rejected by the codec.
    pub refused_decode: AtomicU64,
    /// Unsigned, untrusted key or bad signature.
    pub refused_signature: AtomicU64,
    /// Signature fine but the file is not a valid policy (SHA-256, format).
    pub refused_file: AtomicU64,
    /// Not the selected version.
    pub not_selected: AtomicU64,
    /// Events dropped because the robot process did not keep up.
    pub events_dropped: AtomicU64,
}

/// Counters of the link, for the run summary.
#[derive(Debug, Clone, Serialize)]
pub struct LinkSnapshot {
    /// Policies verified.
    pub policies_accepted: u64,
    /// Policies refused by the codec.
    pub policies_refused_decode: u64,
    /// Policies refused for their signature.
    pub policies_refused_signature: u64,
    /// Policies refused for their file (SHA-256, format).
    pub policies_refused_file: u64,
    /// Valid policies of another version.
    pub policies_not_selected: u64,
    /// Policy codec rejects by reason.
    pub policy_rejects: std::collections::BTreeMap<String, u64>,
    /// Commands queued for the 1 kHz thread.
    pub commands_queued: u64,
    /// Commands dropped (queue full).
    pub commands_dropped_full: u64,
    /// Command codec rejects by reason.
    pub command_rejects: std::collections::BTreeMap<String, u64>,
}

/// Check one policy sample: decode (counted), version selection, signature by a trusted
/// key, SHA-256 and format of the file.
pub fn check_policy_sample(
    key: &str,
    bytes: &[u8],
    codec: &Codec,
    rejects: &RejectCounters,
    trusted: &[[u8; 32]],
    select: PolicySelect,
) -> Result<ReceivedPolicy, Refusal> {
    let (h, p) = codec.decode_as_counted::<Policy>(bytes, rejects)?;
    if let PolicySelect::Version(want) = select {
        if h.policy_version != want {
            return Err(Refusal::NotSelected {
                want,
                got: h.policy_version,
            });
        }
    }
    let file = check_policy_message(&p, trusted)?;
    Ok(ReceivedPolicy {
        key: key.to_owned(),
        header_version: h.policy_version,
        file,
        signer: crate::signing::to_hex(&p.signer_key_id),
    })
}

/// Link settings.
#[derive(Debug, Clone)]
pub struct LinkConfig {
    /// Router endpoints (`tcp/host:port`; empty: the zenoh config file's).
    pub connect: Vec<String>,
    /// zenoh JSON5 client config file.
    pub zenoh_config: Option<std::path::PathBuf>,
    /// TLS client identity (mTLS; CN `deploy-<robot id>` for the router's ACL).
    pub tls: Option<broker::TlsFiles>,
    /// Run id.
    pub run_id: String,
    /// Robot id (command key).
    pub robot_id: String,
    /// Which policy.
    pub select: PolicySelect,
    /// Trusted Ed25519 public keys.
    pub trusted: Vec<[u8; 32]>,
    /// zenoh lease (ms).
    pub lease_ms: u64,
    /// Command queue length.
    pub command_queue: usize,
}

type Handler = Arc<dyn Fn(&str, &[u8]) + Send + Sync>;

/// An open link (dropping it undeclares everything and closes the session).
pub struct RobotLink {
    session: zenoh::Session,
    keys: RunKeys,
    select: PolicySelect,
    on_policy: Handler,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
    events: std::sync::Mutex<mpsc::Receiver<PolicyEvent>>,
    /// When the store was last asked ([`fetch_existing`](Self::fetch_existing)).
    last_ask: std::sync::Mutex<Instant>,
    /// Whether [`recv_event_asking`](Self::recv_event_asking) has had an event.
    answered: AtomicBool,
    /// Policy outcomes.
    pub policy_counters: Arc<PolicyCounters>,
    /// Policy codec rejects.
    pub policy_rejects: Arc<RejectCounters>,
    /// Command codec rejects.
    pub command_rejects: Arc<RejectCounters>,
    /// Command queue counters.
    pub command_counters: Arc<RobotCommandCounters>,
}

impl RobotLink {
    /// Connect, subscribe the policy key(s) and the command key. Returns the link and the
    /// command source for the runtime.
    pub fn open(cfg: &LinkConfig) -> Result<(Self, RobotCommands), LinkError> {
        if cfg.trusted.is_empty() {
            return Err(LinkError::NoTrustedKey);
        }
        let keys = RunKeys::new(&cfg.run_id)?;
        let cmd_key = keys.robot_cmd(&cfg.robot_id)?;
        let codec = Codec::new(&cfg.run_id, Limits::default());
        let zc = session::client_config_from(
            cfg.zenoh_config.as_deref(),
            &cfg.connect,
            Some(cfg.lease_ms),
            cfg.tls.as_ref(),
        )?;
        info!(connect = ?cfg.connect, run = %cfg.run_id, robot = %cfg.robot_id, "robot connecting to zenoh");
        let session = zenoh::open(zc).wait().map_err(zerr)?;

        let policy_counters = Arc::new(PolicyCounters::default());
        let policy_rejects = Arc::new(RejectCounters::new());
        let (tx, events) = mpsc::sync_channel::<PolicyEvent>(64);
        let on_policy: Handler = {
            let (codec, counters, rejects) = (
                codec.clone(),
                policy_counters.clone(),
                policy_rejects.clone(),
            );
            let (trusted, select) = (cfg.trusted.clone(), cfg.select);
            Arc::new(move |key: &str, bytes: &[u8]| {
                let ev = match check_policy_sample(key, bytes, &codec, &rejects, &trusted, select) {
                    Ok(p) => {
                        counters.accepted.fetch_add(1, Ordering::Relaxed);
                        info!(
                            key,
                            version = p.header_version,
                            sha256 = %p.file.meta.sha256_of_tensors,
                            signer = %p.signer,
                            "policy accepted: signature and SHA-256 verified"
                        );
                        PolicyEvent::Accepted(Box::new(p))
                    }
                    Err(Refusal::NotSelected { want, got }) => {
                        counters.not_selected.fetch_add(1, Ordering::Relaxed);
                        debug!(key, want, got, "policy of another version ignored");
                        return;
                    }
                    Err(e) => {
                        let c = match &e {
                            Refusal::Decode(_) => &counters.refused_decode,
                            Refusal::Check(SigningError::Policy(_)) => &counters.refused_file,
                            _ => &counters.refused_signature,
                        };
                        c.fetch_add(1, Ordering::Relaxed);
                        warn!(key, reason = %e, "policy refused");
                        PolicyEvent::Refused {
                            key: key.to_owned(),
                            reason: e.to_string(),
                        }
                    }
                };
                if tx.try_send(ev).is_err() {
                    counters.events_dropped.fetch_add(1, Ordering::Relaxed);
                    warn!("policy event dropped: the robot process is not reading them");
                }
            })
        };
        let policy_key = match cfg.select {
            PolicySelect::Final => keys.policy_final(),
            PolicySelect::Latest => keys.policy_versions(),
            PolicySelect::Version(v) => keys.policy_version(v),
        };
        let mut subs = Vec::new();
        {
            let h = on_policy.clone();
            subs.push(
                session
                    .declare_subscriber(policy_key.clone())
                    .callback(move |s| h(s.key_expr().as_str(), &s.payload().to_bytes()))
                    .wait()
                    .map_err(zerr)?,
            );
        }
        let (cmd_tx, cmd_src) = robot_commands(cfg.command_queue);
        let command_counters = cmd_tx.counters.clone();
        let command_rejects = Arc::new(RejectCounters::new());
        {
            let (codec, rejects) = (codec.clone(), command_rejects.clone());
            subs.push(
                session
                    .declare_subscriber(cmd_key.clone())
                    .callback(move |s| {
                        match codec
                            .decode_as_counted::<RobotCommand>(&s.payload().to_bytes(), &rejects)
                        {
                            Ok((_, rc)) => {
                                if !cmd_tx.offer(rc) {
                                    debug!("robot command dropped: queue full");
                                }
                            }
                            Err(e) => warn!(reason = %e, "robot command rejected"),
                        }
                    })
                    .wait()
                    .map_err(zerr)?,
            );
        }
        info!(policy = %policy_key, command = %cmd_key, select = ?cfg.select, "robot subscribed");
        Ok((
            Self {
                session,
                keys,
                select: cfg.select,
                on_policy,
                _subs: subs,
                events: std::sync::Mutex::new(events),
                last_ask: std::sync::Mutex::new(Instant::now()),
                answered: AtomicBool::new(false),
                policy_counters,
                policy_rejects,
                command_rejects,
                command_counters,
            },
            cmd_src,
        ))
    }

    /// Ask once for a policy published before the robot connected: `policy/final` (answered
    /// by the router's policy store) or `policy/latest` (the store or the learner). Replies
    /// go through the same checks as samples. Returns the number of replies.
    pub fn fetch_existing(&self, timeout: Duration) -> usize {
        self.fetch(timeout).0
    }

    /// [`fetch_existing`](Self::fetch_existing), refusing a run the router's store has never
    /// seen ([`LinkError::UnknownRun`]). A run that is known but not finished only logs the
    /// store's answer: the final policy arrives on the subscription when training ends.
    pub fn fetch_existing_checked(&self, timeout: Duration) -> Result<usize, LinkError> {
        let (n, errors) = self.fetch(timeout);
        if n == 0 {
            if let Some(e) = errors
                .iter()
                .find(|e| e.starts_with(broker::store::UNKNOWN_RUN))
            {
                return Err(LinkError::UnknownRun(format!(
                    "--run {}: {e}",
                    self.keys.run_id()
                )));
            }
            for e in &errors {
                info!(store = %e, "waiting for the policy");
            }
        }
        Ok(n)
    }

    /// The replies handled and the error replies' texts.
    fn fetch(&self, timeout: Duration) -> (usize, Vec<String>) {
        let key = match self.select {
            PolicySelect::Final => self.keys.policy_final(),
            PolicySelect::Latest | PolicySelect::Version(_) => self.keys.policy_latest(),
        };
        let (mut n, mut errors) = (0, Vec::new());
        match self.session.get(key.clone()).timeout(timeout).wait() {
            Ok(replies) => {
                while let Ok(reply) = replies.recv() {
                    match reply.result() {
                        Ok(s) => {
                            n += 1;
                            (self.on_policy)(s.key_expr().as_str(), &s.payload().to_bytes());
                        }
                        Err(e) => errors
                            .push(String::from_utf8_lossy(&e.payload().to_bytes()).into_owned()),
                    }
                }
            }
            Err(e) => warn!(%key, error = %e, "policy query failed"),
        }
        debug!(%key, replies = n, errors = ?errors, "policy query done");
        *self.last_ask.lock().unwrap_or_else(|e| e.into_inner()) = Instant::now();
        (n, errors)
    }

    /// [`recv_event`](Self::recv_event) for a robot waiting for its first policy: until an
    /// event (accepted or refused) has come out of here, the store is asked again whenever
    /// `every` has passed since the last ask. A final policy that is only in the router's
    /// store (nobody publishes it again) then still arrives when the store was restarting
    /// or not yet serving at the first ask.
    pub fn recv_event_asking(
        &self,
        timeout: Duration,
        every: Duration,
    ) -> Result<PolicyEvent, mpsc::RecvTimeoutError> {
        let due = || {
            self.last_ask
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .elapsed()
                >= every
        };
        if !self.answered.load(Ordering::Relaxed) && due() {
            let n = self.fetch_existing(every);
            debug!(replies = n, "asked the store again");
        }
        let ev = self.recv_event(timeout)?;
        self.answered.store(true, Ordering::Relaxed);
        Ok(ev)
    }

    /// The next policy event (arrival order), waiting up to `timeout`.
    pub fn recv_event(&self, timeout: Duration) -> Result<PolicyEvent, mpsc::RecvTimeoutError> {
        self.events
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .recv_timeout(timeout)
    }

    /// Counters now.
    pub fn snapshot(&self) -> LinkSnapshot {
        let c = &self.policy_counters;
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let by_reason = |r: &RejectCounters| {
            r.snapshot()
                .rejected
                .into_iter()
                .filter(|(_, n)| *n > 0)
                .map(|(k, n)| (k.to_string(), n))
                .collect()
        };
        LinkSnapshot {
            policies_accepted: l(&c.accepted),
            policies_refused_decode: l(&c.refused_decode),
            policies_refused_signature: l(&c.refused_signature),
            policies_refused_file: l(&c.refused_file),
            policies_not_selected: l(&c.not_selected),
            policy_rejects: by_reason(&self.policy_rejects),
            commands_queued: l(&self.command_counters.queued),
            commands_dropped_full: l(&self.command_counters.dropped_full),
            command_rejects: by_reason(&self.command_rejects),
        }
    }

    /// Undeclare and close the session.
    pub fn close(self) {
        drop(self._subs);
        if let Err(e) = self.session.close().wait() {
            debug!(error = %e, "closing the zenoh session");
        }
    }
}

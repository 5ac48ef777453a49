//! `configs/cluster/cluster.toml`: one file describing a multi-machine run — router
//! endpoints, run id, learner host, actor hosts with counts and seeds, checkpoints, the
//! protocol numbers (lag bound, credit window, lease) and TLS / signing paths. Unknown keys are
//! refused. `learner serve --cluster <file>` reads it; the systemd units, the Slurm script and
//! the Kubernetes manifests under `configs/cluster/` are checked against it by the tests.

use crate::cluster::ServeOptions;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Duration;
use thiserror::Error;

/// Cluster-file problems.
#[derive(Debug, Error)]
pub enum ClusterConfigError {
    /// Not readable.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Not valid TOML of this shape.
    #[error("cluster TOML: {0}")]
    Toml(#[from] toml::de::Error),
    /// A value is out of range.
    #[error("cluster config: {0}")]
    Invalid(String),
}

/// The router(s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouterSection {
    /// Host the router runs on.
    pub host: String,
    /// What the router listens on (`broker --listen`).
    pub listen: Vec<String>,
    /// What clients connect to (`--connect`), in order of preference.
    pub endpoints: Vec<String>,
}

/// The learner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnerSection {
    /// Host.
    pub host: String,
    /// Training config (TOML).
    pub train_config: PathBuf,
}

/// One actor host.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorHost {
    /// Host.
    pub host: String,
    /// Actor processes on it.
    pub count: u32,
    /// Id of the first (ids `first_id .. first_id + count`).
    pub first_id: u32,
    /// Environments per actor.
    pub envs: usize,
    /// Threads per actor.
    pub threads: usize,
    /// Seed of the first actor (actor k: `seed + k`).
    pub seed: u64,
}

/// Checkpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointSection {
    /// Run directory (checkpoint, policies, metrics).
    pub dir: PathBuf,
    /// Iterations between checkpoints.
    pub interval: u64,
}

/// Protocol numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProtocolSection {
    /// Drop chunks older than this many versions.
    pub max_policy_lag: u64,
    /// Chunks an actor may have outstanding.
    pub credit_window: u64,
    /// zenoh link lease (ms).
    pub lease_ms: u64,
    /// Reclaim credits after this many seconds without a chunk.
    pub credit_timeout_s: u64,
}

/// TLS files (PEM) of each role; every process uses the CA and its own pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsSection {
    /// CA certificate.
    pub ca: PathBuf,
    /// Directory with `<role>.pem` / `<role>.key` (`router`, `learner`, `actor-<id>`).
    pub dir: PathBuf,
}

/// Policy signing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SigningSection {
    /// The learner's secret key file (64 hex digits).
    pub key: PathBuf,
    /// Its public key (hex), given to actors (`--trust-key`) and deploy.
    pub public_key: String,
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClusterConfig {
    /// Run id (key namespace).
    pub run_id: String,
    /// Router.
    pub router: RouterSection,
    /// Learner.
    pub learner: LearnerSection,
    /// Actor hosts.
    pub actors: Vec<ActorHost>,
    /// Checkpoints.
    pub checkpoint: CheckpointSection,
    /// Protocol.
    pub protocol: ProtocolSection,
    /// TLS (absent: plain TCP on a trusted network).
    pub tls: Option<TlsSection>,
    /// Signing (absent: unsigned policies).
    pub signing: Option<SigningSection>,
}

impl ClusterConfig {
    /// Parse and validate.
    pub fn from_toml_str(s: &str) -> Result<Self, ClusterConfigError> {
        let c: Self = toml::from_str(s)?;
        c.validate()?;
        Ok(c)
    }

    /// Read, parse, validate.
    pub fn from_file(path: &Path) -> Result<Self, ClusterConfigError> {
        let s = std::fs::read_to_string(path).map_err(|source| ClusterConfigError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml_str(&s)
    }

    /// Every `(host, actor id, envs, threads, seed)`.
    pub fn actor_instances(&self) -> Vec<(String, u32, usize, usize, u64)> {
        self.actors
            .iter()
            .flat_map(|h| {
                (0..h.count).map(move |k| {
                    (
                        h.host.clone(),
                        h.first_id + k,
                        h.envs,
                        h.threads,
                        h.seed + k as u64,
                    )
                })
            })
            .collect()
    }

    /// Check values.
    pub fn validate(&self) -> Result<(), ClusterConfigError> {
        let bad = |m: String| Err(ClusterConfigError::Invalid(m));
        if let Err(e) = broker::validate_id(&self.run_id) {
            return bad(format!("run_id: {e}"));
        }
        let tls = self.tls.is_some();
        for ep in self.router.endpoints.iter().chain(&self.router.listen) {
            let ok = if tls {
                ep.starts_with("tls/")
            } else {
                ep.starts_with("tcp/")
            };
            if !ok {
                return bad(format!(
                    "endpoint {ep}: must be {} with{} [tls]",
                    if tls { "tls/…" } else { "tcp/…" },
                    if tls { "" } else { "out" }
                ));
            }
            if let Err(e) = zenoh::config::EndPoint::try_from(ep.clone()) {
                return bad(format!("endpoint {ep}: {e}"));
            }
        }
        if self.router.endpoints.is_empty() || self.router.listen.is_empty() {
            return bad("router.endpoints and router.listen must not be empty".into());
        }
        if self.actors.is_empty() {
            return bad("no actor hosts".into());
        }
        let mut ids = BTreeSet::new();
        for h in &self.actors {
            if h.count == 0 || h.envs == 0 || h.threads == 0 || h.threads > h.envs {
                return bad(format!(
                    "actor host {}: need count ≥ 1 and 1 ≤ threads ≤ envs",
                    h.host
                ));
            }
            for k in 0..h.count {
                let id = h.first_id.checked_add(k).ok_or_else(|| {
                    ClusterConfigError::Invalid(format!("actor ids of {} overflow", h.host))
                })?;
                if !ids.insert(id) {
                    return bad(format!("actor id {id} used twice"));
                }
            }
        }
        let p = &self.protocol;
        if p.credit_window == 0 || p.lease_ms < 500 || p.credit_timeout_s == 0 {
            return bad("protocol: credit_window ≥ 1, lease_ms ≥ 500, credit_timeout_s ≥ 1".into());
        }
        if self.checkpoint.interval == 0 {
            return bad("checkpoint.interval must be ≥ 1".into());
        }
        if let Some(s) = &self.signing {
            if let Err(e) = broker::signing::public_key_from_hex(&s.public_key) {
                return bad(format!("signing.public_key: {e}"));
            }
        }
        Ok(())
    }

    /// Apply to learner options (run id, protocol, signing, TLS, connect endpoints).
    pub fn apply(&self, o: &mut ServeOptions) {
        o.run_id = self.run_id.clone();
        o.max_policy_lag = self.protocol.max_policy_lag;
        o.credit_window = self.protocol.credit_window;
        o.lease_ms = self.protocol.lease_ms;
        o.credit_timeout = Duration::from_secs(self.protocol.credit_timeout_s);
        o.connect = self.router.endpoints.clone();
        o.listen.clear();
        if let Some(h) = self.actors.first() {
            o.envs_per_actor = h.envs;
            o.threads_per_actor = h.threads;
        }
        if let Some(s) = &self.signing {
            o.signing_key = Some(s.key.clone());
        }
        if let Some(t) = &self.tls {
            o.tls = Some(broker::TlsFiles {
                root_ca: t.ca.clone(),
                cert: t.dir.join("learner.pem"),
                key: t.dir.join("learner.key"),
            });
        }
    }
}

//! `configs/cluster/cluster.toml`: one file describing a multi-machine run — router
//! endpoints, run id, learner host, actor hosts with counts, robots, checkpoints, the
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
}

/// The robots that take the run's final policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeploySection {
    /// Robot ids (`deploy run --robot-id`); each gets the ACL subject `deploy-<id>`.
    pub robots: Vec<String>,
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
    /// Robots (absent: none in the ACL).
    pub deploy: Option<DeploySection>,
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

    /// Every `(host, actor id, envs, threads)`. An actor's environment seed comes from the
    /// run seed, its id and its incarnation (`actor::worker`), so a restarted actor does not
    /// replay its predecessor's episodes.
    pub fn actor_instances(&self) -> Vec<(String, u32, usize, usize)> {
        self.actors
            .iter()
            .flat_map(|h| {
                (0..h.count).map(move |k| (h.host.clone(), h.first_id + k, h.envs, h.threads))
            })
            .collect()
    }

    /// The router's access control for this cluster: the learner, every actor id of
    /// `[[actors]]`, every robot of `[deploy]` and the operator ([`broker::AclSpec`]).
    pub fn acl_spec(&self) -> broker::AclSpec {
        let ids: Vec<u32> = self.actor_instances().iter().map(|a| a.1).collect();
        let robots: Vec<&str> = self
            .deploy
            .iter()
            .flat_map(|d| d.robots.iter().map(String::as_str))
            .collect();
        broker::AclSpec::conventional(&ids, &robots)
    }

    /// The TLS layout of `[tls]`, if any.
    pub fn tls_layout(&self) -> Option<broker::TlsLayout> {
        self.tls.as_ref().map(|t| broker::TlsLayout {
            ca: t.ca.clone(),
            dir: t.dir.clone(),
        })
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
        for r in self.deploy.iter().flat_map(|d| &d.robots) {
            if let Err(e) = broker::validate_id(r) {
                return bad(format!("deploy.robots: {e}"));
            }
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
        if let Some(t) = self.tls_layout() {
            o.tls = Some(t.files("learner"));
        }
    }
}

/// The secured router's config for `cluster`: `base` (the TLS router config text) with the
/// access control of [`ClusterConfig::acl_spec`], under a header naming both inputs and the
/// command that wrote it (`learner acl`).
pub fn router_acl_config(
    cluster: &ClusterConfig,
    base: &str,
    cluster_path: &Path,
    base_path: &Path,
) -> Result<String, ClusterConfigError> {
    let c = cluster_path.display().to_string();
    let b = base_path.display().to_string();
    let header = [
        "cpgrl router: TLS listener, mutual TLS and access control (default deny).".to_string(),
        format!("Generated from {c} and {b} by"),
        format!("  learner acl --cluster {c} --base {b} --out <this file>"),
        "Do not edit: change the inputs and generate it again (a test compares the two).".into(),
        "Start: broker --config <this file> [--listen tls/<addr>:7447] [--store <dir>]".into(),
        String::new(),
        "zenoh's ACL cannot say \"an actor may put on traj/<its own id>\" generically, so each"
            .into(),
        "actor has its own subject (certificate CN actor-<id>) and rules, each robot too".into(),
        "(deploy-<robot id>: subscribe and query policy/final, subscribe its command key). The"
            .into(),
        "run id position is \"*\": the rules hold for every run on this router. Egress (router ->"
            .into(),
        "node) is open under cpgrl/**: a node only receives what its allowed declarations and"
            .into(),
        "queries asked for.".into(),
    ];
    let refs: Vec<&str> = header.iter().map(String::as_str).collect();
    broker::session::render_router_config(&cluster.acl_spec(), base, &refs)
        .map_err(|e| ClusterConfigError::Invalid(e.to_string()))
}

//! zenoh session configuration and the traffic classes cpgrl uses.
//!
//! Topology is a star: one router (the `broker` binary, or the learner hosting one), every
//! other process in `client` mode with explicit `connect.endpoints` and multicast scouting off.
//! The ACL lives on the router, so clients can't route around it.
//!
//! Config keys were checked against zenoh 1.10.2's `DEFAULT_CONFIG.json5`:
//! - clients: `connect/timeout_ms = -1` (retry forever; `zenoh::open` waits for the first
//!   connection) and `connect/exit_on_failure = false` (the default `{client: true}` would make
//!   a client whose router is down exit), retry backoff in `connect/retry/*`;
//! - `scouting/multicast/enabled = false` everywhere;
//! - lease: `transport/link/tx/lease` (ms; 4 keep-alives per lease by default);
//! - TLS: `transport/link/tls/{root_ca_certificate, listen_private_key, listen_certificate,
//!   enable_mtls, connect_private_key, connect_certificate, verify_name_on_connect}`,
//!   whitelist with `transport/link/protocols`; `enable_mtls` must be true on clients as well,
//!   or they never send their certificate ([`apply_tls_client`]);
//! - ACL: `access_control` (see [`AclSpec`]).
//!
//! `transport/unicast/lowlatency` is never enabled: it disables fragmentation and a
//! trajectory chunk or policy larger than one 64 KiB batch would be lost.
//!
//! Traffic classes (zenoh's default reliability is `Reliable`; setting it explicitly needs the
//! `unstable` feature, so it is left at the default):
//!
//! | class | congestion | priority | express |
//! |---|---|---|---|
//! | policy ([`policy_publisher`]) | Block | DataHigh | no |
//! | trajectory ([`trajectory_publisher`]) + [`CreditGate`] | Block | Data | no |
//! | credit ([`credit_publisher`]) | Block | InteractiveHigh | yes |
//! | robot command ([`command_publisher`]) | Block | RealTime | yes |
//! | metrics ([`metrics_publisher`]) | Drop | DataLow | no |
//! | liveliness ([`declare_alive`], [`subscribe_alive`]) | (zenoh declarations) | | |

use std::path::{Path, PathBuf};

use serde_json::{json, Value};
use thiserror::Error;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::{Config, Session};

use crate::keys::validate_id;
use crate::msg::Credit;

/// Default link lease for cpgrl sessions (zenoh's default is 10 s); a dead actor's liveliness
/// token disappears within about one lease when its host vanishes without closing TCP.
pub const DEFAULT_LEASE_MS: u64 = 3000;

/// A configuration or session error.
#[derive(Debug, Error)]
pub enum SessionError {
    /// zenoh refused a config value.
    #[error("zenoh config key {key}: {msg}")]
    Config {
        /// The key.
        key: String,
        /// zenoh's message.
        msg: String,
    },
    /// A config file could not be loaded or parsed.
    #[error("loading zenoh config {path}: {msg}")]
    Load {
        /// The file.
        path: PathBuf,
        /// zenoh's message.
        msg: String,
    },
    /// An ACL spec is not usable.
    #[error("ACL spec: {0}")]
    Acl(String),
    /// A zenoh call failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn set(cfg: &mut Config, key: &str, json5: &str) -> Result<(), SessionError> {
    cfg.insert_json5(key, json5)
        .map_err(|e| SessionError::Config {
            key: key.to_owned(),
            msg: e.to_string(),
        })
}

fn json_list(items: &[impl AsRef<str>]) -> String {
    Value::from(items.iter().map(|s| s.as_ref()).collect::<Vec<_>>()).to_string()
}

/// Router config: `mode = router`, listening on `listen`, multicast scouting off,
/// [`DEFAULT_LEASE_MS`].
pub fn router_config(listen: &[impl AsRef<str>]) -> Result<Config, SessionError> {
    let mut cfg = Config::default();
    set(&mut cfg, "mode", r#""router""#)?;
    set_listen(&mut cfg, listen)?;
    set(&mut cfg, "scouting/multicast/enabled", "false")?;
    set_lease(&mut cfg, DEFAULT_LEASE_MS)?;
    Ok(cfg)
}

/// Client config: `mode = client`, connecting to `connect`, retrying forever
/// (`connect/timeout_ms = -1`, `connect/exit_on_failure = false`), multicast scouting off,
/// [`DEFAULT_LEASE_MS`].
pub fn client_config(connect: &[impl AsRef<str>]) -> Result<Config, SessionError> {
    let mut cfg = Config::default();
    set(&mut cfg, "mode", r#""client""#)?;
    set_connect(&mut cfg, connect)?;
    set(&mut cfg, "connect/timeout_ms", "-1")?;
    set(&mut cfg, "connect/exit_on_failure", "false")?;
    // `retry` is an optional plain struct in zenoh-config: set it whole.
    set(
        &mut cfg,
        "connect/retry",
        r#"{"period_init_ms": 250, "period_max_ms": 2000, "period_increase_factor": 2}"#,
    )?;
    set(&mut cfg, "scouting/multicast/enabled", "false")?;
    set_lease(&mut cfg, DEFAULT_LEASE_MS)?;
    Ok(cfg)
}

/// Replace `listen/endpoints`.
pub fn set_listen(cfg: &mut Config, endpoints: &[impl AsRef<str>]) -> Result<(), SessionError> {
    set(cfg, "listen/endpoints", &json_list(endpoints))
}

/// Replace `connect/endpoints`.
pub fn set_connect(cfg: &mut Config, endpoints: &[impl AsRef<str>]) -> Result<(), SessionError> {
    set(cfg, "connect/endpoints", &json_list(endpoints))
}

/// Set the link lease (`transport/link/tx/lease`, ms).
pub fn set_lease(cfg: &mut Config, lease_ms: u64) -> Result<(), SessionError> {
    set(cfg, "transport/link/tx/lease", &lease_ms.to_string())
}

/// Load a JSON5 config file (e.g. from `configs/zenoh/`); unknown keys are errors.
pub fn load_config(path: impl AsRef<Path>) -> Result<Config, SessionError> {
    let path = path.as_ref();
    Config::from_file(path).map_err(|e| SessionError::Load {
        path: path.to_owned(),
        msg: e.to_string(),
    })
}

/// Parse a JSON5 config string; unknown keys are errors.
pub fn parse_config(json5: &str) -> Result<Config, SessionError> {
    Config::from_json5(json5).map_err(|e| SessionError::Load {
        path: PathBuf::from("<string>"),
        msg: e.to_string(),
    })
}

/// The config a cpgrl client (actor, learner, deploy) starts from: the zenoh JSON5 `file`
/// when given (e.g. `configs/zenoh/client-tls.json5`: TLS, lease, retry, all in zenoh's own
/// format), else [`client_config`]'s defaults. Then `connect`, when non-empty, replaces its
/// endpoints, `lease_ms` its lease and `tls` its TLS identity ([`apply_tls_client`]). The
/// mode is forced to `client` and multicast scouting off. Refused with the file or key
/// named: an unreadable or invalid file, no endpoint at all, a TLS file that does not exist.
pub fn client_config_from(
    file: Option<&Path>,
    connect: &[String],
    lease_ms: Option<u64>,
    tls: Option<&TlsFiles>,
) -> Result<Config, SessionError> {
    let mut cfg = match file {
        Some(f) => load_as(f, "client", "connect/endpoints", connect)?,
        None => client_config(connect)?,
    };
    if let Some(ms) = lease_ms {
        set_lease(&mut cfg, ms)?;
    }
    if let Some(t) = tls {
        apply_tls_client(&mut cfg, t)?;
    }
    let endpoints = cfg.get_json("connect/endpoints").unwrap_or_default();
    let list: Vec<String> = serde_json::from_str(&endpoints).unwrap_or_default();
    if let Some(ep) = list.iter().find(|e| e.starts_with("tls/")) {
        let ca = cfg
            .get_json("transport/link/tls/root_ca_certificate")
            .ok()
            .and_then(|j| serde_json::from_str::<Option<String>>(&j).ok().flatten());
        if ca.is_none() {
            return Err(SessionError::Config {
                key: "transport/link/tls".into(),
                msg: format!(
                    "endpoint {ep} needs a TLS identity: give --tls-ca, --tls-cert and \
                     --tls-key, or a --zenoh-config that names them"
                ),
            });
        }
    }
    if list.is_empty() {
        return Err(SessionError::Config {
            key: "connect/endpoints".into(),
            msg: format!(
                "no router endpoint{}: give --connect (e.g. tcp/127.0.0.1:7447)",
                file.map_or(String::new(), |f| format!(" in {}", f.display()))
            ),
        });
    }
    check_tls_paths(&cfg, file)?;
    Ok(cfg)
}

/// Router counterpart of [`client_config_from`]: `file` or [`router_config`]'s defaults
/// (listening on tcp/127.0.0.1:7447 when `listen` is empty too), `listen` replacing its
/// endpoints, the lease, a TLS listener (mTLS) from `tls`. The mode is forced to `router`
/// and multicast scouting off.
pub fn router_config_from(
    file: Option<&Path>,
    listen: &[String],
    lease_ms: Option<u64>,
    tls: Option<&TlsFiles>,
) -> Result<Config, SessionError> {
    let mut cfg = match file {
        Some(f) => load_as(f, "router", "listen/endpoints", listen)?,
        None if listen.is_empty() => router_config(&["tcp/127.0.0.1:7447"])?,
        None => router_config(listen)?,
    };
    if let Some(ms) = lease_ms {
        set_lease(&mut cfg, ms)?;
    }
    if let Some(t) = tls {
        apply_tls_listener(&mut cfg, t, true)?;
    }
    check_tls_paths(&cfg, file)?;
    Ok(cfg)
}

/// `file` loaded (unknown keys are errors) in `mode` with multicast scouting off, and
/// `endpoints`, when non-empty, replacing its `key` (`connect/endpoints` or
/// `listen/endpoints`).
fn load_as(
    file: &Path,
    mode: &str,
    key: &str,
    endpoints: &[String],
) -> Result<Config, SessionError> {
    let mut c = load_config(file)?;
    set(&mut c, "mode", &Value::from(mode).to_string())?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    if !endpoints.is_empty() {
        set(&mut c, key, &json_list(endpoints))?;
    }
    Ok(c)
}

/// Every certificate / key path the config names exists (zenoh would otherwise retry or
/// fail later with a message that does not name the file).
fn check_tls_paths(cfg: &Config, file: Option<&Path>) -> Result<(), SessionError> {
    for k in [
        "root_ca_certificate",
        "listen_certificate",
        "listen_private_key",
        "connect_certificate",
        "connect_private_key",
    ] {
        let key = format!("transport/link/tls/{k}");
        let Some(path) = cfg
            .get_json(&key)
            .ok()
            .and_then(|j| serde_json::from_str::<Option<String>>(&j).ok().flatten())
        else {
            continue;
        };
        if !Path::new(&path).is_file() {
            return Err(SessionError::Config {
                key,
                msg: format!(
                    "{path}: no such file{}",
                    file.map_or(String::new(), |f| format!(" (named in {})", f.display()))
                ),
            });
        }
    }
    Ok(())
}

/// Where a cluster keeps its TLS files: the CA certificate and a directory with
/// `<role>.pem` / `<role>.key` per role (`router`, `learner`, `actor-<id>`,
/// `deploy-<robot id>`, `operator`), the role being the certificate's CN (the ACL subject).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsLayout {
    /// CA certificate.
    pub ca: PathBuf,
    /// Directory of the role certificates and keys.
    pub dir: PathBuf,
}

impl TlsLayout {
    /// The files of one role.
    pub fn files(&self, role: &str) -> TlsFiles {
        TlsFiles {
            root_ca: self.ca.clone(),
            cert: self.dir.join(format!("{role}.pem")),
            key: self.dir.join(format!("{role}.key")),
        }
    }
}

/// PEM files for one TLS identity.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    /// CA certificate that signed every peer's certificate.
    pub root_ca: PathBuf,
    /// This node's certificate.
    pub cert: PathBuf,
    /// This node's private key (PKCS#8, SEC1 or RSA PEM). Never commit it.
    pub key: PathBuf,
}

fn path_json(p: &Path) -> Result<String, SessionError> {
    let s = p.to_str().ok_or_else(|| SessionError::Config {
        key: "transport/link/tls".into(),
        msg: format!("non-UTF-8 path {}", p.display()),
    })?;
    Ok(Value::from(s).to_string())
}

/// `root_ca_certificate`, `<side>_certificate` and `<side>_private_key` (`side`: `listen`
/// or `connect`) from `files`, in that order.
fn set_tls_files(cfg: &mut Config, files: &TlsFiles, side: &str) -> Result<(), SessionError> {
    let tls = "transport/link/tls";
    set(
        cfg,
        &format!("{tls}/root_ca_certificate"),
        &path_json(&files.root_ca)?,
    )?;
    set(
        cfg,
        &format!("{tls}/{side}_certificate"),
        &path_json(&files.cert)?,
    )?;
    set(
        cfg,
        &format!("{tls}/{side}_private_key"),
        &path_json(&files.key)?,
    )
}

/// TLS listener settings; `mtls` demands and verifies a client certificate signed by
/// `root_ca` (needed for ACL subjects by certificate common name). Also restricts the
/// node to the `tls` protocol.
pub fn apply_tls_listener(
    cfg: &mut Config,
    files: &TlsFiles,
    mtls: bool,
) -> Result<(), SessionError> {
    set_tls_files(cfg, files, "listen")?;
    set(
        cfg,
        "transport/link/tls/enable_mtls",
        if mtls { "true" } else { "false" },
    )?;
    set(cfg, "transport/link/protocols", r#"["tls"]"#)
}

/// TLS client settings: verify the router against `root_ca` (including its name / IP SAN)
/// and present this node's certificate. Restricts the node to the `tls` protocol.
///
/// Trap (zenoh-link-tls 1.10): a client only sends its certificate when `enable_mtls` is
/// `true` on the *client* side too; with `connect_certificate` set but `enable_mtls` false the
/// router logs "peer sent no certificates" and the client retries forever.
pub fn apply_tls_client(cfg: &mut Config, files: &TlsFiles) -> Result<(), SessionError> {
    set(cfg, "transport/link/tls/enable_mtls", "true")?;
    set_tls_files(cfg, files, "connect")?;
    set(cfg, "transport/link/tls/verify_name_on_connect", "true")?;
    set(cfg, "transport/link/protocols", r#"["tls"]"#)
}

/// Who may do what, by TLS certificate common name (requires mTLS on the router).
///
/// zenoh's ACL matches subjects by certificate CN and rules by key expression, but it has no
/// way to tie a key chunk to the subject ("put on `traj/<your own id>`"), so every configured
/// actor gets its own subject (CN `actor-<id>`) and its own rules. Adding an actor means
/// regenerating the ACL and restarting the router (zenoh can't change ACL at runtime).
///
/// The generated policy (`default_permission: deny`; run id position is `*`, so the rules hold
/// for every run on the router):
/// - **learner**: put `policy/**`, `spec`, `credit/*`, `metrics`; subscribe `traj/*`, `metrics`;
///   queryable + reply `policy/latest`, `spec`; liveliness subscribe/query `alive/**`.
/// - **actor k**: put `traj/k`, `metrics`; liveliness token `alive/actor/k/*`; subscribe
///   `policy/v/*`, `spec`, `credit/k`; query `policy/latest`, `spec`.
/// - **deploy r**: subscribe `policy/final`, `robot/r/cmd`; query `policy/final` (answered
///   by the router's store, [`crate::store`]). Nothing else.
/// - **operator**: put `robot/*/cmd`.
/// - The router's own session (the policy store) is not a transport and is not filtered.
/// - **egress** (router → any node): everything under `cpgrl/**`. What reaches a node is
///   already limited by the declarations and queries it was allowed to make at ingress.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AclSpec {
    /// CN of the learner certificate.
    pub learner_cn: String,
    /// `(actor id, CN)`; CN is conventionally `actor-<id>`.
    pub actors: Vec<(u32, String)>,
    /// `(robot id, CN)`; CN is conventionally `deploy-<robot id>`.
    pub deploys: Vec<(String, String)>,
    /// CNs allowed to send robot commands.
    pub operators: Vec<String>,
}

impl AclSpec {
    /// The conventional spec: CN `learner`, `actor-<id>` for each id, `deploy-<robot>` for each
    /// robot, and CN `operator`.
    pub fn conventional(actor_ids: &[u32], robot_ids: &[&str]) -> AclSpec {
        AclSpec {
            learner_cn: "learner".into(),
            actors: actor_ids
                .iter()
                .map(|&i| (i, format!("actor-{i}")))
                .collect(),
            deploys: robot_ids
                .iter()
                .map(|r| (r.to_string(), format!("deploy-{r}")))
                .collect(),
            operators: vec!["operator".into()],
        }
    }

    /// The `access_control` JSON object.
    pub fn to_json(&self) -> Result<Value, SessionError> {
        let check = |cn: &str| {
            if cn.trim().is_empty() {
                Err(SessionError::Acl("empty certificate common name".into()))
            } else {
                Ok(())
            }
        };
        check(&self.learner_cn)?;
        let run = "cpgrl/*";
        let k = |suffix: &str| format!("{run}/{suffix}");
        let rule = |id: String, flow: &str, messages: &[&str], keys: Vec<String>| json!({"id": id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys});
        let subject = |id: String, cn: &str| json!({"id": id, "cert_common_names": [cn]});
        let mut rules = vec![
            rule(
                "egress-run".into(),
                "egress",
                &[
                    "put",
                    "delete",
                    "declare_subscriber",
                    "query",
                    "reply",
                    "declare_queryable",
                    "liveliness_token",
                    "liveliness_query",
                    "declare_liveliness_subscriber",
                ],
                vec!["cpgrl/**".into()],
            ),
            rule(
                "learner-put".into(),
                "ingress",
                &["put"],
                vec![k("policy/**"), k("spec"), k("credit/*"), k("metrics")],
            ),
            rule(
                "learner-sub".into(),
                "ingress",
                &["declare_subscriber"],
                vec![k("traj/*"), k("metrics")],
            ),
            rule(
                "learner-serve".into(),
                "ingress",
                &["declare_queryable", "reply"],
                vec![k("policy/latest"), k("spec")],
            ),
            rule(
                "learner-alive".into(),
                "ingress",
                &["declare_liveliness_subscriber", "liveliness_query"],
                vec![k("alive/**")],
            ),
            rule(
                "actor-query".into(),
                "ingress",
                &["query"],
                vec![k("policy/latest"), k("spec")],
            ),
        ];
        let mut subjects = vec![
            json!({"id": "anyone"}),
            subject("learner".into(), &self.learner_cn),
        ];
        let mut policies = vec![
            json!({"id": "egress", "rules": ["egress-run"], "subjects": ["anyone"]}),
            json!({"id": "learner", "rules": ["learner-put", "learner-sub", "learner-serve", "learner-alive"], "subjects": ["learner"]}),
        ];
        let mut seen = std::collections::BTreeSet::new();
        for (id, cn) in &self.actors {
            check(cn)?;
            if !seen.insert(*id) {
                return Err(SessionError::Acl(format!("actor id {id} listed twice")));
            }
            let s = format!("actor-{id}");
            rules.push(rule(
                format!("{s}-put"),
                "ingress",
                &["put"],
                vec![k(&format!("traj/{id}")), k("metrics")],
            ));
            rules.push(rule(
                format!("{s}-token"),
                "ingress",
                &["liveliness_token"],
                vec![k(&format!("alive/actor/{id}/*"))],
            ));
            rules.push(rule(
                format!("{s}-sub"),
                "ingress",
                &["declare_subscriber"],
                vec![k("policy/v/*"), k("spec"), k(&format!("credit/{id}"))],
            ));
            subjects.push(subject(s.clone(), cn));
            policies.push(json!({"id": s.clone(), "rules": [format!("{s}-put"), format!("{s}-token"), format!("{s}-sub"), "actor-query"], "subjects": [s]}));
        }
        for (robot, cn) in &self.deploys {
            check(cn)?;
            validate_id(robot).map_err(|e| SessionError::Acl(format!("robot id: {e}")))?;
            let s = format!("deploy-{robot}");
            rules.push(rule(
                format!("{s}-sub"),
                "ingress",
                &["declare_subscriber"],
                vec![k("policy/final"), k(&format!("robot/{robot}/cmd"))],
            ));
            rules.push(rule(
                format!("{s}-query"),
                "ingress",
                &["query"],
                vec![k("policy/final")],
            ));
            subjects.push(subject(s.clone(), cn));
            policies.push(json!({"id": s.clone(), "rules": [format!("{s}-sub"), format!("{s}-query")], "subjects": [s]}));
        }
        if !self.operators.is_empty() {
            for cn in &self.operators {
                check(cn)?;
            }
            rules.push(rule(
                "operator-put".into(),
                "ingress",
                &["put"],
                vec![k("robot/*/cmd")],
            ));
            subjects.push(json!({"id": "operator", "cert_common_names": self.operators}));
            policies.push(
                json!({"id": "operator", "rules": ["operator-put"], "subjects": ["operator"]}),
            );
        }
        Ok(json!({
            "enabled": true,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        }))
    }
}

/// The secured router's config file: `header` (comment lines, `// ` added), then the base
/// config text `base` (e.g. `configs/zenoh/router-tls.json5`; its leading comment block is
/// dropped, the comments inside kept) with this spec's
/// `access_control` block added before its closing brace, one rule / subject / policy per
/// line. The same inputs give the same bytes, so a test can hold the shipped file to it.
pub fn render_router_config(
    spec: &AclSpec,
    base: &str,
    header: &[&str],
) -> Result<String, SessionError> {
    let acl = spec.to_json()?;
    // The base's own leading comment describes the base; `header` describes the result.
    let body = base
        .trim_start()
        .lines()
        .skip_while(|l| l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n");
    let body = body.trim_end();
    let Some(open_end) = body.strip_suffix('}') else {
        return Err(SessionError::Acl(
            "the base config does not end with its closing brace".into(),
        ));
    };
    let mut out = String::new();
    for h in header {
        out += format!("// {h}").trim_end();
        out.push('\n');
    }
    out += open_end.trim_end();
    out += "\n  access_control: {\n";
    for k in ["enabled", "default_permission"] {
        out += &format!("    {k}: {},\n", acl[k]);
    }
    for k in ["rules", "subjects", "policies"] {
        out += &format!("    {k}: [\n");
        for item in acl[k].as_array().into_iter().flatten() {
            out += &format!("      {item},\n");
        }
        out += "    ],\n";
    }
    out += "  },\n}\n";
    Ok(out)
}

/// Install `spec` as the config's `access_control`.
pub fn apply_acl(cfg: &mut Config, spec: &AclSpec) -> Result<(), SessionError> {
    set(cfg, "access_control", &spec.to_json()?.to_string())
}

fn zerr(e: zenoh::Error) -> SessionError {
    SessionError::Zenoh(e.to_string())
}

/// Open a session.
///
/// Note: zenoh 1.10 implements `open(..).await` with `block_in_place` + `block_on`, so it
/// occupies the calling worker thread until it returns and a `tokio::time::timeout` around it
/// cannot fire. A client built by [`client_config`] returns only once it reached its router;
/// spawn it on its own task if the caller must stay responsive.
pub async fn open(cfg: Config) -> Result<Session, SessionError> {
    zenoh::open(cfg).await.map_err(zerr)
}

/// Declare a publisher on `key` with this congestion control, priority and express flag.
async fn publisher(
    session: &Session,
    key: String,
    congestion_control: CongestionControl,
    priority: Priority,
    express: bool,
) -> Result<Publisher<'static>, SessionError> {
    session
        .declare_publisher(key)
        .congestion_control(congestion_control)
        .priority(priority)
        .express(express)
        .await
        .map_err(zerr)
}

/// One `pub async fn name(session, key)` per entry: a [`publisher`] with the entry's
/// (congestion control, priority, express).
macro_rules! publishers {
    ($($(#[$doc:meta])* $name:ident => ($cc:ident, $prio:ident, $express:literal);)*) => {$(
        $(#[$doc])*
        pub async fn $name(
            session: &Session,
            key: String,
        ) -> Result<Publisher<'static>, SessionError> {
            publisher(session, key, CongestionControl::$cc, Priority::$prio, $express).await
        }
    )*};
}

publishers! {
    /// Policy versions: Block, DataHigh, reliable. Messages are small (≪ 1 MB) and must not
    /// be lost; late joiners use the `policy/latest` queryable instead of a cache.
    policy_publisher => (Block, DataHigh, false);
    /// Trajectory chunks: Block, Data. Only send when a [`CreditGate`] allows it, so the
    /// publisher never sits in Block long enough for zenoh to close the transport
    /// (`wait_before_close`, 5 s).
    trajectory_publisher => (Block, Data, false);
    /// Credits: Block, InteractiveHigh, express (tiny and latency-sensitive: actors wait on
    /// them).
    credit_publisher => (Block, InteractiveHigh, true);
    /// Robot commands: Block, RealTime, express.
    command_publisher => (Block, RealTime, true);
    /// Metrics: Drop, DataLow (telemetry must never slow training; drops are acceptable).
    metrics_publisher => (Drop, DataLow, false);
}

/// Declare a liveliness token (e.g. [`crate::keys::RunKeys::alive_actor`]); it disappears
/// when dropped / undeclared, when the process dies, or when the lease expires.
pub async fn declare_alive(
    session: &Session,
    key: String,
) -> Result<LivelinessToken, SessionError> {
    session.liveliness().declare_token(key).await.map_err(zerr)
}

/// Subscribe to liveliness tokens under `key` (e.g. `alive/actor/**`) with history, so
/// already-present tokens arrive as `Put` first; `Delete` means the member is gone.
pub async fn subscribe_alive(
    session: &Session,
    key: String,
) -> Result<Subscriber<FifoChannelHandler<Sample>>, SessionError> {
    session
        .liveliness()
        .declare_subscriber(key)
        .history(true)
        .await
        .map_err(zerr)
}

/// Actor-side credit accounting for trajectory chunks.
///
/// Grants are cumulative per learner incarnation ([`Credit`]): the gate keeps the largest grant
/// seen, so duplicated or reordered credits are harmless; a new learner incarnation resets
/// both the grant and the used count (chunks sent to the dead learner are gone anyway).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CreditGate {
    learner_incarnation: u64,
    granted: u64,
    used: u64,
}

impl CreditGate {
    /// No credit yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Apply a credit message addressed to this actor.
    pub fn on_credit(&mut self, c: &Credit) {
        if c.learner_incarnation != self.learner_incarnation {
            *self = CreditGate {
                learner_incarnation: c.learner_incarnation,
                granted: c.grant,
                used: 0,
            };
        } else {
            self.granted = self.granted.max(c.grant);
        }
    }

    /// Chunks that may be sent now.
    pub fn available(&self) -> u64 {
        self.granted.saturating_sub(self.used)
    }

    /// Take one credit if available.
    pub fn try_take(&mut self) -> bool {
        if self.available() > 0 {
            self.used += 1;
            true
        } else {
            false
        }
    }

    /// The learner incarnation the grants belong to (0: none yet).
    pub fn learner_incarnation(&self) -> u64 {
        self.learner_incarnation
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builders_produce_the_documented_keys() {
        let r = router_config(&["tcp/127.0.0.1:7447"]).unwrap();
        assert_eq!(r.get_json("mode").unwrap(), r#""router""#);
        assert_eq!(r.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert!(r
            .get_json("listen/endpoints")
            .unwrap()
            .contains("tcp/127.0.0.1:7447"));
        let c = client_config(&["tcp/127.0.0.1:7447"]).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), r#""client""#);
        assert_eq!(c.get_json("connect/timeout_ms").unwrap(), "-1");
        assert_eq!(c.get_json("connect/exit_on_failure").unwrap(), "false");
        assert_eq!(c.get_json("transport/link/tx/lease").unwrap(), "3000");
        assert_eq!(c.get_json("transport/unicast/lowlatency").unwrap(), "false");
        assert!(client_config(&["not an endpoint"]).is_err());
    }

    #[test]
    fn client_config_from_names_what_is_wrong() {
        let dir = std::env::temp_dir().join(format!("cpgrl-session-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let msg = |r: Result<Config, SessionError>| r.err().map(|e| e.to_string()).unwrap();
        let missing = dir.join("missing.json5");
        assert!(msg(client_config_from(Some(&missing), &[], None, None)).contains("missing.json5"));
        let garbled = dir.join("garbled.json5");
        std::fs::write(&garbled, "{ mode: ").unwrap();
        assert!(msg(client_config_from(Some(&garbled), &[], None, None)).contains("garbled.json5"));
        let empty = dir.join("empty.json5");
        std::fs::write(&empty, "{}").unwrap();
        assert!(
            msg(client_config_from(Some(&empty), &[], None, None)).contains("no router endpoint")
        );
        let tls = ["tls/127.0.0.1:7447".to_string()];
        assert!(msg(client_config_from(None, &tls, None, None)).contains("needs a TLS identity"));
        let files = TlsFiles {
            root_ca: dir.join("nope-ca.pem"),
            cert: dir.join("c.pem"),
            key: dir.join("c.key"),
        };
        assert!(msg(client_config_from(None, &tls, None, Some(&files))).contains("nope-ca.pem"));
        // a file's endpoints are used unless --connect replaces them; the lease is applied
        std::fs::write(&empty, r#"{ connect: { endpoints: ["tcp/127.0.0.1:1"] } }"#).unwrap();
        let c = client_config_from(Some(&empty), &[], Some(1234), None).unwrap();
        assert!(c
            .get_json("connect/endpoints")
            .unwrap()
            .contains("127.0.0.1:1"));
        assert_eq!(c.get_json("mode").unwrap(), r#""client""#);
        assert_eq!(c.get_json("transport/link/tx/lease").unwrap(), "1234");
        let c = client_config_from(Some(&empty), &["tcp/127.0.0.1:2".into()], None, None).unwrap();
        assert!(c
            .get_json("connect/endpoints")
            .unwrap()
            .contains("127.0.0.1:2"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn acl_spec_is_accepted_by_zenoh_config() {
        let mut cfg = router_config(&["tcp/127.0.0.1:7447"]).unwrap();
        let spec = AclSpec::conventional(&[0, 1], &["a1-0"]);
        apply_acl(&mut cfg, &spec).unwrap();
        let acl: Value = serde_json::from_str(&cfg.get_json("access_control").unwrap()).unwrap();
        assert_eq!(acl["default_permission"], "deny");
        let mut dup = spec.clone();
        dup.actors.push((0, "actor-0b".into()));
        assert!(dup.to_json().is_err());
        let mut bad = spec;
        bad.deploys.push(("a/b".into(), "deploy-x".into()));
        assert!(bad.to_json().is_err());
    }

    #[test]
    fn credit_gate_is_cumulative_and_resets_on_new_learner() {
        let mut g = CreditGate::new();
        assert!(!g.try_take());
        let c = |grant, inc| Credit {
            actor_id: 0,
            grant,
            learner_incarnation: inc,
        };
        g.on_credit(&c(2, 7));
        assert!(g.try_take() && g.try_take() && !g.try_take());
        g.on_credit(&c(1, 7)); // stale / reordered: ignored
        assert!(!g.try_take());
        g.on_credit(&c(3, 7));
        assert!(g.try_take() && !g.try_take());
        g.on_credit(&c(1, 8)); // learner restarted
        assert_eq!(g.learner_incarnation(), 8);
        assert!(g.try_take() && !g.try_take());
    }
}

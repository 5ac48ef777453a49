//! Shared helpers for broker's zenoh tests: loopback ports, in-process router/clients,
//! bounded waits, and runtime-generated TLS certificates (openssl CLI).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use broker::session::{self, TlsFiles};
use zenoh::Session;

pub mod net;

pub use net::free_port;

pub fn tcp(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// zenoh's own logging, from `RUST_LOG` (off unless set).
pub fn init_log() {
    zenoh::try_init_log_from_env();
}

pub async fn router(port: u16) -> Session {
    init_log();
    let cfg = session::router_config(&[tcp(port)]).unwrap();
    session::open(cfg).await.unwrap()
}

/// A client that gives up after 10 s instead of retrying forever: zenoh's `open` blocks its
/// thread, so only zenoh's own connect timeout can bound it (a tokio timeout can't).
pub fn bounded(mut cfg: zenoh::Config) -> zenoh::Config {
    cfg.insert_json5("connect/timeout_ms", "10000").unwrap();
    cfg.insert_json5("connect/exit_on_failure", "true").unwrap();
    cfg
}

pub async fn client(port: u16) -> Session {
    let cfg = bounded(session::client_config(&[tcp(port)]).unwrap());
    session::open(cfg).await.unwrap()
}

/// Await `f`, failing the test after `secs` seconds.
pub async fn within<F: std::future::Future>(secs: u64, f: F) -> F::Output {
    tokio::time::timeout(Duration::from_secs(secs), f)
        .await
        .unwrap_or_else(|_| panic!("timed out after {secs} s"))
}

/// Repo root (broker/..).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A fresh scratch directory under the system temp dir (never inside the repo).
pub fn scratch_dir(tag: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let d = std::env::temp_dir().join(format!("cpgrl-broker-{tag}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The `openssl req` arguments for a new P-256 key, unencrypted.
const EC_KEY: [&str; 5] = [
    "-newkey",
    "ec",
    "-pkeyopt",
    "ec_paramgen_curve:prime256v1",
    "-nodes",
];

fn openssl(dir: &Path, args: &[&str]) -> Result<(), String> {
    let out = Command::new("openssl")
        .args(args)
        .current_dir(dir)
        .output()
        .map_err(|e| format!("openssl not runnable: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "openssl {args:?} failed: {}",
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// A throwaway CA plus one P-256 certificate per common name (SAN IP:127.0.0.1, DNS:localhost,
/// serverAuth + clientAuth), generated with the `openssl` CLI in a temp dir.
/// `Err` (with a reason) when openssl is unavailable.
pub struct TestPki {
    pub dir: PathBuf,
}

impl TestPki {
    pub fn generate(cns: &[&str]) -> Result<TestPki, String> {
        let dir = scratch_dir("pki");
        openssl(
            &dir,
            &[
                &["req", "-x509"][..],
                &EC_KEY,
                &[
                    "-keyout",
                    "ca.key",
                    "-out",
                    "ca.pem",
                    "-days",
                    "2",
                    "-subj",
                    "/CN=cpgrl-test-ca",
                    "-addext",
                    "basicConstraints=critical,CA:TRUE",
                    "-addext",
                    "keyUsage=critical,keyCertSign,cRLSign",
                ][..],
            ]
            .concat(),
        )?;
        std::fs::write(
            dir.join("leaf.ext"),
            "basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n\
             extendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=IP:127.0.0.1,DNS:localhost\n",
        )
        .map_err(|e| e.to_string())?;
        for cn in cns {
            let (key, csr, pem) = (
                format!("{cn}.key"),
                format!("{cn}.csr"),
                format!("{cn}.pem"),
            );
            let subj = format!("/CN={cn}");
            openssl(
                &dir,
                &[
                    &["req"][..],
                    &EC_KEY,
                    &["-keyout", &key, "-out", &csr, "-subj", &subj],
                ]
                .concat(),
            )?;
            openssl(
                &dir,
                &[
                    "x509",
                    "-req",
                    "-in",
                    &csr,
                    "-CA",
                    "ca.pem",
                    "-CAkey",
                    "ca.key",
                    "-CAcreateserial",
                    "-out",
                    &pem,
                    "-days",
                    "2",
                    "-extfile",
                    "leaf.ext",
                ],
            )?;
        }
        Ok(TestPki { dir })
    }

    pub fn files(&self, cn: &str) -> TlsFiles {
        TlsFiles {
            root_ca: self.dir.join("ca.pem"),
            cert: self.dir.join(format!("{cn}.pem")),
            key: self.dir.join(format!("{cn}.key")),
        }
    }
}

impl Drop for TestPki {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

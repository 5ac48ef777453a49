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

/// A throwaway CA plus one P-256 certificate per common name (SAN IP:127.0.0.1, DNS:localhost,
/// serverAuth + clientAuth), made in a temp dir by `configs/cluster/make-certs.sh` (the
/// script users run for their cluster). `Err` (with a reason) when openssl is unavailable.
pub struct TestPki {
    pub dir: PathBuf,
}

impl TestPki {
    pub fn generate(cns: &[&str]) -> Result<TestPki, String> {
        let dir = scratch_dir("pki");
        let out = Command::new("sh")
            .arg(repo_root().join("configs/cluster/make-certs.sh"))
            .args(["--days", "2"])
            .arg(&dir)
            .args(cns)
            .output()
            .map_err(|e| format!("sh not runnable: {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "make-certs.sh failed: {}",
                String::from_utf8_lossy(&out.stderr)
            ));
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

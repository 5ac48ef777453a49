//! Command-line pieces every zenoh process shares (`actor`, `learner actor`, `deploy run`):
//! the TLS identity flags.

use std::path::PathBuf;

use crate::session::TlsFiles;

/// `--tls-ca CA --tls-cert CERT --tls-key KEY`: connect over mTLS with this identity (the
/// certificate's CN is the router's ACL subject). All three or none.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct TlsArgs {
    /// TLS CA certificate (with --tls-cert and --tls-key: connect over mTLS; the
    /// certificate's CN is the router's ACL subject).
    #[arg(long, requires_all = ["tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
    /// TLS client certificate.
    #[arg(long, requires = "tls_ca")]
    pub tls_cert: Option<PathBuf>,
    /// TLS client key.
    #[arg(long, requires = "tls_ca")]
    pub tls_key: Option<PathBuf>,
}

impl TlsArgs {
    /// The identity, when all three flags were given.
    pub fn files(&self) -> Option<TlsFiles> {
        match (&self.tls_ca, &self.tls_cert, &self.tls_key) {
            (Some(ca), Some(cert), Some(key)) => Some(TlsFiles {
                root_ca: ca.clone(),
                cert: cert.clone(),
                key: key.clone(),
            }),
            _ => None,
        }
    }
}

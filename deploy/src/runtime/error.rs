//! The runtime's set-up errors (the loop itself never fails, it damps).

use crate::policy::PolicyError;
use thiserror::Error;

/// Runtime errors (set-up only; the loop itself never fails, it damps).
#[derive(Debug, Error)]
pub enum RuntimeError {
    /// The policy cannot be used.
    #[error("policy: {0}")]
    Policy(#[from] PolicyError),
    /// Inconsistent settings.
    #[error("invalid runtime configuration: {0}")]
    Config(String),
}

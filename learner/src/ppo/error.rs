//! The error type of the PPO learner.

use crate::storage::StorageError;
use thiserror::Error;

/// PPO errors.
#[derive(Debug, Error)]
pub enum PpoError {
    /// A tensor operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// Storage misuse.
    #[error("storage: {0}")]
    Storage(#[from] StorageError),
    /// The fused MLP pass got inconsistent shapes.
    #[error(transparent)]
    FusedMlp(#[from] crate::fused_mlp::FusedMlpError),
    /// An input has the wrong length.
    #[error("input `{what}` has length {got}, expected a multiple of {dim}")]
    Shape {
        /// Which input.
        what: &'static str,
        /// Given length.
        got: usize,
        /// Row width.
        dim: usize,
    },
}

//! Training: one loop over a rollout source (rsl_rl's `OnPolicyRunner.learn`).
//!
//! - [`config`]: [`TrainConfig`], the run configuration (TOML, `extends` a base recipe);
//! - [`batch`]: one iteration's rollout ([`Batch`]) and the learning step on it (values →
//!   GAE → PPO update → metrics);
//! - [`run`]: the loop — rollout → update → log → save → select → export — over a
//!   [`RolloutSource`] (in-process environments, [`crate::runner`], or the zenoh inbox,
//!   [`crate::cluster`]);
//! - [`artifacts`]: what a run writes (checkpoint, latest policy, snapshots, the weight
//!   average, the final policy);
//! - [`start`]: the learner a run starts from (fresh, warm-started or resumed).

pub mod artifacts;
pub mod batch;
pub mod config;
pub mod run;
pub mod start;

pub use artifacts::{
    averaged_policy, keep_snapshot, policy_meta, save_checkpoint, save_point_snapshots,
    write_final_policy, write_snapshot,
};
pub use batch::{iteration_metrics, learn, Batch};
pub use config::TrainConfig;
pub use run::{train, RolloutSource, TrainOutcome};
pub use start::{fresh_learner, init_from_policy, resume_mismatch};

use crate::ppo::PpoError;
use actor::vec_env::VecEnvError;
use deploy::policy::PolicyError;
use thiserror::Error;

/// Training errors.
#[derive(Debug, Error)]
pub enum RunnerError {
    /// PPO.
    #[error(transparent)]
    Ppo(#[from] PpoError),
    /// Environments.
    #[error(transparent)]
    Env(#[from] VecEnvError),
    /// Policy file.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// Checkpoint.
    #[error(transparent)]
    Checkpoint(#[from] crate::checkpoint::CheckpointError),
    /// Metrics.
    #[error(transparent)]
    Metrics(#[from] crate::metrics::MetricsError),
    /// Storage.
    #[error(transparent)]
    Storage(#[from] crate::storage::StorageError),
    /// `init_policy` does not fit.
    #[error(transparent)]
    WarmStart(#[from] crate::warm_start::WarmStartError),
    /// The evaluation during training.
    #[error(transparent)]
    Selection(#[from] crate::selection::SelectionError),
    /// `average_snapshots`.
    #[error(transparent)]
    Average(#[from] crate::blend::BlendError),
    /// The rollout source (e.g. the zenoh session of the distributed learner).
    #[error("rollout source: {0}")]
    Source(String),
    /// Config.
    #[error("config: {0}")]
    Config(String),
    /// I/O.
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
}

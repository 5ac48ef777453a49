//! The evaluation's errors (policy, config, robot, output files, MCAP, plotting).

use deploy::policy::PolicyError;
use thiserror::Error;

/// Evaluation errors.
#[derive(Debug, Error)]
pub enum EvalError {
    /// The policy file.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The environment config or the policy do not fit.
    #[error("eval config: {0}")]
    Config(String),
    /// The robot description.
    #[error("robot: {0}")]
    Robot(String),
    /// Output files.
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
    /// MCAP writer.
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    /// Plotting.
    #[error("plot: {0}")]
    Plot(String),
}

//! Per-kind payload size bounds and chunk shape bounds ([`Limits`]) the codec enforces.

use serde::Serialize;

use super::{Credit, Kind, RobotCommand};

/// Size and shape bounds the decoder enforces (and the encoder checks before sending).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Limits {
    /// Max payload bytes of a [`RunSpec`](super::RunSpec).
    pub max_run_spec: u32,
    /// Max payload bytes of a [`Policy`](super::Policy).
    pub max_policy: u32,
    /// Max payload bytes of a [`TrajectoryChunk`](super::TrajectoryChunk).
    pub max_trajectory: u32,
    /// Max payload bytes of a [`Metrics`](super::Metrics).
    pub max_metrics: u32,
    /// Max `T` of a chunk.
    pub max_steps: u32,
    /// Max `N` of a chunk.
    pub max_envs: u32,
    /// Max observation dimension.
    pub max_obs_dim: u32,
    /// Max action dimension.
    pub max_act_dim: u32,
    /// Max number of reward terms `R`.
    pub max_reward_terms: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_run_spec: 1 << 20,
            max_policy: 64 << 20,
            max_trajectory: 64 << 20,
            max_metrics: 1 << 20,
            max_steps: 4096,
            max_envs: 65_536,
            max_obs_dim: 4096,
            max_act_dim: 256,
            max_reward_terms: 64,
        }
    }
}

impl Limits {
    /// Max payload bytes for `kind` (fixed-size kinds: their exact size).
    pub fn max_payload(&self, kind: Kind) -> u32 {
        match kind {
            Kind::RunSpec => self.max_run_spec,
            Kind::Policy => self.max_policy,
            Kind::TrajectoryChunk => self.max_trajectory,
            Kind::Credit => Credit::WIRE_LEN as u32,
            Kind::Metrics => self.max_metrics,
            Kind::RobotCommand => RobotCommand::WIRE_LEN as u32,
        }
    }
}

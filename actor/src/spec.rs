//! The run spec the learner publishes on `cpgrl/<run>/spec` (JSON in a
//! [`broker::msg::RunSpec`]): everything an actor process needs, so actors take no config
//! file — the environment config, the robot's URDF text, the chunk shape and the seeds.

use crate::config::EnvConfig;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Spec problems.
#[derive(Debug, Error)]
pub enum SpecError {
    /// Not valid JSON of the right shape (unknown keys refused).
    #[error("run spec JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// A value is out of range.
    #[error("run spec: {0}")]
    Invalid(String),
}

/// What the learner tells every actor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorSpec {
    /// Run id (also the key namespace).
    pub run_id: String,
    /// Policy steps per chunk (T); equals the learner's `num_steps_per_env`.
    pub num_steps: usize,
    /// Environments per actor unless the actor overrides it (`--envs`).
    pub envs_per_actor: usize,
    /// Environment threads per actor unless overridden (`--threads`).
    pub threads_per_actor: usize,
    /// Run seed; an actor's environment seed mixes in its id and incarnation.
    pub seed: u64,
    /// Chunks older than this many policy versions are dropped by the learner.
    pub max_policy_lag: u64,
    /// Synchronous schedule: a credit is spent only with a policy at least as new as the
    /// version its header names (the learner releases credits after each publish).
    #[serde(default)]
    pub sync: bool,
    /// Start episodes at random lengths.
    pub stagger_episodes: bool,
    /// Names of the `reward_term_sums` entries of every chunk ([`crate::wire`]).
    pub reward_terms: Vec<String>,
    /// The environment (its `urdf` path is replaced by `urdf_text` on the actor).
    pub env: EnvConfig,
    /// Contents of the robot URDF.
    pub urdf_text: String,
}

impl ActorSpec {
    /// Parse and validate.
    pub fn from_json(s: &str) -> Result<Self, SpecError> {
        let spec: Self = serde_json::from_str(s)?;
        spec.validate()?;
        Ok(spec)
    }

    /// Serialize.
    pub fn to_json(&self) -> Result<String, SpecError> {
        Ok(serde_json::to_string(self)?)
    }

    /// Check ranges.
    pub fn validate(&self) -> Result<(), SpecError> {
        let bad = |m: &str| Err(SpecError::Invalid(m.into()));
        if self.num_steps == 0 || self.num_steps > 4096 {
            return bad("num_steps must be in 1..=4096");
        }
        if self.envs_per_actor == 0 || self.threads_per_actor == 0 {
            return bad("envs_per_actor and threads_per_actor must be ≥ 1");
        }
        if self.urdf_text.is_empty() {
            return bad("urdf_text is empty");
        }
        self.env
            .validate()
            .map_err(|e| SpecError::Invalid(e.to_string()))
    }
}

//! What an evaluation measures: per seed, the training reward, and the means over seeds.

use super::EvalSpec;
use actor::gait::GaitMetrics;
use deploy::NUM_LEGS;
use serde::Serialize;
use std::collections::BTreeMap;

/// Figures of one seed.
#[derive(Debug, Clone, Serialize)]
pub struct SeedResult {
    /// Seed index.
    pub seed: usize,
    /// Fell (trunk or thigh on the ground, or a non-finite state).
    pub fell: bool,
    /// Time of the fall (s).
    pub fall_s: Option<f64>,
    /// Mean body-frame vx over the window (m/s).
    pub vx: f64,
    /// Mean body-frame vy (m/s).
    pub vy: f64,
    /// Mean yaw rate (rad/s).
    pub wz: f64,
    /// Mean trunk height (m).
    pub body_height: f64,
    /// Mechanical cost of transport.
    pub cost_of_transport: f64,
    /// Each leg's stepping direction: the circular mean of its CPG orientation φ over
    /// the window (rad; FR, FL, RR, RL); None for Joint PD.
    pub phi: Option<[f64; NUM_LEGS]>,
    /// Gait figures.
    pub gait: GaitMetrics,
    /// The training reward per policy step over the window (NaN if fell), scored
    /// against [`RewardSummary::command`].
    pub reward_per_step: f64,
    /// Each weighted term per step, in [`RewardSummary::terms`]' order.
    pub reward_terms: Vec<f64>,
    /// Root-mean-square tracking error over the window, per policy step (vx, vy, ωz
    /// against the command): the bias and the stride's velocity ripple together.
    pub rms_error: [f64; 3],
    /// Mean trim of the command feedback over the window (vx, vy, ωz; what was added to
    /// the command the policy saw); None without `feedback`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trim: Option<[f64; 3]>,
}

/// The training reward over the measurement window: what the policy was optimized for,
/// term by term (legged_gym's per-term episode sums, here per policy step; each term is
/// weighted and × dt as in training).
#[derive(Debug, Clone, Serialize)]
pub struct RewardSummary {
    /// The command the tracking terms were scored against
    /// ([`EvalSpec::reward_command`], else the policy's command).
    pub command: [f64; 3],
    /// Mean reward per step over the seeds that did not fall (NaN if all fell).
    pub per_step: f64,
    /// Mean of each weighted term per step, by the reward's term names.
    pub terms: BTreeMap<String, f64>,
}

/// The evaluation's result (means over the seeds that did not fall; NaN if all fell).
#[derive(Debug, Clone, Serialize)]
pub struct EvalResult {
    /// What was run.
    pub spec: EvalSpec,
    /// Observation space of the policy.
    pub obs: String,
    /// Action space of the policy.
    pub action_space: String,
    /// Policy version.
    pub policy_version: u64,
    /// False for a policy written by an interrupted training run (`"final": false`).
    pub policy_final: bool,
    /// Seeds that fell.
    pub falls: usize,
    /// Mean vx (m/s).
    pub vx: f64,
    /// Std of vx over seeds.
    pub vx_std: f64,
    /// Mean vy (m/s).
    pub vy: f64,
    /// Mean ωz (rad/s).
    pub wz: f64,
    /// Paper's duty factor (stance / swing).
    pub duty_factor: f64,
    /// Stance fraction.
    pub stance_fraction: f64,
    /// Gait period (s).
    pub period: f64,
    /// Body height (m).
    pub body_height: f64,
    /// Foot clearance (m).
    pub clearance: f64,
    /// Cost of transport.
    pub cost_of_transport: f64,
    /// Each leg's stepping direction φ (circular mean over the window and the seeds that
    /// did not fall; rad; FR, FL, RR, RL); None for Joint PD.
    pub phi: Option<[f64; NUM_LEGS]>,
    /// The training reward over the window.
    pub reward: RewardSummary,
    /// RMS tracking error per step (vx, vy, ωz), mean over the seeds that did not fall.
    pub rms_error: [f64; 3],
    /// Mean command-feedback trim (vx, vy, ωz) over the window and the seeds that did
    /// not fall; None without feedback.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trim: Option<[f64; 3]>,
    /// Wall-clock seconds of the evaluation.
    pub wall_s: f64,
    /// Per seed.
    pub per_seed: Vec<SeedResult>,
}

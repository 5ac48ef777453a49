//! Reward terms, one function per term (legged_gym style), with the weights in the config
//! and every term logged separately.
//!
//! **Paper reward** (CPG-RL §III, each term × dt = 0.01):
//! `0.75·f(vx* − vx) + 0.75·f(vy* − vy) + 0.5·f(ωz* − ωz) − 2·vz² − 0.05·‖ω_xy‖²
//!  − 0.001·|τ·(q̇ᵗ − q̇ᵗ⁻¹)|`, with `f(x) = exp(−‖x‖²/0.25)`.
//!
//! **Special reward** (legged_gym's A1 flat-terrain reward, for the Joint-PD baseline):
//! tracking lin 1.0 / ang 0.5 (σ 0.25), lin_vel_z −2, ang_vel_xy −0.05, torques −2e−4,
//! dof_acc −2.5e−7, feet_air_time 1.0, collision −1, action_rate −0.01,
//! dof_pos_limits −10, orientation 0, base_height 0 (target 0.25); total clipped at 0
//! ("only positive rewards"). Each term × dt.

use deploy::model::joint_limits;
use deploy::{NUM_JOINTS, NUM_LEGS};
use serde::{Deserialize, Serialize};

/// Everything a reward term may read, for one environment at one policy step.
#[derive(Debug, Clone, Copy)]
pub struct RewardInput<'a> {
    /// Command (vx, vy, yaw rate), body frame.
    pub command: [f64; 3],
    /// Base linear velocity, body frame.
    pub lin_vel: [f64; 3],
    /// Base angular velocity, body frame.
    pub ang_vel: [f64; 3],
    /// Gravity direction in the body frame.
    pub projected_gravity: [f64; 3],
    /// Trunk height above the ground (m).
    pub base_height: f64,
    /// Joint torques applied at the last physics step.
    pub torque: &'a [f64; NUM_JOINTS],
    /// Joint velocities now.
    pub joint_vel: &'a [f64; NUM_JOINTS],
    /// Joint velocities at the previous policy step.
    pub prev_joint_vel: &'a [f64; NUM_JOINTS],
    /// Joint positions now.
    pub joint_pos: &'a [f64; NUM_JOINTS],
    /// Action now (clipped network output).
    pub action: &'a [f32; 12],
    /// Action at the previous policy step.
    pub prev_action: &'a [f32; 12],
    /// Number of thigh/calf (non-foot, non-trunk) ground contacts.
    pub collisions: usize,
    /// Feet that touched down during this policy step.
    pub first_contact: [bool; NUM_LEGS],
    /// Air time of each foot before the touch-down (s).
    pub air_time: [f64; NUM_LEGS],
    /// Policy period (s).
    pub dt: f64,
}

/// `f(x) = exp(−x²/σ)` — the paper's tracking kernel with σ = 0.25.
#[inline]
pub fn kernel(err_sq: f64, sigma: f64) -> f64 {
    (-err_sq / sigma).exp()
}

/// Tracking of the forward velocity: f(vx* − vx).
pub fn track_lin_vel_x(s: &RewardInput, sigma: f64) -> f64 {
    kernel((s.command[0] - s.lin_vel[0]).powi(2), sigma)
}
/// Tracking of the lateral velocity: f(vy* − vy).
pub fn track_lin_vel_y(s: &RewardInput, sigma: f64) -> f64 {
    kernel((s.command[1] - s.lin_vel[1]).powi(2), sigma)
}
/// Tracking of the planar velocity: f(‖v*_xy − v_xy‖) (legged_gym).
pub fn track_lin_vel_xy(s: &RewardInput, sigma: f64) -> f64 {
    kernel((s.command[0] - s.lin_vel[0]).powi(2) + (s.command[1] - s.lin_vel[1]).powi(2), sigma)
}
/// Tracking of the yaw rate: f(ωz* − ωz).
pub fn track_ang_vel_z(s: &RewardInput, sigma: f64) -> f64 {
    kernel((s.command[2] - s.ang_vel[2]).powi(2), sigma)
}
/// Vertical velocity squared, vz².
pub fn lin_vel_z(s: &RewardInput) -> f64 {
    s.lin_vel[2].powi(2)
}
/// Roll and pitch rate squared, ‖ω_xy‖².
pub fn ang_vel_xy(s: &RewardInput) -> f64 {
    s.ang_vel[0].powi(2) + s.ang_vel[1].powi(2)
}
/// The paper's work term |τ·(q̇ᵗ − q̇ᵗ⁻¹)|.
pub fn work(s: &RewardInput) -> f64 {
    let mut acc = 0.0;
    for j in 0..NUM_JOINTS {
        acc += s.torque[j] * (s.joint_vel[j] - s.prev_joint_vel[j]);
    }
    acc.abs()
}
/// Σ τ².
pub fn torques(s: &RewardInput) -> f64 {
    s.torque.iter().map(|t| t * t).sum()
}
/// Σ q̈² from the policy-step difference of joint velocities.
pub fn dof_acc(s: &RewardInput) -> f64 {
    (0..NUM_JOINTS)
        .map(|j| ((s.joint_vel[j] - s.prev_joint_vel[j]) / s.dt).powi(2))
        .sum()
}
/// legged_gym's feet air time: Σ over touch-downs of (air_time − 0.5), only while the
/// planar command is above 0.1 m/s.
pub fn feet_air_time(s: &RewardInput) -> f64 {
    if (s.command[0].powi(2) + s.command[1].powi(2)).sqrt() <= 0.1 {
        return 0.0;
    }
    (0..NUM_LEGS)
        .filter(|&l| s.first_contact[l])
        .map(|l| s.air_time[l] - 0.5)
        .sum()
}
/// Number of thigh/calf ground contacts.
pub fn collision(s: &RewardInput) -> f64 {
    s.collisions as f64
}
/// Σ (aᵗ⁻¹ − aᵗ)².
pub fn action_rate(s: &RewardInput) -> f64 {
    s.action
        .iter()
        .zip(s.prev_action)
        .map(|(a, b)| ((a - b) as f64).powi(2))
        .sum()
}
/// Distance outside the soft joint limits (90 % of the URDF range), summed.
pub fn dof_pos_limits(s: &RewardInput) -> f64 {
    let mut acc = 0.0;
    for j in 0..NUM_JOINTS {
        let (lo, hi) = joint_limits(j);
        let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo) * 0.9);
        let (slo, shi) = (mid - half, mid + half);
        let q = s.joint_pos[j];
        acc += (slo - q).max(0.0) + (q - shi).max(0.0);
    }
    acc
}
/// Tilt: ‖g_xy‖² of the projected gravity.
pub fn orientation(s: &RewardInput) -> f64 {
    s.projected_gravity[0].powi(2) + s.projected_gravity[1].powi(2)
}
/// (height − target)².
pub fn base_height(s: &RewardInput, target: f64) -> f64 {
    (s.base_height - target).powi(2)
}

/// The paper's weights.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PaperReward {
    /// Weight of f(vx* − vx).
    pub track_lin_vel_x: f64,
    /// Weight of f(vy* − vy).
    pub track_lin_vel_y: f64,
    /// Weight of f(ωz* − ωz).
    pub track_ang_vel_z: f64,
    /// Penalty weight of vz².
    pub lin_vel_z: f64,
    /// Penalty weight of ‖ω_xy‖².
    pub ang_vel_xy: f64,
    /// Penalty weight of |τ·Δq̇|.
    pub work: f64,
    /// Kernel width σ of f.
    pub sigma: f64,
}

impl Default for PaperReward {
    fn default() -> Self {
        Self {
            track_lin_vel_x: 0.75,
            track_lin_vel_y: 0.75,
            track_ang_vel_z: 0.5,
            lin_vel_z: 2.0,
            ang_vel_xy: 0.05,
            work: 0.001,
            sigma: 0.25,
        }
    }
}

/// legged_gym's A1 "special" reward weights (signed as in legged_gym).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpecialReward {
    /// f(‖v*_xy − v_xy‖).
    pub track_lin_vel_xy: f64,
    /// f(ωz* − ωz).
    pub track_ang_vel_z: f64,
    /// vz².
    pub lin_vel_z: f64,
    /// ‖ω_xy‖².
    pub ang_vel_xy: f64,
    /// Σ τ².
    pub torques: f64,
    /// Σ q̈².
    pub dof_acc: f64,
    /// Feet air time.
    pub feet_air_time: f64,
    /// Thigh/calf contacts.
    pub collision: f64,
    /// Action rate.
    pub action_rate: f64,
    /// Soft joint limits.
    pub dof_pos_limits: f64,
    /// Tilt.
    pub orientation: f64,
    /// Base height error.
    pub base_height: f64,
    /// Base height target (m).
    pub base_height_target: f64,
    /// Kernel width σ.
    pub sigma: f64,
    /// Clip the total at 0 (legged_gym `only_positive_rewards`).
    pub only_positive: bool,
}

impl Default for SpecialReward {
    fn default() -> Self {
        Self {
            track_lin_vel_xy: 1.0,
            track_ang_vel_z: 0.5,
            lin_vel_z: -2.0,
            ang_vel_xy: -0.05,
            torques: -2e-4,
            dof_acc: -2.5e-7,
            feet_air_time: 1.0,
            collision: -1.0,
            action_rate: -0.01,
            dof_pos_limits: -10.0,
            orientation: 0.0,
            base_height: 0.0,
            base_height_target: 0.25,
            sigma: 0.25,
            only_positive: true,
        }
    }
}

/// Which reward an environment uses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RewardConfig {
    /// The CPG-RL paper's reward.
    Paper(PaperReward),
    /// legged_gym's reward for the Joint-PD baseline.
    Special(SpecialReward),
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig::Paper(PaperReward::default())
    }
}

/// Names of the logged terms, in the order [`RewardConfig::compute`] writes them.
pub const PAPER_TERMS: [&str; 6] = [
    "track_lin_vel_x",
    "track_lin_vel_y",
    "track_ang_vel_z",
    "lin_vel_z",
    "ang_vel_xy",
    "work",
];
/// Names of the special reward's logged terms.
pub const SPECIAL_TERMS: [&str; 12] = [
    "track_lin_vel_xy",
    "track_ang_vel_z",
    "lin_vel_z",
    "ang_vel_xy",
    "torques",
    "dof_acc",
    "feet_air_time",
    "collision",
    "action_rate",
    "dof_pos_limits",
    "orientation",
    "base_height",
];

/// Largest number of terms of any reward.
pub const MAX_TERMS: usize = 12;

impl RewardConfig {
    /// Names of this reward's terms.
    pub fn term_names(&self) -> &'static [&'static str] {
        match self {
            RewardConfig::Paper(_) => &PAPER_TERMS,
            RewardConfig::Special(_) => &SPECIAL_TERMS,
        }
    }

    /// Compute the reward; writes each weighted term (already × dt) into `terms` and
    /// returns their sum (clipped at 0 for the special reward when configured).
    pub fn compute(&self, s: &RewardInput, terms: &mut [f64; MAX_TERMS]) -> f64 {
        *terms = [0.0; MAX_TERMS];
        let dt = s.dt;
        match self {
            RewardConfig::Paper(w) => {
                terms[0] = w.track_lin_vel_x * track_lin_vel_x(s, w.sigma) * dt;
                terms[1] = w.track_lin_vel_y * track_lin_vel_y(s, w.sigma) * dt;
                terms[2] = w.track_ang_vel_z * track_ang_vel_z(s, w.sigma) * dt;
                terms[3] = -w.lin_vel_z * lin_vel_z(s) * dt;
                terms[4] = -w.ang_vel_xy * ang_vel_xy(s) * dt;
                terms[5] = -w.work * work(s) * dt;
                terms[..6].iter().sum()
            }
            RewardConfig::Special(w) => {
                terms[0] = w.track_lin_vel_xy * track_lin_vel_xy(s, w.sigma) * dt;
                terms[1] = w.track_ang_vel_z * track_ang_vel_z(s, w.sigma) * dt;
                terms[2] = w.lin_vel_z * lin_vel_z(s) * dt;
                terms[3] = w.ang_vel_xy * ang_vel_xy(s) * dt;
                terms[4] = w.torques * torques(s) * dt;
                terms[5] = w.dof_acc * dof_acc(s) * dt;
                terms[6] = w.feet_air_time * feet_air_time(s) * dt;
                terms[7] = w.collision * collision(s) * dt;
                terms[8] = w.action_rate * action_rate(s) * dt;
                terms[9] = w.dof_pos_limits * dof_pos_limits(s) * dt;
                terms[10] = w.orientation * orientation(s) * dt;
                terms[11] = w.base_height * base_height(s, w.base_height_target) * dt;
                let total: f64 = terms.iter().sum();
                if w.only_positive {
                    total.max(0.0)
                } else {
                    total
                }
            }
        }
    }
}

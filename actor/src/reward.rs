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
    kernel(
        (s.command[0] - s.lin_vel[0]).powi(2) + (s.command[1] - s.lin_vel[1]).powi(2),
        sigma,
    )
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
            }
        }
        self.total(terms)
    }

    /// The reward of weighted terms: their sum (clipped at 0 for the special reward when
    /// configured) — what [`RewardConfig::compute`] returns.
    pub fn total(&self, terms: &[f64; MAX_TERMS]) -> f64 {
        let sum: f64 = terms[..self.term_names().len()].iter().sum();
        match self {
            RewardConfig::Special(w) if w.only_positive => sum.max(0.0),
            _ => sum,
        }
    }

    /// Score the velocity-tracking terms of `terms` again against another command
    /// `reference` (the other terms do not read the command) and return the new
    /// [`RewardConfig::total`]. With `reference` = the command the terms were computed
    /// for, `terms` is unchanged. `eval --reward-command` uses this to ask what the
    /// reward would pay for a gait if it had been asked for `reference`.
    pub fn retrack(
        &self,
        reference: [f64; 3],
        lin_vel: [f64; 3],
        ang_vel: [f64; 3],
        dt: f64,
        terms: &mut [f64; MAX_TERMS],
    ) -> f64 {
        const Z: [f64; NUM_JOINTS] = [0.0; NUM_JOINTS];
        const A: [f32; 12] = [0.0; 12];
        let s = RewardInput {
            command: reference,
            lin_vel,
            ang_vel,
            projected_gravity: [0.0, 0.0, -1.0],
            base_height: 0.0,
            torque: &Z,
            joint_vel: &Z,
            prev_joint_vel: &Z,
            joint_pos: &Z,
            action: &A,
            prev_action: &A,
            collisions: 0,
            first_contact: [false; NUM_LEGS],
            air_time: [0.0; NUM_LEGS],
            dt,
        };
        match self {
            RewardConfig::Paper(w) => {
                terms[0] = w.track_lin_vel_x * track_lin_vel_x(&s, w.sigma) * dt;
                terms[1] = w.track_lin_vel_y * track_lin_vel_y(&s, w.sigma) * dt;
                terms[2] = w.track_ang_vel_z * track_ang_vel_z(&s, w.sigma) * dt;
            }
            RewardConfig::Special(w) => {
                terms[0] = w.track_lin_vel_xy * track_lin_vel_xy(&s, w.sigma) * dt;
                terms[1] = w.track_ang_vel_z * track_ang_vel_z(&s, w.sigma) * dt;
            }
        }
        self.total(terms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input<'a>(
        torque: &'a [f64; 12],
        qd: &'a [f64; 12],
        qd_prev: &'a [f64; 12],
        q: &'a [f64; 12],
        a: &'a [f32; 12],
        a_prev: &'a [f32; 12],
    ) -> RewardInput<'a> {
        RewardInput {
            command: [0.5, 0.1, 0.2],
            lin_vel: [0.4, -0.1, 0.05],
            ang_vel: [0.3, -0.2, 0.5],
            projected_gravity: [0.1, 0.0, -0.99],
            base_height: 0.27,
            torque,
            joint_vel: qd,
            prev_joint_vel: qd_prev,
            joint_pos: q,
            action: a,
            prev_action: a_prev,
            collisions: 1,
            first_contact: [true, false, true, false],
            air_time: [0.6, 0.0, 0.3, 0.0],
            dt: 0.01,
        }
    }

    #[test]
    fn paper_terms_match_hand_computation() {
        let mut torque = [0.0; 12];
        torque[1] = 10.0;
        torque[4] = -5.0;
        let mut qd = [0.0; 12];
        qd[1] = 2.0;
        qd[4] = 1.0;
        let mut qd_prev = [0.0; 12];
        qd_prev[1] = 1.0;
        qd_prev[4] = 3.0;
        let q = deploy::model::NOMINAL_JOINT_POS;
        let (a, ap) = ([0.0f32; 12], [0.0f32; 12]);
        let s = input(&torque, &qd, &qd_prev, &q, &a, &ap);
        let mut t = [0.0; MAX_TERMS];
        let total = RewardConfig::Paper(PaperReward::default()).compute(&s, &mut t);
        // f(x) = exp(−x²/0.25): vx err 0.1 → e^{−0.04}; vy err 0.2 → e^{−0.16}; ωz err −0.3 → e^{−0.36}.
        let want = [
            0.75 * (-0.04f64).exp() * 0.01,
            0.75 * (-0.16f64).exp() * 0.01,
            0.5 * (-0.36f64).exp() * 0.01,
            -2.0 * 0.0025 * 0.01,
            -0.05 * (0.09 + 0.04) * 0.01,
            // τ·Δq̇ = 10·(2−1) + (−5)·(1−3) = 20 → |20|.
            -0.001 * 20.0 * 0.01,
        ];
        for k in 0..6 {
            assert!(
                (t[k] - want[k]).abs() < 1e-15,
                "term {} {} vs {}",
                PAPER_TERMS[k],
                t[k],
                want[k]
            );
        }
        assert!((total - want.iter().sum::<f64>()).abs() < 1e-15);
    }

    #[test]
    fn special_terms_match_hand_computation() {
        let torque = [2.0; 12];
        let qd = [1.0; 12];
        let qd_prev = [0.5; 12];
        let mut q = deploy::model::NOMINAL_JOINT_POS;
        q[2] = -2.69; // calf beyond the soft limit
        let a = [0.5f32; 12];
        let ap = [0.0f32; 12];
        let s = input(&torque, &qd, &qd_prev, &q, &a, &ap);
        let w = SpecialReward {
            only_positive: false,
            ..SpecialReward::default()
        };
        let mut t = [0.0; MAX_TERMS];
        RewardConfig::Special(w).compute(&s, &mut t);
        let dt = 0.01;
        assert!((t[0] - (-(0.01 + 0.04) / 0.25f64).exp() * dt).abs() < 1e-15);
        assert!((t[4] - (-2e-4 * 48.0 * dt)).abs() < 1e-15, "Σ τ² = 12·4");
        assert!(
            (t[5] - (-2.5e-7 * 12.0 * 2500.0 * dt)).abs() < 1e-15,
            "q̈ = 0.5/0.01 = 50"
        );
        assert!(
            (t[6] - ((0.6 - 0.5) + (0.3 - 0.5)) * dt).abs() < 1e-15,
            "air time"
        );
        assert!((t[7] + dt).abs() < 1e-15, "one collision × −1");
        assert!((t[8] - (-0.01 * 12.0 * 0.25 * dt)).abs() < 1e-12);
        // Calf soft range: mid −1.8064, half 0.7083 → lower soft limit −2.5147; excess 0.1753.
        let (lo, hi) = deploy::model::JOINT_LIMITS[2];
        let soft_lo = 0.5 * (lo + hi) - 0.45 * (hi - lo);
        assert!((t[9] - (-10.0 * (soft_lo + 2.69) * dt)).abs() < 1e-12);
        // Clipping at zero.
        let mut bad = s;
        bad.collisions = 100;
        assert_eq!(
            RewardConfig::Special(SpecialReward::default()).compute(&bad, &mut t),
            0.0
        );
    }

    #[test]
    fn retrack_rescores_only_the_tracking_terms() {
        let torque = [3.0; 12];
        let qd = [1.0; 12];
        let qd_prev = [0.5; 12];
        let q = deploy::model::NOMINAL_JOINT_POS;
        let (a, ap) = ([0.2f32; 12], [0.0f32; 12]);
        let s = input(&torque, &qd, &qd_prev, &q, &a, &ap);
        for cfg in [
            RewardConfig::Paper(PaperReward::default()),
            RewardConfig::Special(SpecialReward {
                only_positive: false,
                ..SpecialReward::default()
            }),
        ] {
            let mut t = [0.0; MAX_TERMS];
            let total = cfg.compute(&s, &mut t);
            // Against the command the terms were computed for: nothing changes.
            let mut same = t;
            let again = cfg.retrack(s.command, s.lin_vel, s.ang_vel, s.dt, &mut same);
            assert_eq!(same, t);
            assert!((again - total).abs() < 1e-15);
            // Against the velocity itself: every tracking kernel is 1, penalties kept.
            let mut exact = t;
            let at_v = [s.lin_vel[0], s.lin_vel[1], s.ang_vel[2]];
            let r = cfg.retrack(at_v, s.lin_vel, s.ang_vel, s.dt, &mut exact);
            let n_track = match cfg {
                RewardConfig::Paper(_) => 3,
                RewardConfig::Special(_) => 2,
            };
            assert_eq!(exact[n_track..], t[n_track..]);
            assert!(exact[0] > t[0] && exact[1] > t[1]);
            let want_track: f64 = match cfg {
                RewardConfig::Paper(w) => {
                    (w.track_lin_vel_x + w.track_lin_vel_y + w.track_ang_vel_z) * s.dt
                }
                RewardConfig::Special(w) => (w.track_lin_vel_xy + w.track_ang_vel_z) * s.dt,
            };
            let penalties: f64 = t[n_track..].iter().sum();
            assert!((r - (want_track + penalties)).abs() < 1e-15);
        }
    }
}

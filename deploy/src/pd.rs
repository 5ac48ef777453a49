//! Joint PD: `τ = Kp(q_d − q) − Kd·q̇`, clamped to the torque limit (paper: Kp 100, Kd 2;
//! A1 limit 33.5 N·m). On the robot the motor boards run this law from (q_d, Kp, Kd); in
//! simulation it runs here, every physics step, with the same numbers.

use crate::NUM_JOINTS;
use serde::{Deserialize, Serialize};

/// PD gains and torque limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdGains {
    /// Position gain (N·m/rad).
    pub kp: f64,
    /// Velocity gain (N·m·s/rad).
    pub kd: f64,
    /// Symmetric torque limit (N·m).
    pub torque_limit: f64,
}

impl PdGains {
    /// The paper's gains with the A1 torque limit.
    pub const PAPER: Self = Self {
        kp: 100.0,
        kd: 2.0,
        torque_limit: crate::model::TORQUE_LIMIT,
    };
}

impl Default for PdGains {
    fn default() -> Self {
        Self::PAPER
    }
}

/// PD torque of one joint, clamped to ±limit. NaN inputs give 0 (never a NaN torque).
#[inline]
pub fn pd_torque(q_des: f64, q: f64, q_dot: f64, kp: f64, kd: f64, limit: f64) -> f64 {
    let tau = kp * (q_des - q) - kd * q_dot;
    if tau.is_nan() {
        0.0
    } else {
        tau.clamp(-limit, limit)
    }
}

/// PD torques of all joints.
#[inline]
pub fn pd_torques(
    q_des: &[f64; NUM_JOINTS],
    q: &[f64; NUM_JOINTS],
    q_dot: &[f64; NUM_JOINTS],
    g: &PdGains,
) -> [f64; NUM_JOINTS] {
    let mut tau = [0.0; NUM_JOINTS];
    for j in 0..NUM_JOINTS {
        tau[j] = pd_torque(q_des[j], q[j], q_dot[j], g.kp, g.kd, g.torque_limit);
    }
    tau
}

//! The robot state every consumer reads: filled by the rapier simulator in the actors and
//! by the A1 driver (plus the state estimator) on the robot, so the observation builder and
//! the controller see one struct in both worlds.

use crate::rotation;
use crate::{NUM_JOINTS, NUM_LEGS};

/// Proprioceptive state of the robot at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    /// Base orientation as a unit quaternion (w, x, y, z), rotating body → world.
    pub base_quat: [f64; 4],
    /// Base linear velocity in the body frame (m/s) — estimated on the robot.
    pub base_lin_vel: [f64; 3],
    /// Base angular velocity in the body frame (rad/s) — the gyroscope on the robot.
    pub base_ang_vel: [f64; 3],
    /// Joint angles (rad), SDK order.
    pub joint_pos: [f64; NUM_JOINTS],
    /// Joint velocities (rad/s), SDK order.
    pub joint_vel: [f64; NUM_JOINTS],
    /// Joint torques applied or estimated (N·m), SDK order.
    pub joint_tau: [f64; NUM_JOINTS],
    /// Foot contact per leg (FR, FL, RR, RL).
    pub foot_contact: [bool; NUM_LEGS],
}

impl Default for RobotState {
    fn default() -> Self {
        Self {
            base_quat: [1.0, 0.0, 0.0, 0.0],
            base_lin_vel: [0.0; 3],
            base_ang_vel: [0.0; 3],
            joint_pos: crate::model::NOMINAL_JOINT_POS,
            joint_vel: [0.0; NUM_JOINTS],
            joint_tau: [0.0; NUM_JOINTS],
            foot_contact: [false; NUM_LEGS],
        }
    }
}

impl RobotState {
    /// Gravity direction (unit) expressed in the body frame: `R(q)ᵀ·(0, 0, −1)`
    /// ([`rotation::projected_gravity`]).
    pub fn projected_gravity(&self) -> [f64; 3] {
        rotation::projected_gravity(&rotation::unit_quat(self.base_quat)).into()
    }

    /// Roll and pitch (rad) of the base, ZYX convention ([`rotation::roll_pitch`]).
    pub fn roll_pitch(&self) -> (f64, f64) {
        rotation::roll_pitch(&rotation::unit_quat(self.base_quat))
    }

    /// True when every number in the state is finite.
    pub fn is_finite(&self) -> bool {
        self.base_quat
            .iter()
            .chain(&self.base_lin_vel)
            .chain(&self.base_ang_vel)
            .chain(&self.joint_pos)
            .chain(&self.joint_vel)
            .chain(&self.joint_tau)
            .all(|v| v.is_finite())
    }
}

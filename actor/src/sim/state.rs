//! What the simulation reports and accepts per robot: base pose and full robot state.

use deploy::model::{NUM_JOINTS, NUM_LEGS};

/// Base pose of a robot: position relative to its spawn origin, orientation world ← body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BasePose {
    /// Trunk origin position (m), relative to the robot's spawn origin.
    pub pos: [f64; 3],
    /// Orientation quaternion (w, x, y, z), world ← body.
    pub quat: [f64; 4],
}

impl BasePose {
    /// Upright at height `z`.
    pub fn upright(z: f64) -> Self {
        Self {
            pos: [0.0, 0.0, z],
            quat: [1.0, 0.0, 0.0, 0.0],
        }
    }
}

/// State of one robot, as a controller or an environment sees it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotState {
    /// Trunk origin position (m), relative to the robot's spawn origin.
    pub base_pos: [f64; 3],
    /// Trunk orientation (w, x, y, z), world ← body.
    pub base_quat: [f64; 4],
    /// Velocity of the trunk origin in the trunk (body) frame (m/s).
    pub base_lin_vel: [f64; 3],
    /// Trunk angular velocity in the body frame (rad/s).
    pub base_ang_vel: [f64; 3],
    /// Joint angles in SDK order (rad).
    pub joint_pos: [f64; NUM_JOINTS],
    /// Joint velocities in SDK order (rad/s).
    pub joint_vel: [f64; NUM_JOINTS],
    /// Foot touches the ground (force above threshold), FR, FL, RR, RL.
    pub foot_contact: [bool; NUM_LEGS],
    /// Ground force on each foot, world frame (N).
    pub foot_force: [[f64; 3]; NUM_LEGS],
    /// Trunk touches the ground.
    pub trunk_contact: bool,
    /// Thigh touches the ground, per leg.
    pub thigh_contact: [bool; NUM_LEGS],
    /// Calf (not foot) touches the ground, per leg.
    pub calf_contact: [bool; NUM_LEGS],
}

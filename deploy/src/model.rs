//! The Unitree A1 numbers the controller needs: leg and joint order (Unitree SDK order),
//! leg geometry for kinematics, joint limits, torque limit and the nominal poses.
//!
//! Variant: **U-2021**, the content of Unitree's current `a1.urdf` (unitree_ros, see
//! `shared/facts/a1_model.md` §0): hip x offset 0.1805 m, hip length l_hip = 0.0838 m,
//! thigh and calf 0.2 m, 33.5 N·m and 21 rad/s on every joint. It is the file Unitree
//! ships today, its limits are the ones the SDK and the paper's deployment use, and its
//! l_hip is the one the CPG-RL course code maps foot targets with.
//! `configs/robots/a1.urdf` is written from the same numbers; a test in the actor crate
//! checks that the URDF and this module agree.

/// Number of legs.
pub const NUM_LEGS: usize = 4;
/// Number of actuated joints.
pub const NUM_JOINTS: usize = 12;

/// Leg names in Unitree SDK order (FR = 0, FL = 1, RR = 2, RL = 3).
pub const LEG_NAMES: [&str; NUM_LEGS] = ["FR", "FL", "RR", "RL"];

/// Joint names in Unitree SDK order: leg-major, then hip, thigh, calf.
pub const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "FR_hip", "FR_thigh", "FR_calf", "FL_hip", "FL_thigh", "FL_calf", "RR_hip", "RR_thigh",
    "RR_calf", "RL_hip", "RL_thigh", "RL_calf",
];

/// Side sign σ per leg: −1 for right legs (FR, RR), +1 for left legs (FL, RL).
pub const SIDE_SIGN: [f64; NUM_LEGS] = [-1.0, 1.0, -1.0, 1.0];

/// Front/rear sign per leg: +1 front, −1 rear.
pub const FRONT_SIGN: [f64; NUM_LEGS] = [1.0, 1.0, -1.0, -1.0];

/// Total mass of the A1 as `configs/robots/a1.urdf` describes it (kg; checked against
/// the URDF by `actor`'s robot-model tests).
pub const A1_MASS_KG: f64 = 13.741;

/// Torque limit of every A1 joint (N·m).
pub const TORQUE_LIMIT: f64 = 33.5;
/// Velocity limit of every A1 joint (rad/s).
pub const VELOCITY_LIMIT: f64 = 21.0;

/// Joint position limits (lower, upper) per joint type: hip, thigh, calf (rad), from the URDF.
pub const JOINT_LIMITS: [(f64, f64); 3] = [
    (-0.802_851_455_917, 0.802_851_455_917),
    (
        -std::f64::consts::FRAC_PI_3,
        4.0 * std::f64::consts::FRAC_PI_3,
    ),
    (-2.696_533_694_33, -0.916_297_857_297),
];

/// Lower and upper limit of joint `j` (SDK index 0..12).
pub fn joint_limits(j: usize) -> (f64, f64) {
    JOINT_LIMITS[j % 3]
}

/// Geometry of one leg chain, shared by all four legs (mirrored by [`SIDE_SIGN`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegGeometry {
    /// Hip (abduction) joint positions in the trunk frame, per leg (m).
    pub hip_pos: [[f64; 3]; NUM_LEGS],
    /// Lateral offset from the hip joint to the thigh joint, l_hip (m).
    pub l_hip: f64,
    /// Thigh length l₁ (m).
    pub l_thigh: f64,
    /// Calf length l₂ (m), knee to foot centre.
    pub l_calf: f64,
    /// Foot sphere radius (m).
    pub foot_radius: f64,
}

impl LegGeometry {
    /// The A1, variant U-2021.
    pub const fn a1() -> Self {
        Self {
            hip_pos: [
                [0.1805, -0.047, 0.0],
                [0.1805, 0.047, 0.0],
                [-0.1805, -0.047, 0.0],
                [-0.1805, 0.047, 0.0],
            ],
            l_hip: 0.0838,
            l_thigh: 0.2,
            l_calf: 0.2,
            foot_radius: 0.02,
        }
    }
}

impl Default for LegGeometry {
    fn default() -> Self {
        Self::a1()
    }
}

/// Nominal standing pose for the Joint-PD baseline and for the stand-up ramp
/// (legged_gym's A1 default: hip ±0.1 (left +), thigh 0.8 front / 1.0 rear, calf −1.5).
pub const NOMINAL_JOINT_POS: [f64; NUM_JOINTS] = [
    -0.1, 0.8, -1.5, 0.1, 0.8, -1.5, -0.1, 1.0, -1.5, 0.1, 1.0, -1.5,
];

/// Damping-mode gain used whenever something is wrong (Kp 0, Kd > 0).
pub const DAMPING_KD: f64 = 1.0;

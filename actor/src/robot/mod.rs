//! Robot description: a URDF file loaded with `rapier3d-urdf` into a reusable template
//! ([`RobotModel`]) that can be inserted any number of times into a rapier world
//! ([`RobotModel::insert`]), with impulse joints or reduced-coordinate multibody joints
//! ([`JointModel`]).
//!
//! What this module adds on top of `rapier3d-urdf`:
//! - **Fixed links are merged into their parents** (foot → calf, imu → trunk), colliders
//!   and inertia included, so a robot is 13 bodies and 12 joints instead of 18 and 17.
//! - **Joint order by name**: the 12 actuated joints are found by name
//!   (`FR_hip_joint`, …, in Unitree SDK order, [`deploy::model::JOINT_NAMES`]), so another
//!   quadruped with the same naming is a different file, not different code.
//! - **Armature** (reflected rotor inertia): multibody joints use rapier's own per-DoF
//!   armature (exact, MuJoCo's meaning). Impulse joints have none in rapier 0.36, so the
//!   armature is added to the child link's inertia tensor about the joint axis
//!   (`I_child += I_a · a aᵀ`). That gives the joint the right diagonal inertia; its error is
//!   that the extra inertia also reacts to the parent's rotation about the same axis
//!   (a rotor really spins at gear-ratio × the joint rate, so that coupling is ≈ I_a / N²).
//! - **Forward kinematics of the link bodies** ([`RobotModel::link_poses`]), used to teleport
//!   a robot with impulse joints so that every joint anchor is satisfied.
//!
//! The rapier types are glam-based (`Vec3`, `Quat`, `Pose`); f64 is used at the boundary.

mod insert;
mod kinematics;
mod load;
mod mass;
mod model;

pub use insert::{JointHandles, RobotHandles};
pub use kinematics::joint_child_pose;
pub(crate) use mass::mprops_with;
pub use model::{
    default_a1_urdf_path, ColliderRef, JointModel, ModelJoint, RobotError, RobotModel,
    RobotModelOptions,
};

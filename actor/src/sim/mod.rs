//! The rapier simulation core: ONE [`PhysicsWorld`] holding N robots on a shared ground.
//!
//! - Robots never collide with each other or with themselves, only with the ground
//!   (collision groups: robot colliders are in group 2 and test group 1, the ground is in
//!   group 1 and tests group 2). Each robot has its own spawn origin on a grid; positions
//!   in the API are relative to that origin.
//! - Joint torques set with [`Sim::set_joint_torques`] are applied at every step until
//!   changed (rapier user forces persist, so [`Sim::step`] resets and re-applies them: the
//!   joint axis moves with the bodies).
//! - [`Sim::robot_state`] reads base pose, body-frame velocities, joint state in SDK order
//!   and contacts (force > [`SimConfig::contact_force_threshold`]).
//! - [`Sim::reset_robot`] teleports a robot (every link at its forward-kinematics pose, so
//!   impulse-joint anchors are satisfied; multibody coordinates set directly).
//! - Randomization hooks: foot friction, limb mass scale, added trunk mass, velocity push.
//!   A push is a velocity change of every link of the robot (what setting the root velocity
//!   of a reduced-coordinate articulation does); for multibodies it edits the generalized
//!   velocity, because impulses applied to a multibody link are ignored by rapier.
//!
//! Everything is plain data (`pub` fields) so tests can inspect the world directly.
//! f64 at the API boundary, f32 inside rapier.

mod config;
mod observe;
mod randomize;
mod reset;
mod state;
mod world;

pub use config::{GroundShape, SimConfig};
pub use state::{BasePose, RobotState};
pub use world::{Sim, SimRobot, GROUND_GROUPS, ROBOT_GROUPS};

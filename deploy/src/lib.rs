//! cpgrl's robot controller: everything that runs on the A1 and, identically, inside
//! every simulated actor — so what was trained is what is deployed.
//!
//! One module per equation group of the paper (Bellegarda & Ijspeert, RA-L 2022):
//! - [`cpg`]: the per-leg oscillators (eq. 4–6) and their exact integrator;
//! - [`coupled`]: the open-loop coupled network (eq. 1–2) with ready gaits;
//! - [`foot`]: oscillator state → foot target in the hip frame (eq. 7–9);
//! - [`kinematics`]: A1 leg FK, Jacobian and closed-form IK;
//! - [`pd`]: joint PD with torque limit;
//! - [`action`]: network output → CPG setpoints (or Joint-PD targets);
//! - [`obs`]: the named observation terms and the full / medium / minimal layouts;
//! - [`policy`]: the self-describing policy file and its allocation-free inference;
//! - [`controller`]: the 1 kHz tick that chains CPG → foot → IK → PD;
//! - [`state`]: the [`state::RobotState`] both the simulator and the robot fill;
//! - [`rotation`]: the base-orientation helpers (nalgebra quaternions) of the simulator,
//!   the estimator and the observations;
//! - [`model`]: the A1 numbers shared by all of the above (joint order, limits, geometry);
//! - [`a1`]: the Unitree A1 low-level UDP wire codec and robot drivers (UDP, dry run);
//!
//! and the robot process built on them:
//! - [`runtime`]: the 1 kHz control thread and the 100 Hz policy thread;
//! - [`safety`]: the Passive → StandUp → Policy → Damping state machine and its faults;
//! - [`estimator`]: base-velocity Kalman filter (IMU + leg kinematics);
//! - [`command`]: operator commands (velocity, h, g_c, requests) and their sources;
//! - [`feedback`]: the optional outer integral loop on the velocity command;
//! - [`calibration`]: the per-robot foot-force calibration (raw `footForce` → N, contact);
//! - [`signing`]: Ed25519 policy signatures;
//! - [`runlog`]: the per-run MCAP log written off the real-time thread;
//! - [`net`]: the zenoh link (signed policy subscription, the command key).
//!
//! Everything except [`a1::driver`], [`runtime`], [`runlog`], [`signing`], [`net`],
//! the file functions of [`calibration`] and [`command::stdin_commands`] is pure logic without I/O and without allocation per tick.

pub mod a1;
pub mod action;
pub mod calibration;
pub mod command;
pub mod controller;
pub mod coupled;
pub mod cpg;
pub mod estimator;
pub mod feedback;
pub mod foot;
pub mod kinematics;
pub mod model;
pub mod net;
pub mod obs;
pub mod pd;
pub mod policy;
pub mod rotation;
pub mod runlog;
pub mod runtime;
pub mod safety;
pub mod signing;
pub mod state;

pub use model::{JOINT_NAMES, LEG_NAMES, NUM_JOINTS, NUM_LEGS};

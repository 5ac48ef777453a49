//! The simulation settings: every number the rapier world is built from.

use rapier3d::dynamics::{FrictionModel, IntegrationParameters};

use crate::robot::JointModel;

/// Shape of the shared ground.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GroundShape {
    /// An infinite plane z = 0.
    HalfSpace,
    /// A box with its top face at z = 0 and the given half extent in x and y (m).
    Cuboid {
        /// Half extent in x and y (m).
        half_extent: f64,
    },
}

/// Simulation settings (every number the world is built from).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Physics time step (s).
    pub dt: f64,
    /// Joint formulation.
    pub joint_model: JointModel,
    /// rapier `num_solver_iterations`.
    pub solver_iterations: usize,
    /// rapier `num_internal_pgs_iterations`.
    pub pgs_iterations: usize,
    /// rapier `num_internal_stabilization_iterations`.
    pub stabilization_iterations: usize,
    /// rapier `contact_clustering`.
    pub contact_clustering: bool,
    /// rapier `contact_recycling`.
    pub contact_recycling: bool,
    /// rapier `warmstart_joints` (impulse joints only).
    pub warmstart_joints: bool,
    /// Coulomb friction (one constraint per contact point) instead of rapier's simplified model.
    pub coulomb_friction: bool,
    /// Continuous collision detection (`max_ccd_substeps` 1 instead of 0).
    pub ccd: bool,
    /// Gyroscopic forces on the link bodies.
    pub gyroscopic: bool,
    /// Ground shape.
    pub ground: GroundShape,
    /// Ground friction coefficient. Combined by product with each robot collider's
    /// coefficient, so the effective foot–ground μ is `ground_friction × foot_friction`.
    pub ground_friction: f64,
    /// Default foot friction coefficient.
    pub foot_friction: f64,
    /// Friction coefficient of the other robot colliders.
    pub body_friction: f64,
    /// Contact force above which a collider counts as touching the ground (N).
    pub contact_force_threshold: f64,
    /// Distance between robot spawn origins on the grid (m).
    pub robot_spacing: f64,
    /// Enforce the URDF joint position limits.
    pub joint_limits: bool,
    /// Gravity (m/s², along −z).
    pub gravity: f64,
}

/// Defaults chosen by measurement (`docs/sim_choice.md`): impulse joints, 2 solver
/// iterations, dt 1 ms, a 1 km cuboid ground, gyroscopic forces on.
impl Default for SimConfig {
    fn default() -> Self {
        Self {
            dt: 0.001,
            joint_model: JointModel::Impulse,
            solver_iterations: 2,
            pgs_iterations: 1,
            stabilization_iterations: 1,
            contact_clustering: true,
            contact_recycling: true,
            warmstart_joints: false,
            coulomb_friction: false,
            ccd: false,
            gyroscopic: true,
            ground: GroundShape::Cuboid { half_extent: 500.0 },
            ground_friction: 1.0,
            foot_friction: 1.0,
            body_friction: 0.5,
            contact_force_threshold: 1.0,
            robot_spacing: 2.0,
            joint_limits: true,
            gravity: 9.81,
        }
    }
}

impl SimConfig {
    /// The faster preset: dt = 2 ms (half the cost per simulated second; fidelity measured
    /// in `docs/sim_choice.md`, about that of 1 iteration at 1 ms), otherwise the defaults.
    pub fn fast() -> Self {
        Self {
            dt: 0.002,
            ..Self::default()
        }
    }

    /// rapier integration parameters for this configuration.
    pub fn integration_parameters(&self) -> IntegrationParameters {
        IntegrationParameters {
            dt: self.dt as f32,
            num_solver_iterations: self.solver_iterations,
            num_internal_pgs_iterations: self.pgs_iterations,
            num_internal_stabilization_iterations: self.stabilization_iterations,
            contact_clustering: self.contact_clustering,
            contact_recycling: self.contact_recycling,
            warmstart_joints: self.warmstart_joints,
            max_ccd_substeps: usize::from(self.ccd),
            friction_model: if self.coulomb_friction {
                FrictionModel::Coulomb
            } else {
                FrictionModel::Simplified
            },
            ..IntegrationParameters::default()
        }
    }
}

//! The world and its robots: building the ground and robots, applying torques, stepping.

use std::sync::Arc;

use deploy::model::{NUM_JOINTS, NUM_LEGS};
use rapier3d::dynamics::{CoefficientCombineRule, RigidBodyHandle};
use rapier3d::geometry::{
    ColliderBuilder, ColliderHandle, Group, InteractionGroups, InteractionTestMode, SharedShape,
};
use rapier3d::glamx::Vec3;
use rapier3d::math::Pose;
use rapier3d::pipeline::PhysicsWorld;

use super::{GroundShape, SimConfig};
use crate::robot::{RobotHandles, RobotModel};

/// Per-robot bookkeeping in a [`Sim`].
#[derive(Debug, Clone)]
pub struct SimRobot {
    /// rapier handles.
    pub handles: RobotHandles,
    /// Spawn origin in the world (m).
    pub origin: [f64; 3],
    /// Joint torques applied at every step (N·m, SDK order).
    pub torques: [f64; NUM_JOINTS],
    /// Current foot friction coefficients.
    pub foot_friction: [f64; NUM_LEGS],
    /// Current limb (non-trunk) mass scale.
    pub limb_mass_scale: f64,
    /// Current added trunk mass (kg).
    pub trunk_added_mass: f64,
}

/// One rapier world with N robots.
pub struct Sim {
    /// The rapier world (bodies, colliders, joints, pipeline, parameters).
    pub world: PhysicsWorld,
    /// Settings the world was built from.
    pub config: SimConfig,
    /// Robot description shared by all robots.
    pub model: Arc<RobotModel>,
    /// The robots.
    pub robots: Vec<SimRobot>,
    /// Ground collider.
    pub ground: ColliderHandle,
    /// Steps taken.
    pub steps: u64,
}

/// Collision groups of robot colliders.
pub const ROBOT_GROUPS: InteractionGroups =
    InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And);
/// Collision groups of the ground.
pub const GROUND_GROUPS: InteractionGroups =
    InteractionGroups::new(Group::GROUP_1, Group::GROUP_2, InteractionTestMode::And);

pub(super) fn v3(a: [f64; 3]) -> Vec3 {
    Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32)
}
pub(super) fn a3(v: Vec3) -> [f64; 3] {
    [v.x as f64, v.y as f64, v.z as f64]
}

impl Sim {
    /// A world holding `n_robots` copies of `model`, each standing at the grid origin at
    /// height 0.4 m with zero joint angles (use [`Sim::reset_robot`] to place them).
    pub fn new(model: Arc<RobotModel>, config: SimConfig, n_robots: usize) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vec3::new(0.0, 0.0, -config.gravity as f32);
        world.integration_parameters = config.integration_parameters();
        let ground = match config.ground {
            GroundShape::HalfSpace => ColliderBuilder::new(SharedShape::halfspace(Vec3::Z)),
            GroundShape::Cuboid { half_extent } => {
                let h = half_extent as f32;
                ColliderBuilder::cuboid(h, h, 0.5).translation(Vec3::new(0.0, 0.0, -0.5))
            }
        }
        .friction(config.ground_friction as f32)
        .friction_combine_rule(CoefficientCombineRule::Multiply)
        .collision_groups(GROUND_GROUPS)
        .build();
        let ground = world.colliders.insert(ground);
        let mut sim = Self {
            world,
            config,
            model,
            robots: Vec::with_capacity(n_robots),
            ground,
            steps: 0,
        };
        for _ in 0..n_robots {
            sim.add_robot();
        }
        sim
    }

    /// Adds one more robot at the next grid origin; returns its index.
    pub fn add_robot(&mut self) -> usize {
        let i = self.robots.len();
        let cols = 8;
        let s = self.config.robot_spacing;
        let origin = [(i % cols) as f64 * s, (i / cols) as f64 * s, 0.0];
        let base = Pose::from_translation(v3([origin[0], origin[1], 0.4]));
        let handles = self.model.insert(
            &mut self.world,
            self.config.joint_model,
            base,
            ROBOT_GROUPS,
            self.config.joint_limits,
        );
        for cs in &handles.colliders {
            for &c in cs {
                self.world.colliders[c].set_friction(self.config.body_friction as f32);
            }
        }
        for &b in &handles.bodies {
            self.world.bodies[b].enable_gyroscopic_forces(self.config.gyroscopic);
        }
        let mu = self.config.foot_friction;
        self.robots.push(SimRobot {
            handles,
            origin,
            torques: [0.0; NUM_JOINTS],
            foot_friction: [mu; NUM_LEGS],
            limb_mass_scale: 1.0,
            trunk_added_mass: 0.0,
        });
        self.set_foot_friction(i, [mu; NUM_LEGS]);
        i
    }

    /// Number of robots.
    pub fn num_robots(&self) -> usize {
        self.robots.len()
    }

    /// Time step (s).
    pub fn dt(&self) -> f64 {
        self.world.integration_parameters.dt as f64
    }

    /// Sets the joint torques (SDK order, N·m) applied at every following step.
    pub fn set_joint_torques(&mut self, robot: usize, tau: &[f64; NUM_JOINTS]) {
        self.robots[robot].torques = *tau;
    }

    /// Advances the world by one step, applying every robot's joint torques.
    pub fn step(&mut self) {
        for r in &self.robots {
            let h = &r.handles;
            for &b in &h.bodies {
                let rb = &mut self.world.bodies[b];
                rb.reset_torques(false);
            }
            for (j, &tau) in h.joints.iter().zip(&r.torques) {
                if tau == 0.0 {
                    continue;
                }
                let axis = self.world.bodies[j.child].rotation() * j.axis_child;
                let t = axis * tau as f32;
                self.world.bodies[j.child].add_torque(t, false);
                self.world.bodies[j.parent].add_torque(-t, false);
            }
        }
        self.world.step();
        self.steps += 1;
    }
    /// Body handles of a robot.
    pub fn bodies(&self, robot: usize) -> &[RigidBodyHandle] {
        &self.robots[robot].handles.bodies
    }
}

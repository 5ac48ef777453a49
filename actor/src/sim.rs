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

use std::sync::Arc;

use deploy::model::{NUM_JOINTS, NUM_LEGS};
use rapier3d::dynamics::{
    CoefficientCombineRule, FrictionModel, IntegrationParameters, RigidBody, RigidBodyHandle,
    RigidBodyType,
};
use rapier3d::geometry::{
    ColliderBuilder, ColliderHandle, Group, InteractionGroups, InteractionTestMode, SharedShape,
};
use rapier3d::glamx::{Quat, Vec3};
use rapier3d::math::Pose;
use rapier3d::pipeline::PhysicsWorld;

use crate::robot::{mprops_with, JointModel, RobotHandles, RobotModel};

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

fn v3(a: [f64; 3]) -> Vec3 {
    Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32)
}
fn a3(v: Vec3) -> [f64; 3] {
    [v.x as f64, v.y as f64, v.z as f64]
}

/// Angle of a hinge (about the joint frame's X axis) from the two body rotations, on the
/// branch centred on the middle of the joint range.
fn hinge_angle(r1: Quat, f1: Quat, r2: Quat, f2: Quat, centre: f64) -> f64 {
    let rel = (r1 * f1).inverse() * (r2 * f2);
    let a = 2.0 * (rel.x as f64).atan2(rel.w as f64);
    let two_pi = std::f64::consts::TAU;
    a - two_pi * ((a - centre) / two_pi).round()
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

    /// Joint angles and velocities in SDK order.
    pub fn joint_state(&self, robot: usize) -> ([f64; NUM_JOINTS], [f64; NUM_JOINTS]) {
        let h = &self.robots[robot].handles;
        let mut q = [0.0; NUM_JOINTS];
        let mut qd = [0.0; NUM_JOINTS];
        for (k, j) in h.joints.iter().enumerate() {
            if let Some(mh) = j.multibody {
                if let Some((mb, link)) = self.world.multibody_joints.get(mh) {
                    if let Some(l) = mb.link(link) {
                        q[k] = l.joint().coords()[3] as f64;
                        qd[k] = mb.joint_velocity(l)[0] as f64;
                    }
                }
            } else {
                let p = &self.world.bodies[j.parent];
                let c = &self.world.bodies[j.child];
                let centre = 0.5 * (j.limits.0 + j.limits.1);
                q[k] = hinge_angle(
                    *p.rotation(),
                    j.frame1.rotation,
                    *c.rotation(),
                    j.frame2.rotation,
                    centre,
                );
                let axis = c.rotation() * j.axis_child;
                qd[k] = ((c.angvel() - p.angvel()).dot(axis)) as f64;
            }
        }
        (q, qd)
    }

    /// Ground contact force on collider `c` (world frame, N), if touching.
    pub fn ground_force(&self, c: ColliderHandle) -> [f64; 3] {
        let Some(pair) = self.world.narrow_phase.contact_pair(c, self.ground) else {
            return [0.0; 3];
        };
        let imp = pair.total_impulse();
        // The manifold normal points from collider1 to collider2; the impulse pushes
        // collider2 along it.
        let sign = if pair.collider2 == c { 1.0 } else { -1.0 };
        let f = imp * (sign / self.world.integration_parameters.dt);
        a3(f)
    }

    fn touching(&self, c: Option<ColliderHandle>) -> bool {
        c.is_some_and(|c| {
            let f = self.ground_force(c);
            (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt() > self.config.contact_force_threshold
        })
    }

    /// Full state of one robot.
    pub fn robot_state(&self, robot: usize) -> RobotState {
        let r = &self.robots[robot];
        let h = &r.handles;
        let tb = &self.world.bodies[h.trunk];
        let pos = tb.translation();
        let rot = *tb.rotation();
        let w = tb.angvel();
        // rapier's linvel is the COM velocity: move it to the trunk origin.
        let v = tb.linvel() + w.cross(pos - tb.center_of_mass());
        let inv = rot.inverse();
        let (joint_pos, joint_vel) = self.joint_state(robot);
        let mut foot_force = [[0.0; 3]; NUM_LEGS];
        let mut foot_contact = [false; NUM_LEGS];
        for leg in 0..NUM_LEGS {
            let f = self.ground_force(h.feet[leg]);
            foot_force[leg] = f;
            foot_contact[leg] = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt()
                > self.config.contact_force_threshold;
        }
        RobotState {
            base_pos: [
                pos.x as f64 - r.origin[0],
                pos.y as f64 - r.origin[1],
                pos.z as f64 - r.origin[2],
            ],
            base_quat: [rot.w as f64, rot.x as f64, rot.y as f64, rot.z as f64],
            base_lin_vel: a3(inv * v),
            base_ang_vel: a3(inv * w),
            joint_pos,
            joint_vel,
            foot_contact,
            foot_force,
            trunk_contact: h.trunk_colliders.iter().any(|&c| self.touching(Some(c))),
            thigh_contact: std::array::from_fn(|l| self.touching(h.thighs[l])),
            calf_contact: std::array::from_fn(|l| self.touching(h.calves[l])),
        }
    }

    /// World position of a foot centre (m, relative to the robot's origin).
    pub fn foot_position(&self, robot: usize, leg: usize) -> [f64; 3] {
        let r = &self.robots[robot];
        // From the body pose (collider poses are only synchronised by the next step).
        let c = &self.world.colliders[r.handles.feet[leg]];
        let local = c.position_wrt_parent().copied().unwrap_or(Pose::IDENTITY);
        let body = c
            .parent()
            .map_or(Pose::IDENTITY, |b| *self.world.bodies[b].position());
        let p = (body * local).translation;
        [
            p.x as f64 - r.origin[0],
            p.y as f64 - r.origin[1],
            p.z as f64 - r.origin[2],
        ]
    }

    /// Teleports a robot: trunk at `base`, joints at `q` with velocities `qd`, zero base
    /// velocity, every link at its forward-kinematics pose. Also clears its torques.
    pub fn reset_robot(
        &mut self,
        robot: usize,
        base: &BasePose,
        q: &[f64; NUM_JOINTS],
        qd: &[f64; NUM_JOINTS],
    ) {
        let origin = self.robots[robot].origin;
        let pos = [
            base.pos[0] + origin[0],
            base.pos[1] + origin[1],
            base.pos[2] + origin[2],
        ];
        let b = base.quat;
        let rot = Quat::from_xyzw(b[1] as f32, b[2] as f32, b[3] as f32, b[0] as f32).normalize();
        let base_pose = Pose::from_parts(v3(pos), rot);
        let model = self.model.clone();
        let poses = model.link_poses(base_pose, q);
        self.robots[robot].torques = [0.0; NUM_JOINTS];
        let h = self.robots[robot].handles.clone();
        // Link velocities from joint velocities (base at rest), root to leaves.
        let n = h.bodies.len();
        let mut omega = vec![Vec3::ZERO; n];
        let mut vcom = vec![Vec3::ZERO; n];
        let com = |i: usize| poses[i] * model.mass_props[i].local_com;
        for (ji, j) in model.joints.iter().enumerate() {
            let (p, c) = (j.link1, j.link2);
            let rate = model
                .actuated
                .iter()
                .position(|a| a.joint == ji)
                .map_or(0.0, |a| qd[a] as f32);
            let axis = poses[c].rotation
                * model
                    .actuated
                    .iter()
                    .find(|a| a.joint == ji)
                    .map_or(Vec3::X, |a| a.axis_child);
            let anchor = poses[c] * j.joint.local_frame2.translation;
            omega[c] = omega[p] + axis * rate;
            vcom[c] =
                vcom[p] + omega[p].cross(com(c) - com(p)) + (axis * rate).cross(com(c) - anchor);
        }
        for i in 0..n {
            let rb: &mut RigidBody = &mut self.world.bodies[h.bodies[i]];
            rb.set_position(poses[i], true);
            rb.set_linvel(vcom[i], true);
            rb.set_angvel(omega[i], true);
            rb.reset_forces(false);
            rb.reset_torques(false);
        }
        if h.joint_model == JointModel::Multibody {
            let w = &mut self.world;
            let Some(root) = w.multibody_joints.rigid_body_link(h.trunk).copied() else {
                return;
            };
            let ids: [Option<usize>; NUM_JOINTS] = std::array::from_fn(|k| {
                w.multibody_joints
                    .rigid_body_link(h.joints[k].child)
                    .map(|l| l.id)
            });
            let Some(mb) = w.multibody_joints.get_multibody_mut(root.multibody) else {
                return;
            };
            let mut assembly = [None; NUM_JOINTS];
            for k in 0..NUM_JOINTS {
                if let Some(l) = ids[k].and_then(|id| mb.link_mut(id)) {
                    let cur = l.joint.coords()[3];
                    l.joint.apply_displacement(&[q[k] as f32 - cur]);
                    assembly[k] = Some(l.assembly_id());
                }
            }
            let mut gv = mb.generalized_velocity_mut();
            gv.fill(0.0);
            for k in 0..NUM_JOINTS {
                if let Some(a) = assembly[k] {
                    gv[a] = qd[k] as f32;
                }
            }
            mb.forward_kinematics(&w.bodies, true);
            mb.update_rigid_bodies(&mut w.bodies, true);
        }
    }

    /// Fixes the trunk in space (`true`) or releases it (`false`).
    pub fn set_base_fixed(&mut self, robot: usize, fixed: bool) {
        let t = self.robots[robot].handles.trunk;
        let ty = if fixed {
            RigidBodyType::Fixed
        } else {
            RigidBodyType::Dynamic
        };
        self.world.bodies[t].set_body_type(ty, true);
    }

    /// Sets the friction coefficient of each foot (FR, FL, RR, RL).
    pub fn set_foot_friction(&mut self, robot: usize, mu: [f64; NUM_LEGS]) {
        let r = &mut self.robots[robot];
        r.foot_friction = mu;
        for (leg, &c) in r.handles.feet.iter().enumerate() {
            self.world.colliders[c].set_friction(mu[leg] as f32);
        }
    }

    /// Effective foot–ground friction coefficients read back from the colliders.
    pub fn foot_friction(&self, robot: usize) -> [f64; NUM_LEGS] {
        let g = self.world.colliders[self.ground].friction() as f64;
        self.robots[robot]
            .handles
            .feet
            .map(|c| self.world.colliders[c].friction() as f64 * g)
    }

    /// Sets the ground friction coefficient (all robots).
    pub fn set_ground_friction(&mut self, mu: f64) {
        self.world.colliders[self.ground].set_friction(mu as f32);
    }

    fn apply_mass(&mut self, robot: usize) {
        let r = &self.robots[robot];
        let model = &self.model;
        for (i, &b) in r.handles.bodies.iter().enumerate() {
            let is_root = i == model.root;
            let arm = match r.handles.joint_model {
                JointModel::Impulse => model
                    .actuated
                    .iter()
                    .find(|a| a.child == i)
                    .map(|a| (model.armature, a.axis_child)),
                JointModel::Multibody => None,
            };
            let (scale, extra) = if is_root {
                (1.0, r.trunk_added_mass)
            } else {
                (r.limb_mass_scale, 0.0)
            };
            let mp = mprops_with(&model.mass_props[i], scale, extra, arm);
            self.world.bodies[b].set_additional_mass_properties(mp, true);
        }
    }

    /// Scales the mass and inertia of every non-trunk link relative to nominal.
    pub fn set_limb_mass_scale(&mut self, robot: usize, scale: f64) {
        self.robots[robot].limb_mass_scale = scale;
        self.apply_mass(robot);
    }

    /// Adds `kg` to the trunk at its centre of mass (relative to nominal; 0 removes it).
    pub fn set_trunk_added_mass(&mut self, robot: usize, kg: f64) {
        self.robots[robot].trunk_added_mass = kg;
        self.apply_mass(robot);
    }

    /// Masses of the robot's bodies as rapier holds them (kg; updated by the next step).
    pub fn body_masses(&self, robot: usize) -> Vec<f64> {
        self.robots[robot]
            .handles
            .bodies
            .iter()
            .map(|&b| self.world.bodies[b].mass() as f64)
            .collect()
    }

    /// Changes the velocity of every link of the robot by `dv` (world frame, m/s): a push.
    pub fn push(&mut self, robot: usize, dv: [f64; 3]) {
        let h = self.robots[robot].handles.clone();
        let d = v3(dv);
        for &b in &h.bodies {
            let rb = &mut self.world.bodies[b];
            let v = rb.linvel();
            rb.set_linvel(v + d, true);
        }
        if h.joint_model == JointModel::Multibody {
            let w = &mut self.world;
            if let Some(l) = w.multibody_joints.rigid_body_link(h.trunk).copied() {
                if let Some(mb) = w.multibody_joints.get_multibody_mut(l.multibody) {
                    if mb.ndofs() >= 6 + NUM_JOINTS {
                        let mut gv = mb.generalized_velocity_mut();
                        for k in 0..3 {
                            gv[k] += d[k];
                        }
                    }
                }
            }
        }
    }

    /// Mechanical energy of a robot (J): link kinetic energy (translation + rotation,
    /// armature included) + potential energy m g z.
    pub fn mechanical_energy(&self, robot: usize) -> f64 {
        let h = &self.robots[robot].handles;
        let g = self.config.gravity;
        let mut e = 0.0;
        for &b in &h.bodies {
            let rb = &self.world.bodies[b];
            if !rb.is_dynamic() {
                continue;
            }
            let m = rb.mass() as f64;
            let v = rb.linvel();
            let w = rb.angvel();
            let mp = &rb.mass_properties().local_mprops;
            let wl = (rb.rotation() * mp.principal_inertia_local_frame).inverse() * w;
            let ip = mp.principal_inertia();
            let rot_ke =
                0.5 * (ip.x * wl.x * wl.x + ip.y * wl.y * wl.y + ip.z * wl.z * wl.z) as f64;
            e +=
                0.5 * m * v.length_squared() as f64 + rot_ke + m * g * rb.center_of_mass().z as f64;
        }
        if h.joint_model == JointModel::Multibody {
            let (_, qd) = self.joint_state(robot);
            e += qd
                .iter()
                .map(|v| 0.5 * self.model.armature * v * v)
                .sum::<f64>();
        }
        e
    }

    /// Largest joint anchor separation of a robot (m): 0 for exact joints.
    pub fn max_anchor_error(&self, robot: usize) -> f64 {
        let h = &self.robots[robot].handles;
        h.joints
            .iter()
            .map(|j| {
                let p = self.world.bodies[j.parent].position() * j.frame1.translation;
                let c = self.world.bodies[j.child].position() * j.frame2.translation;
                (p - c).length() as f64
            })
            .fold(0.0, f64::max)
    }

    /// Body handles of a robot.
    pub fn bodies(&self, robot: usize) -> &[RigidBodyHandle] {
        &self.robots[robot].handles.bodies
    }
}

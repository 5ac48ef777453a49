//! Domain-randomization hooks: foot and ground friction, link masses, velocity pushes.

use deploy::model::{NUM_JOINTS, NUM_LEGS};

use super::world::v3;
use super::Sim;
use crate::robot::{mprops_with, JointModel};

impl Sim {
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
}

//! Inserting a model into a rapier world, and the handles of the inserted robot.

use deploy::model::{NUM_JOINTS, NUM_LEGS};
use rapier3d::dynamics::{
    ImpulseJointHandle, JointAxesMask, MultibodyJointHandle, RigidBodyHandle,
};
use rapier3d::geometry::{ColliderHandle, InteractionGroups};
use rapier3d::glamx::Vec3;
use rapier3d::math::Pose;
use rapier3d::pipeline::PhysicsWorld;
use rapier3d_urdf::{UrdfMultibodyOptions, UrdfRobot};

use super::mass::mprops_with;
use super::{ColliderRef, JointModel, RobotModel};

impl RobotModel {
    /// Inserts one robot into `world` at the zero-angle pose `base` (call
    /// [`crate::sim::Sim::reset_robot`] or set joint coordinates afterwards).
    ///
    /// `groups` is applied to every collider; `limits` `false` removes the joint limits.
    pub fn insert(
        &self,
        world: &mut PhysicsWorld,
        joint_model: JointModel,
        base: Pose,
        groups: InteractionGroups,
        limits: bool,
    ) -> RobotHandles {
        let poses = self.link_poses(base, &[0.0; NUM_JOINTS]);
        let mut links = self.links.clone();
        for (i, l) in links.iter_mut().enumerate() {
            l.body.set_position(poses[i], false);
            let arm = match joint_model {
                JointModel::Impulse => self
                    .actuated
                    .iter()
                    .find(|a| a.child == i)
                    .map(|a| (self.armature, a.axis_child)),
                JointModel::Multibody => None,
            };
            l.body.set_additional_mass_properties(
                mprops_with(&self.mass_props[i], 1.0, 0.0, arm),
                false,
            );
            for c in &mut l.colliders {
                c.collider.set_collision_groups(groups);
            }
        }
        let mut joints = self.joints.clone();
        if !limits {
            for j in &mut joints {
                j.joint.limit_axes = JointAxesMask::empty();
            }
        }
        let ur = UrdfRobot { links, joints };
        let w = world;
        let (bodies, colliders, impulse, multibody): (Vec<_>, Vec<_>, Vec<_>, Vec<_>) =
            match joint_model {
                JointModel::Impulse => {
                    let h = ur.insert_using_impulse_joints(
                        &mut w.bodies,
                        &mut w.colliders,
                        &mut w.impulse_joints,
                    );
                    (
                        h.links.iter().map(|l| l.body).collect(),
                        h.links
                            .iter()
                            .map(|l| l.colliders.iter().map(|c| c.handle).collect())
                            .collect(),
                        h.joints.iter().map(|j| Some(j.joint)).collect(),
                        vec![None; h.joints.len()],
                    )
                }
                JointModel::Multibody => {
                    let h = ur.insert_using_multibody_joints(
                        &mut w.bodies,
                        &mut w.colliders,
                        &mut w.multibody_joints,
                        UrdfMultibodyOptions::DISABLE_SELF_CONTACTS,
                    );
                    (
                        h.links.iter().map(|l| l.body).collect(),
                        h.links
                            .iter()
                            .map(|l| l.colliders.iter().map(|c| c.handle).collect())
                            .collect(),
                        vec![None; h.joints.len()],
                        h.joints.iter().map(|j| j.joint).collect(),
                    )
                }
            };
        let colliders: Vec<Vec<ColliderHandle>> = colliders;
        let cref = |c: ColliderRef| colliders[c.link][c.collider];
        let joints = std::array::from_fn(|k| {
            let a = &self.actuated[k];
            JointHandles {
                parent: bodies[a.parent],
                child: bodies[a.child],
                axis_child: a.axis_child,
                frame1: self.joints[a.joint].joint.local_frame1,
                frame2: self.joints[a.joint].joint.local_frame2,
                impulse: impulse[a.joint],
                multibody: multibody[a.joint],
                limits: a.limits,
            }
        });
        if joint_model == JointModel::Multibody {
            // Armature: rapier's own per-DoF reflected inertia; no hidden damping.
            for j in &joints {
                let j: &JointHandles = j;
                if let Some(h) = j.multibody {
                    if let Some((mb, link)) = w.multibody_joints.get_mut(h) {
                        let id = mb.link(link).map(|l| l.assembly_id());
                        if let Some(id) = id {
                            mb.armature_mut()[id] = self.armature as f32;
                        }
                        // rapier gives every angular DoF (the free root's too) a default
                        // damping of 0.1 N·m·s/rad; the model has none (impulse joints
                        // have none either).
                        mb.damping_mut().fill(0.0);
                    }
                }
            }
        }
        RobotHandles {
            joint_model,
            trunk: bodies[self.root],
            feet: self.feet.map(cref),
            thighs: self.thighs.map(|c| c.map(cref)),
            calves: self.calves.map(|c| c.map(cref)),
            trunk_colliders: self
                .trunk_colliders
                .iter()
                .map(|&i| colliders[self.root][i])
                .collect(),
            bodies,
            colliders,
            joints,
        }
    }
}

/// Handles of one actuated joint inside a world.
#[derive(Debug, Clone, Copy)]
pub struct JointHandles {
    /// Parent body.
    pub parent: RigidBodyHandle,
    /// Child body.
    pub child: RigidBodyHandle,
    /// Joint axis in the child frame.
    pub axis_child: Vec3,
    /// Joint frame in the parent body.
    pub frame1: Pose,
    /// Joint frame in the child body.
    pub frame2: Pose,
    /// The impulse joint, when [`JointModel::Impulse`].
    pub impulse: Option<ImpulseJointHandle>,
    /// The multibody joint, when [`JointModel::Multibody`].
    pub multibody: Option<MultibodyJointHandle>,
    /// Position limits (rad), used to pick the angle branch.
    pub limits: (f64, f64),
}

/// Handles of one robot inside a world (plain data).
#[derive(Debug, Clone)]
pub struct RobotHandles {
    /// Joint formulation of this robot.
    pub joint_model: JointModel,
    /// Root (trunk) body.
    pub trunk: RigidBodyHandle,
    /// All bodies, indexed like [`RobotModel::links`].
    pub bodies: Vec<RigidBodyHandle>,
    /// All colliders per body.
    pub colliders: Vec<Vec<ColliderHandle>>,
    /// Actuated joints in SDK order.
    pub joints: [JointHandles; NUM_JOINTS],
    /// Foot colliders (FR, FL, RR, RL).
    pub feet: [ColliderHandle; NUM_LEGS],
    /// Thigh colliders.
    pub thighs: [Option<ColliderHandle>; NUM_LEGS],
    /// Calf colliders.
    pub calves: [Option<ColliderHandle>; NUM_LEGS],
    /// Trunk colliders.
    pub trunk_colliders: Vec<ColliderHandle>,
}

//! Placing robots: teleporting to a pose with joint velocities, fixing the base.

use deploy::model::NUM_JOINTS;
use rapier3d::dynamics::{RigidBody, RigidBodyType};
use rapier3d::glamx::{Quat, Vec3};
use rapier3d::math::Pose;

use super::world::v3;
use super::{BasePose, Sim};
use crate::robot::JointModel;

impl Sim {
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
}

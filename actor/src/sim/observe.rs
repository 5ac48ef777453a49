//! Reading robots out of the world: joint state, ground contacts, base state, energy.

use deploy::model::{NUM_JOINTS, NUM_LEGS};
use rapier3d::geometry::ColliderHandle;
use rapier3d::glamx::Quat;
use rapier3d::math::Pose;

use super::world::a3;
use super::{RobotState, Sim};
use crate::robot::JointModel;

/// Angle of a hinge (about the joint frame's X axis) from the two body rotations, on the
/// branch centred on the middle of the joint range.
fn hinge_angle(r1: Quat, f1: Quat, r2: Quat, f2: Quat, centre: f64) -> f64 {
    let rel = (r1 * f1).inverse() * (r2 * f2);
    let a = 2.0 * (rel.x as f64).atan2(rel.w as f64);
    let two_pi = std::f64::consts::TAU;
    a - two_pi * ((a - centre) / two_pi).round()
}

impl Sim {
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
}

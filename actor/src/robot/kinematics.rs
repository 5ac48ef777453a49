//! Forward kinematics of the link bodies, used to place every link at a consistent pose.

use deploy::model::NUM_JOINTS;
use rapier3d::dynamics::GenericJoint;
use rapier3d::glamx::{Quat, Vec3};
use rapier3d::math::Pose;

use super::RobotModel;

impl RobotModel {
    /// Body poses (root frame = `base`) for the given actuated joint angles; other joints at 0.
    pub fn link_poses(&self, base: Pose, q: &[f64; NUM_JOINTS]) -> Vec<Pose> {
        let mut poses = vec![Pose::IDENTITY; self.links.len()];
        poses[self.root] = base;
        for (ji, j) in self.joints.iter().enumerate() {
            let angle = self
                .actuated
                .iter()
                .position(|a| a.joint == ji)
                .map_or(0.0, |a| q[a] as f32);
            poses[j.link2] = joint_child_pose(&j.joint, &poses[j.link1], angle);
        }
        poses
    }
}

/// Pose of a joint's child body given the parent pose and the joint angle about the
/// joint frame's X axis.
pub fn joint_child_pose(j: &GenericJoint, parent: &Pose, angle: f32) -> Pose {
    let rot = Pose::from_rotation(Quat::from_axis_angle(Vec3::X, angle));
    *parent * j.local_frame1 * rot * j.local_frame2.inverse()
}

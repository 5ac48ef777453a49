//! URDF to [`RobotModel`]: fixed-link merging, root-to-leaves joints, joints and feet by name.

use std::path::Path;

use deploy::model::{NUM_JOINTS, NUM_LEGS};
use rapier3d::dynamics::{MassProperties, RigidBodyBuilder};
use rapier3d::glamx::{Quat, Vec3};
use rapier3d::math::Pose;
use rapier3d_urdf::{urdf_rs, UrdfJoint, UrdfLink, UrdfLoaderOptions, UrdfRobot};

use super::mass::inertial_mprops;
use super::{
    default_a1_urdf_path, ColliderRef, ModelJoint, RobotError, RobotModel, RobotModelOptions,
};

fn load_err(path: &Path, e: impl std::fmt::Display) -> RobotError {
    RobotError::Load {
        path: path.display().to_string(),
        msg: e.to_string(),
    }
}

pub(super) fn urdf_pose(o: &urdf_rs::Pose) -> Pose {
    Pose::from_parts(
        Vec3::new(o.xyz[0] as f32, o.xyz[1] as f32, o.xyz[2] as f32),
        Quat::from_euler(
            rapier3d::glamx::EulerRot::ZYX,
            o.rpy[2] as f32,
            o.rpy[1] as f32,
            o.rpy[0] as f32,
        ),
    )
}

impl RobotModel {
    /// Loads the URDF at `path` with default options (Unitree naming, armature 0.01).
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Self, RobotError> {
        Self::from_urdf_file_with(path, &RobotModelOptions::default())
    }

    /// The A1 description shipped with the project (`configs/robots/a1.urdf`).
    pub fn a1() -> Result<Self, RobotError> {
        Self::from_urdf_file(default_a1_urdf_path())
    }

    /// Loads the URDF at `path`.
    pub fn from_urdf_file_with(
        path: impl AsRef<Path>,
        opts: &RobotModelOptions,
    ) -> Result<Self, RobotError> {
        let path = path.as_ref();
        let loader = UrdfLoaderOptions {
            create_colliders_from_collision_shapes: true,
            create_colliders_from_visual_shapes: false,
            apply_imported_mass_props: true,
            enable_joint_collisions: false,
            make_roots_fixed: false,
            rigid_body_blueprint: RigidBodyBuilder::dynamic().can_sleep(false),
            squeeze_empty_fixed_links: true,
            ..Default::default()
        };
        let (urdf_robot, robot) =
            UrdfRobot::from_file(path, loader, None).map_err(|e| load_err(path, e))?;
        Self::from_parts(urdf_robot, robot, opts)
    }

    fn from_parts(
        ur: UrdfRobot,
        robot: urdf_rs::Robot,
        opts: &RobotModelOptions,
    ) -> Result<Self, RobotError> {
        let n = ur.links.len();
        let link_name = |i: usize| robot.links[ur.links[i].urdf_link_index].name.clone();
        // Parent of each body and whether that joint is fixed.
        let mut parent: Vec<Option<(usize, bool)>> = vec![None; n];
        for j in &ur.joints {
            let fixed =
                robot.joints[j.source_urdf_joint_index()].joint_type == urdf_rs::JointType::Fixed;
            parent[j.link2] = Some((j.link1, fixed));
        }
        let roots: Vec<usize> = (0..n).filter(|&i| parent[i].is_none()).collect();
        if roots.len() != 1 {
            return Err(RobotError::Unsupported(format!(
                "expected one root link, found {}",
                roots.len()
            )));
        }
        // Body each link is merged into.
        let target = |mut i: usize| {
            if opts.merge_fixed_links {
                while let Some((p, true)) = parent[i] {
                    i = p;
                }
            }
            i
        };
        let targets: Vec<usize> = (0..n).map(target).collect();
        let kept: Vec<usize> = (0..n).filter(|&i| targets[i] == i).collect();
        let new_index = |i: usize| kept.iter().position(|&k| k == i).unwrap_or(usize::MAX);

        let mut links: Vec<UrdfLink> = Vec::with_capacity(kept.len());
        let mut link_names = Vec::with_capacity(kept.len());
        let mut mass_props = Vec::with_capacity(kept.len());
        // (new body, collider index) for each collider of each original link.
        let mut collider_map: Vec<Vec<ColliderRef>> = vec![vec![]; n];
        for &k in &kept {
            let mut body_link = ur.links[k].clone();
            body_link.colliders.clear();
            let kpose = *ur.links[k].body.position();
            let mut mp = MassProperties::default();
            let mut names = vec![];
            let ni = links.len();
            for i in (0..n).filter(|&i| targets[i] == k) {
                let rel = kpose.inverse() * *ur.links[i].body.position();
                names.push(link_name(i));
                mp += inertial_mprops(&robot.links[ur.links[i].urdf_link_index].inertial)
                    .transform_by(&rel);
                for c in &ur.links[i].colliders {
                    let mut c = c.clone();
                    let p = rel * *c.collider.position();
                    c.collider.set_position(p);
                    collider_map[i].push(ColliderRef {
                        link: ni,
                        collider: body_link.colliders.len(),
                    });
                    body_link.colliders.push(c);
                }
            }
            // The body's own link name first.
            names.sort_by_key(|s| *s != link_name(k));
            body_link.body.set_additional_mass_properties(mp, false);
            links.push(body_link);
            link_names.push(names);
            mass_props.push(mp);
        }

        // Joints: keep the moving ones (or all if not merging), re-parented.
        let mut joints: Vec<UrdfJoint> = vec![];
        for j in &ur.joints {
            if targets[j.link2] != j.link2 {
                continue; // merged fixed joint
            }
            let p_old = j.link1;
            let p_new = targets[p_old];
            let mut jj = j.clone();
            if p_new != p_old {
                let rel =
                    ur.links[p_new].body.position().inverse() * *ur.links[p_old].body.position();
                jj.joint.local_frame1 = rel * jj.joint.local_frame1;
            }
            jj.link1 = new_index(p_new);
            jj.link2 = new_index(j.link2);
            joints.push(jj);
        }
        // Root-to-leaves order.
        let root = new_index(roots[0]);
        let mut ordered = vec![];
        let mut frontier = vec![root];
        while let Some(b) = frontier.pop() {
            for (i, j) in joints.iter().enumerate() {
                if j.link1 == b {
                    ordered.push(i);
                    frontier.push(j.link2);
                }
            }
        }
        let joints: Vec<UrdfJoint> = ordered.into_iter().map(|i| joints[i].clone()).collect();

        // Actuated joints by name.
        let mut actuated = Vec::with_capacity(NUM_JOINTS);
        for name in &opts.joint_names {
            let ui = robot
                .joints
                .iter()
                .position(|j| &j.name == name)
                .ok_or_else(|| RobotError::Missing {
                    kind: "joint",
                    name: name.clone(),
                })?;
            let uj = &robot.joints[ui];
            if uj.joint_type != urdf_rs::JointType::Revolute
                && uj.joint_type != urdf_rs::JointType::Continuous
            {
                return Err(RobotError::Unsupported(format!("{name} is not revolute")));
            }
            let ji = joints
                .iter()
                .position(|j| j.source_urdf_joint_index() == ui)
                .ok_or_else(|| RobotError::Missing {
                    kind: "joint",
                    name: name.clone(),
                })?;
            let j = &joints[ji];
            // The loader maps the hinge axis to the joint frame's X axis.
            let axis_child = (j.joint.local_frame2.rotation * Vec3::X).normalize();
            actuated.push(ModelJoint {
                name: name.clone(),
                joint: ji,
                parent: j.link1,
                child: j.link2,
                axis_child,
                limits: (uj.limit.lower, uj.limit.upper),
                effort: uj.limit.effort,
                velocity: uj.limit.velocity,
            });
        }

        let find_link = |name: &str| -> Result<usize, RobotError> {
            (0..n)
                .find(|&i| link_name(i) == name)
                .ok_or_else(|| RobotError::Missing {
                    kind: "link",
                    name: name.to_string(),
                })
        };
        let first_collider = |name: &str| -> Result<Option<ColliderRef>, RobotError> {
            Ok(collider_map[find_link(name)?].first().copied())
        };
        let mut feet = [ColliderRef {
            link: 0,
            collider: 0,
        }; NUM_LEGS];
        let mut foot_radius = [0.0; NUM_LEGS];
        let mut thighs = [None; NUM_LEGS];
        let mut calves = [None; NUM_LEGS];
        for leg in 0..NUM_LEGS {
            let f = first_collider(&opts.foot_links[leg])?.ok_or_else(|| {
                RobotError::Unsupported(format!("{} has no collider", opts.foot_links[leg]))
            })?;
            let shape = links[f.link].colliders[f.collider].collider.shape();
            foot_radius[leg] = shape
                .as_ball()
                .map(|b| b.radius as f64)
                .ok_or_else(|| RobotError::Unsupported("foot collider is not a sphere".into()))?;
            feet[leg] = f;
            thighs[leg] = first_collider(&opts.thigh_links[leg])?;
            calves[leg] = first_collider(&opts.calf_links[leg])?;
        }
        let trunk_colliders = (0..links[root].colliders.len()).collect();

        Ok(Self {
            name: robot.name.clone(),
            urdf: robot,
            links,
            link_names,
            joints,
            mass_props,
            root,
            actuated,
            feet,
            foot_radius,
            thighs,
            calves,
            trunk_colliders,
            armature: opts.armature,
        })
    }

    /// Total mass of all links (kg).
    pub fn total_mass(&self) -> f64 {
        self.mass_props.iter().map(|m| m.mass() as f64).sum()
    }
}

//! Robot description: a URDF file loaded with `rapier3d-urdf` into a reusable template
//! ([`RobotModel`]) that can be inserted any number of times into a rapier world
//! ([`RobotModel::insert`]), with impulse joints or reduced-coordinate multibody joints
//! ([`JointModel`]).
//!
//! What this module adds on top of `rapier3d-urdf`:
//! - **Fixed links are merged into their parents** (foot → calf, imu → trunk), colliders
//!   and inertia included, so a robot is 13 bodies and 12 joints instead of 18 and 17.
//! - **Joint order by name**: the 12 actuated joints are found by name
//!   (`FR_hip_joint`, …, in Unitree SDK order, [`deploy::model::JOINT_NAMES`]), so another
//!   quadruped with the same naming is a different file, not different code.
//! - **Armature** (reflected rotor inertia): multibody joints use rapier's own per-DoF
//!   armature (exact, MuJoCo's meaning). Impulse joints have none in rapier 0.36, so the
//!   armature is added to the child link's inertia tensor about the joint axis
//!   (`I_child += I_a · a aᵀ`). That gives the joint the right diagonal inertia; its error is
//!   that the extra inertia also reacts to the parent's rotation about the same axis
//!   (a rotor really spins at gear-ratio × the joint rate, so that coupling is ≈ I_a / N²).
//! - **Forward kinematics of the link bodies** ([`RobotModel::link_poses`]), used to teleport
//!   a robot with impulse joints so that every joint anchor is satisfied.
//!
//! The rapier types are glam-based (`Vec3`, `Quat`, `Pose`); f64 is used at the boundary.

use std::path::Path;

use deploy::model::{JOINT_NAMES, LEG_NAMES, NUM_JOINTS, NUM_LEGS};
use rapier3d::dynamics::{
    GenericJoint, ImpulseJointHandle, JointAxesMask, MassProperties, MultibodyJointHandle,
    RigidBodyBuilder, RigidBodyHandle,
};
use rapier3d::geometry::{ColliderHandle, InteractionGroups};
use rapier3d::glamx::{Mat3, Quat, Vec3};
use rapier3d::math::Pose;
use rapier3d::pipeline::PhysicsWorld;
use rapier3d_urdf::{
    urdf_rs, UrdfJoint, UrdfLink, UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot,
};

/// Errors while loading a robot description.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// The URDF file could not be read or parsed.
    #[error("cannot load URDF {path}: {msg}")]
    Load {
        /// File that failed.
        path: String,
        /// Loader message.
        msg: String,
    },
    /// A link or joint the simulation needs is missing from the URDF.
    #[error("URDF has no {kind} named {name:?}")]
    Missing {
        /// "joint" or "link".
        kind: &'static str,
        /// The missing name.
        name: String,
    },
    /// The description has a shape the simulation does not support.
    #[error("unsupported URDF content: {0}")]
    Unsupported(String),
}

/// How the joints of a robot are simulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointModel {
    /// Maximal coordinates: every link is a free rigid body, joints are impulse constraints
    /// (fast, small anchor drift).
    #[default]
    Impulse,
    /// Reduced coordinates (Featherstone-style multibody): exact joints, slower.
    Multibody,
}

/// Options applied when a URDF becomes a [`RobotModel`].
#[derive(Debug, Clone)]
pub struct RobotModelOptions {
    /// Merge links attached by fixed joints into their parent body (default `true`).
    pub merge_fixed_links: bool,
    /// Reflected rotor inertia added to each actuated joint (kg·m², default 0.01 as
    /// MuJoCo menagerie / unitree_mujoco).
    pub armature: f64,
    /// Joint names in the order the simulation exposes them (default: Unitree SDK order,
    /// `<JOINT_NAMES[i]>_joint`).
    pub joint_names: [String; NUM_JOINTS],
    /// Names of the foot links (FR, FL, RR, RL).
    pub foot_links: [String; NUM_LEGS],
    /// Names of the thigh links (FR, FL, RR, RL).
    pub thigh_links: [String; NUM_LEGS],
    /// Names of the calf links (FR, FL, RR, RL).
    pub calf_links: [String; NUM_LEGS],
}

impl Default for RobotModelOptions {
    fn default() -> Self {
        Self {
            merge_fixed_links: true,
            armature: 0.01,
            joint_names: JOINT_NAMES.map(|n| format!("{n}_joint")),
            foot_links: LEG_NAMES.map(|l| format!("{l}_foot")),
            thigh_links: LEG_NAMES.map(|l| format!("{l}_thigh")),
            calf_links: LEG_NAMES.map(|l| format!("{l}_calf")),
        }
    }
}

/// One actuated joint of the model, in simulation (SDK) order.
#[derive(Debug, Clone)]
pub struct ModelJoint {
    /// URDF joint name.
    pub name: String,
    /// Index into [`RobotModel::joints`].
    pub joint: usize,
    /// Parent body index (into [`RobotModel::links`]).
    pub parent: usize,
    /// Child body index.
    pub child: usize,
    /// Joint axis in the child body frame (unit).
    pub axis_child: Vec3,
    /// Position limits (lower, upper), rad.
    pub limits: (f64, f64),
    /// Effort limit from the URDF (N·m).
    pub effort: f64,
    /// Velocity limit from the URDF (rad/s).
    pub velocity: f64,
}

/// A collider of the model, identified by body index and index in that body's collider list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ColliderRef {
    /// Body index (into [`RobotModel::links`]).
    pub link: usize,
    /// Index into that body's colliders.
    pub collider: usize,
}

/// A URDF robot prepared for insertion into rapier worlds (plain data).
#[derive(Debug, Clone)]
pub struct RobotModel {
    /// Robot name from the URDF.
    pub name: String,
    /// The parsed URDF (all links and joints, before merging).
    pub urdf: urdf_rs::Robot,
    /// Template bodies (at the zero-angle pose, root at the origin) and colliders.
    pub links: Vec<UrdfLink>,
    /// Names of the URDF links each body is made of (first = the body's own link).
    pub link_names: Vec<Vec<String>>,
    /// Template joints between bodies, ordered root to leaves.
    pub joints: Vec<UrdfJoint>,
    /// Nominal mass properties per body (merged links, no armature), in the body frame.
    pub mass_props: Vec<MassProperties>,
    /// Index of the root body (the trunk).
    pub root: usize,
    /// Actuated joints in simulation order.
    pub actuated: Vec<ModelJoint>,
    /// Foot colliders (FR, FL, RR, RL).
    pub feet: [ColliderRef; NUM_LEGS],
    /// Foot sphere radii (m).
    pub foot_radius: [f64; NUM_LEGS],
    /// Thigh colliders, if the thigh links have any.
    pub thighs: [Option<ColliderRef>; NUM_LEGS],
    /// Calf colliders, if any (other than the foot when merged).
    pub calves: [Option<ColliderRef>; NUM_LEGS],
    /// Colliders of the root body.
    pub trunk_colliders: Vec<usize>,
    /// Armature per actuated joint (kg·m²).
    pub armature: f64,
}

fn load_err(path: &Path, e: impl std::fmt::Display) -> RobotError {
    RobotError::Load {
        path: path.display().to_string(),
        msg: e.to_string(),
    }
}

fn urdf_pose(o: &urdf_rs::Pose) -> Pose {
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

fn inertial_mprops(i: &urdf_rs::Inertial) -> MassProperties {
    let o = urdf_pose(&i.origin);
    let t = &i.inertia;
    let m = Mat3::from_cols(
        Vec3::new(t.ixx as f32, t.ixy as f32, t.ixz as f32),
        Vec3::new(t.ixy as f32, t.iyy as f32, t.iyz as f32),
        Vec3::new(t.ixz as f32, t.iyz as f32, t.izz as f32),
    );
    // Inertia given in axes rotated by the origin's rpy: express it in the link axes.
    let r = Mat3::from_quat(o.rotation);
    let m = r * m * r.transpose();
    MassProperties::with_inertia_matrix(o.translation, i.mass.value as f32, m)
}

/// Mass properties with the inertia scaled and an extra `armature · a aᵀ` spin inertia.
pub(crate) fn mprops_with(
    base: &MassProperties,
    mass_scale: f64,
    extra_mass: f64,
    armature_axis: Option<(f64, Vec3)>,
) -> MassProperties {
    let s = mass_scale as f32;
    let mut inertia = base.reconstruct_inertia_matrix() * s;
    let mut mass = base.mass() * s;
    let com = base.local_com;
    if let Some((ia, a)) = armature_axis {
        let ia = ia as f32;
        inertia += Mat3::from_cols(a * a.x, a * a.y, a * a.z) * ia;
    }
    if extra_mass > 0.0 {
        // A point mass at the COM: no inertia change about the COM.
        mass += extra_mass as f32;
    }
    MassProperties::with_inertia_matrix(com, mass, inertia)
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

/// Pose of a joint's child body given the parent pose and the joint angle about the
/// joint frame's X axis.
pub fn joint_child_pose(j: &GenericJoint, parent: &Pose, angle: f32) -> Pose {
    let rot = Pose::from_rotation(Quat::from_axis_angle(Vec3::X, angle));
    *parent * j.local_frame1 * rot * j.local_frame2.inverse()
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

/// Path of `configs/robots/a1.urdf` in this workspace.
pub fn default_a1_urdf_path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("configs")
        .join("robots")
        .join("a1.urdf")
}

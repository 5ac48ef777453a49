//! The robot template as plain data: load options, actuated joints, colliders, errors.

use std::path::Path;

use deploy::model::{JOINT_NAMES, LEG_NAMES, NUM_JOINTS, NUM_LEGS};
use rapier3d::dynamics::MassProperties;
use rapier3d::glamx::Vec3;
use rapier3d_urdf::{urdf_rs, UrdfJoint, UrdfLink};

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

/// Path of `configs/robots/a1.urdf` in this workspace.
pub fn default_a1_urdf_path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("configs")
        .join("robots")
        .join("a1.urdf")
}

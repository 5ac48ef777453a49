//! Link mass properties: URDF inertials in rapier form, scaling and armature spin inertia.

use rapier3d::dynamics::MassProperties;
use rapier3d::glamx::{Mat3, Vec3};
use rapier3d_urdf::urdf_rs;

use super::load::urdf_pose;

pub(super) fn inertial_mprops(i: &urdf_rs::Inertial) -> MassProperties {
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

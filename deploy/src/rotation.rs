//! Base orientation on nalgebra's types: the one place where the robot state, the state
//! estimator and the simulated A1 turn a quaternion into rotated vectors, gravity in the
//! body frame and roll / pitch / yaw.
//!
//! Quaternions travel as `[w, x, y, z]` arrays (body → world), the order of the A1's IMU
//! and of [`crate::state::RobotState::base_quat`]; [`unit_quat`] views one as nalgebra's
//! [`UnitQuaternion`] without renormalising it (the callers own normalisation).
//!
//! - Vector rotations ([`quat_rotate`], [`quat_rotate_inv`]) and [`quat_from_rpy`] are
//!   nalgebra's own operations.
//! - [`projected_gravity`] and [`roll_pitch_yaw`] feed the policy's observations in
//!   training and the robot's tilt limit, so they are closed forms over the quaternion's
//!   components, the same floating-point operations in the same order as the observation
//!   builder has always used: nalgebra's `inverse_transform_vector(−ẑ)` and
//!   `euler_angles()` give the same angles through other operations, whose rounding (and
//!   signs of zeros) differ, which would change training runs bit for bit. The tests pin
//!   both the closed forms (against their reference formulas, exactly) and their agreement
//!   with nalgebra (within rounding).

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// `[w, x, y, z]` as a [`UnitQuaternion`], taken as already normalised (no arithmetic).
#[inline]
pub fn unit_quat(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// A [`UnitQuaternion`] as `[w, x, y, z]`.
#[inline]
pub fn quat_array(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// Rotate `v` by the unit quaternion `q` (w, x, y, z): `q · v`.
#[inline]
pub fn quat_rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    (unit_quat(q) * Vector3::from(v)).into()
}

/// Rotate `v` by the inverse of the unit quaternion `q`: `q⁻¹ · v`.
#[inline]
pub fn quat_rotate_inv(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    unit_quat(q)
        .inverse_transform_vector(&Vector3::from(v))
        .into()
}

/// Quaternion (w, x, y, z) of roll, pitch, yaw (ZYX: yaw about z, then pitch about y,
/// then roll about x).
#[inline]
pub fn quat_from_rpy(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    quat_array(&UnitQuaternion::from_euler_angles(roll, pitch, yaw))
}

/// Roll, pitch, yaw (ZYX) of a quaternion (w, x, y, z).
#[inline]
pub fn rpy_from_quat(q: [f64; 4]) -> [f64; 3] {
    let (roll, pitch, yaw) = roll_pitch_yaw(&unit_quat(q));
    [roll, pitch, yaw]
}

/// Gravity direction (unit) in the body frame, `R(q)ᵀ·(0, 0, −1)`: the third row of
/// `R(q)` (the world z axis in body coordinates), negated. Closed form (module doc).
#[inline]
pub fn projected_gravity(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    Vector3::new(
        -2.0 * (x * z - w * y),
        -2.0 * (y * z + w * x),
        -(1.0 - 2.0 * (x * x + y * y)),
    )
}

/// Roll and pitch (rad) of `q`, ZYX convention; pitch is clamped to ±π/2 (the argument
/// of its `asin` to [−1, 1]). Closed form (module doc).
#[inline]
pub fn roll_pitch(q: &UnitQuaternion<f64>) -> (f64, f64) {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    (roll, pitch)
}

/// Roll, pitch (as [`roll_pitch`]) and yaw (rad) of `q`, ZYX convention.
#[inline]
pub fn roll_pitch_yaw(q: &UnitQuaternion<f64>) -> (f64, f64, f64) {
    let (roll, pitch) = roll_pitch(q);
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    (roll, pitch, yaw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The observation builder's formula for `R(q)ᵀ·(0, 0, −1)` (`RobotState` before this
    /// module), verbatim.
    fn projected_gravity_reference(q: [f64; 4]) -> [f64; 3] {
        let [w, x, y, z] = q;
        [
            -2.0 * (x * z - w * y),
            -2.0 * (y * z + w * x),
            -(1.0 - 2.0 * (x * x + y * y)),
        ]
    }

    /// `RobotState::roll_pitch` and the simulated A1's yaw before this module, verbatim.
    fn rpy_reference(q: [f64; 4]) -> [f64; 3] {
        let [w, x, y, z] = q;
        let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
        let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        [roll, pitch, yaw]
    }

    /// The hand-written ZYX quaternion of the simulated A1 before this module, verbatim.
    fn quat_from_rpy_reference(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
        let (sr, cr) = (0.5 * roll).sin_cos();
        let (sp, cp) = (0.5 * pitch).sin_cos();
        let (sy, cy) = (0.5 * yaw).sin_cos();
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    }

    /// The hand-written rotation of the estimator and the simulated A1 before this module.
    fn quat_rotate_reference(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
        fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        }
        let [w, x, y, z] = q;
        let u = [x, y, z];
        let t = cross(u, v).map(|c| 2.0 * c);
        let ut = cross(u, t);
        [
            v[0] + w * t[0] + ut[0],
            v[1] + w * t[1] + ut[1],
            v[2] + w * t[2] + ut[2],
        ]
    }

    fn normalised(q: [f64; 4]) -> [f64; 4] {
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        q.map(|v| v / n)
    }

    /// Bit patterns, so that −0.0 and +0.0 (and NaN payloads) count as different.
    fn bits<const N: usize>(a: [f64; N]) -> [u64; N] {
        a.map(f64::to_bits)
    }

    fn unit_quat_strategy() -> impl Strategy<Value = [f64; 4]> {
        [-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0]
            .prop_filter("not near zero", |q| {
                q.iter().map(|v| v * v).sum::<f64>() > 1e-6
            })
            .prop_map(normalised)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4096))]

        #[test]
        fn closed_forms_are_bit_identical(q in unit_quat_strategy(), s in 0.5f64..1.5) {
            // Unit and slightly non-unit quaternions (the IMU's f32 → f64 is not exactly unit).
            for q in [q, q.map(|v| v * s)] {
                let g: [f64; 3] = projected_gravity(&unit_quat(q)).into();
                prop_assert_eq!(bits(g), bits(projected_gravity_reference(q)));
                prop_assert_eq!(bits(rpy_from_quat(q)), bits(rpy_reference(q)));
                let (roll, pitch) = roll_pitch(&unit_quat(q));
                prop_assert_eq!(bits([roll, pitch]), bits([rpy_reference(q)[0], rpy_reference(q)[1]]));
            }
        }

        #[test]
        fn from_rpy_is_bit_identical(
            roll in -4.0f64..4.0, pitch in -2.0f64..2.0, yaw in -4.0f64..4.0,
        ) {
            prop_assert_eq!(
                bits(quat_from_rpy(roll, pitch, yaw)),
                bits(quat_from_rpy_reference(roll, pitch, yaw))
            );
        }

        #[test]
        fn nalgebra_agrees_within_rounding(
            q in unit_quat_strategy(),
            v in [-10.0f64..10.0, -10.0f64..10.0, -10.0f64..10.0],
        ) {
            let close = |a: [f64; 3], b: [f64; 3], scale: f64| {
                a.iter().zip(b).all(|(a, b)| (a - b).abs() <= 1e-14 * scale)
            };
            let scale = 1.0 + v.iter().map(|c| c.abs()).fold(0.0, f64::max);
            prop_assert!(close(quat_rotate(q, v), quat_rotate_reference(q, v), scale));
            let conj = [q[0], -q[1], -q[2], -q[3]];
            prop_assert!(close(quat_rotate_inv(q, v), quat_rotate_reference(conj, v), scale));
            // The closed forms are nalgebra's rotation of −ẑ and Euler angles.
            let r = unit_quat(q);
            let g: [f64; 3] = projected_gravity(&r).into();
            let g_na: [f64; 3] = r.inverse_transform_vector(&-Vector3::z()).into();
            prop_assert!(close(g, g_na, 1.0));
            let (roll, pitch, yaw) = roll_pitch_yaw(&r);
            let (roll_na, pitch_na, yaw_na) = r.euler_angles();
            // Away from gimbal lock, where both are well conditioned.
            if pitch.abs() < 1.4 {
                let wrap = |a: f64| (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                prop_assert!(wrap(roll - roll_na).abs() < 1e-9, "{} {}", roll, roll_na);
                prop_assert!((pitch - pitch_na).abs() < 1e-9, "{} {}", pitch, pitch_na);
                prop_assert!(wrap(yaw - yaw_na).abs() < 1e-9, "{} {}", yaw, yaw_na);
            }
        }
    }

    #[test]
    fn identity_and_round_trips() {
        let id = [1.0, 0.0, 0.0, 0.0];
        assert_eq!(bits(quat_array(&unit_quat(id))), bits(id));
        assert_eq!(
            bits(projected_gravity(&unit_quat(id)).into()),
            bits(projected_gravity_reference(id))
        );
        let q = quat_from_rpy(0.3, -0.2, 1.0);
        let rpy = rpy_from_quat(q);
        assert!((rpy[0] - 0.3).abs() < 1e-12 && (rpy[1] + 0.2).abs() < 1e-12);
        assert!((rpy[2] - 1.0).abs() < 1e-12);
        let v = [0.1, 0.2, 0.3];
        let back = quat_rotate_inv(q, quat_rotate(q, v));
        assert!(back.iter().zip(v).all(|(a, b)| (a - b).abs() < 1e-12));
        // Gimbal lock: pitch clamps to ±π/2 rather than going NaN.
        let up = quat_from_rpy(0.0, std::f64::consts::FRAC_PI_2, 0.0);
        assert!(roll_pitch(&unit_quat(up.map(|v| v * 1.001))).1.is_finite());
    }
}

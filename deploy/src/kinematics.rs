//! A1 leg kinematics in each leg's hip frame (`shared/facts/a1_model.md` §9): forward
//! kinematics, the analytic Jacobian and the closed-form inverse kinematics on the
//! knee-backward branch (calf angle q₃ < 0).
//!
//! Symbols: q₁ hip (abduction), q₂ thigh, q₃ calf; σ side sign; l_h hip length;
//! l₁ thigh, l₂ calf. The foot point is the centre of the foot sphere.
//!
//! **Unreachable targets are clamped, never NaN** (documented policy):
//! 1. a non-finite target is an error ([`IkError::NonFinite`]);
//! 2. each coordinate is clamped to ±[`MAX_COORD`] (beyond any leg's reach);
//! 3. a target inside the hip cylinder (y² + z² < l_h²) is pushed radially onto it;
//! 4. a target closer than |l₁ − l₂| or farther than l₁ + l₂ in the leg plane is replaced by
//!    the nearest reachable point on the same ray (knee fully folded or straight).
//!
//! Any of 2–4 sets [`IkSolution::clamped`]. Joint-limit clamping is not done here; the
//! controller clamps joint targets to the URDF limits afterwards.

use crate::model::{LegGeometry, SIDE_SIGN};
use nalgebra::{Matrix3, Vector3};
use thiserror::Error;

/// Coordinates beyond this magnitude (m) are clamped before solving.
pub const MAX_COORD: f64 = 1.0;

/// Kinematics errors.
#[derive(Debug, Error, Clone, Copy, PartialEq)]
pub enum IkError {
    /// The target contains NaN or ±∞.
    #[error("IK target is not finite: {0:?}")]
    NonFinite([f64; 3]),
}

/// A solution of the inverse kinematics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// Joint angles (hip, thigh, calf), rad.
    pub q: [f64; 3],
    /// True when the target was unreachable and was clamped (see the module doc).
    pub clamped: bool,
}

/// Leg kinematics for one robot geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LegKinematics {
    /// The leg geometry.
    pub geom: LegGeometry,
}

impl LegKinematics {
    /// Kinematics for a geometry.
    pub const fn new(geom: LegGeometry) -> Self {
        Self { geom }
    }

    /// Foot position of `leg` in its hip frame for joint angles `q`.
    #[inline]
    pub fn fk(&self, leg: usize, q: [f64; 3]) -> [f64; 3] {
        let (l_h, l1, l2) = (self.geom.l_hip, self.geom.l_thigh, self.geom.l_calf);
        let sigma = SIDE_SIGN[leg];
        let (s1, c1) = q[0].sin_cos();
        let (s2, c2) = q[1].sin_cos();
        let (s23, c23) = (q[1] + q[2]).sin_cos();
        let a = l1 * c2 + l2 * c23;
        let b = l1 * s2 + l2 * s23;
        [-b, sigma * l_h * c1 + a * s1, sigma * l_h * s1 - a * c1]
    }

    /// Foot position of `leg` in the trunk frame.
    #[inline]
    pub fn fk_trunk(&self, leg: usize, q: [f64; 3]) -> [f64; 3] {
        let p = self.fk(leg, q);
        let h = self.geom.hip_pos[leg];
        [h[0] + p[0], h[1] + p[1], h[2] + p[2]]
    }

    /// Jacobian ∂(x, y, z)/∂(q₁, q₂, q₃) of the foot in the hip frame.
    #[inline]
    pub fn jacobian(&self, leg: usize, q: [f64; 3]) -> Matrix3<f64> {
        let (l_h, l1, l2) = (self.geom.l_hip, self.geom.l_thigh, self.geom.l_calf);
        let sigma = SIDE_SIGN[leg];
        let (s1, c1) = q[0].sin_cos();
        let (s2, c2) = q[1].sin_cos();
        let (s23, c23) = (q[1] + q[2]).sin_cos();
        let a = l1 * c2 + l2 * c23;
        let b = l1 * s2 + l2 * s23;
        Matrix3::new(
            0.0,
            -a,
            -l2 * c23,
            -sigma * l_h * s1 + a * c1,
            -b * s1,
            -l2 * s23 * s1,
            sigma * l_h * c1 + a * s1,
            b * c1,
            l2 * s23 * c1,
        )
    }

    /// Foot velocity in the hip frame, `J(q)·q̇`.
    #[inline]
    pub fn foot_velocity(&self, leg: usize, q: [f64; 3], q_dot: [f64; 3]) -> [f64; 3] {
        let v = self.jacobian(leg, q) * Vector3::from(q_dot);
        [v[0], v[1], v[2]]
    }

    /// Closed-form inverse kinematics of `leg` for a foot target in its hip frame,
    /// knee-backward branch. See the module doc for the clamping policy.
    pub fn ik(&self, leg: usize, target: [f64; 3]) -> Result<IkSolution, IkError> {
        if !target.iter().all(|v| v.is_finite()) {
            return Err(IkError::NonFinite(target));
        }
        let (l_h, l1, l2) = (self.geom.l_hip, self.geom.l_thigh, self.geom.l_calf);
        let sigma = SIDE_SIGN[leg];
        let mut clamped = false;
        let [mut x, mut y, mut z] = target;
        for v in [&mut x, &mut y, &mut z] {
            if v.abs() > MAX_COORD {
                *v = v.clamp(-MAX_COORD, MAX_COORD);
                clamped = true;
            }
        }
        // Leg-plane distance below the hip: ρ = √(y² + z² − l_h²).
        let yz2 = y * y + z * z;
        let mut rho2 = yz2 - l_h * l_h;
        if rho2 < 0.0 {
            clamped = true;
            let n = yz2.sqrt();
            if n > 1e-12 {
                let s = l_h / n;
                y *= s;
                z *= s;
            } else {
                y = sigma * l_h;
                z = 0.0;
            }
            rho2 = 0.0;
        }
        let mut rho = rho2.sqrt();
        // Reachable annulus in the leg plane: |l₁ − l₂| ≤ ‖(x, ρ)‖ ≤ l₁ + l₂.
        let d = (x * x + rho2).sqrt();
        let (d_min, d_max) = ((l1 - l2).abs(), l1 + l2);
        if d > d_max || d < d_min {
            clamped = true;
        }
        let d_c = d.clamp(d_min, d_max);
        let (xp, rhop) = if d > 1e-12 {
            (x * d_c / d, rho * d_c / d)
        } else {
            (0.0, d_c)
        };
        // Abduction from the (possibly radially adjusted) (y, z) and the true ρ.
        let q1 = (z * sigma * l_h + y * rho).atan2(y * sigma * l_h - z * rho);
        rho = rhop;
        let c3 = ((d_c * d_c - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
        let q3 = -c3.acos();
        let a = l1 + l2 * q3.cos();
        let b = l2 * q3.sin();
        let q2 = (-xp).atan2(rho) - b.atan2(a);
        Ok(IkSolution {
            q: [q1, q2, q3],
            clamped,
        })
    }
}

impl Default for LegKinematics {
    fn default() -> Self {
        Self::new(LegGeometry::a1())
    }
}

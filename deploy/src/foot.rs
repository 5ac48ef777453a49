//! Oscillator state → desired foot position in each leg's hip frame (paper eq. 7–9).
//!
//! `x = −d_step(r−1)cosθ cosφ`, `y = σ·l_hip − d_step(r−1)cosθ sinφ`,
//! `z = −h + g_c sinθ` while sinθ > 0 (swing) else `−h + g_p sinθ` (stance).
//! The hip frame sits at the abduction joint with axes parallel to the trunk (x forward,
//! y left, z up); σ = −1 for right legs and +1 for left legs.
//! `h` (body height) and `g_c` (ground clearance) are runtime parameters a user may change
//! between any two ticks; `g_p` is the ground penetration of the stance phase.

use crate::model::SIDE_SIGN;
use crate::NUM_LEGS;
use serde::{Deserialize, Serialize};

/// Parameters of the foot mapping.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FootParams {
    /// Step-length scale d_step (m): step length = 2·d_step·(μ − 1).
    pub d_step: f64,
    /// Nominal hip-to-foot height h (m).
    pub h: f64,
    /// Swing ground clearance g_c (m).
    pub g_c: f64,
    /// Stance ground penetration g_p (m).
    pub g_p: f64,
}

impl FootParams {
    /// Public CPG-RL values (`shared/facts/cpg_rl_public_values.md`): d_step 0.15,
    /// deployment defaults h 0.30, g_c 0.07, g_p 0.01.
    pub const DEFAULT: Self = Self {
        d_step: 0.15,
        h: 0.30,
        g_c: 0.07,
        g_p: 0.01,
    };

    /// True when every parameter is finite and physically meaningful.
    pub fn is_valid(&self) -> bool {
        [self.d_step, self.h, self.g_c, self.g_p]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
            && self.h > 0.0
    }
}

impl Default for FootParams {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Desired foot position of leg `leg` in its hip frame (m).
#[inline]
pub fn foot_target(
    leg: usize,
    r: f64,
    theta: f64,
    phi: f64,
    p: &FootParams,
    l_hip: f64,
) -> [f64; 3] {
    let (s_th, c_th) = theta.sin_cos();
    let (s_phi, c_phi) = phi.sin_cos();
    let stride = -p.d_step * (r - 1.0) * c_th;
    let x = stride * c_phi;
    let y = SIDE_SIGN[leg] * l_hip + stride * s_phi;
    let z = if s_th > 0.0 {
        -p.h + p.g_c * s_th
    } else {
        -p.h + p.g_p * s_th
    };
    [x, y, z]
}

/// Foot targets of all four legs.
#[inline]
pub fn foot_targets(
    r: &[f64; NUM_LEGS],
    theta: &[f64; NUM_LEGS],
    phi: &[f64; NUM_LEGS],
    p: &FootParams,
    l_hip: f64,
) -> [[f64; 3]; NUM_LEGS] {
    let mut out = [[0.0; 3]; NUM_LEGS];
    for (leg, o) in out.iter_mut().enumerate() {
        *o = foot_target(leg, r[leg], theta[leg], phi[leg], p, l_hip);
    }
    out
}

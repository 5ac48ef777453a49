//! Network output → actuation. Two action spaces:
//! - **CPG-RL** (`cpg`): 12 values `[μ×4, ω×4, ψ×4]`, legs FR, FL, RR, RL; each clipped to
//!   [−1, 1] and mapped linearly, `value = lo + (u + 1)/2·(hi − lo)`, to μ ∈ [1, 2],
//!   ω ∈ [0, 4.5] Hz, ψ ∈ [−1.5, 1.5] Hz.
//! - **Joint PD** baseline (`joint_pd`): 12 joint offsets, `q_d = q_nominal + scale·u`
//!   (scale 0.25, legged_gym's convention), u clipped to [−1, 1].
//!
//! Non-finite network outputs map to the centre of the range (u = 0) and are reported, so
//! a NaN can never reach the oscillators or the motors.

use crate::cpg::CpgSetpoints;
use crate::{NUM_JOINTS, NUM_LEGS};
use serde::{Deserialize, Serialize};

/// Number of actions of either action space.
pub const NUM_ACTIONS: usize = 12;

/// Ranges of the CPG action mapping.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CpgActionMap {
    /// Network output clip (1.0).
    pub clip: f64,
    /// μ range.
    pub mu: [f64; 2],
    /// ω range (Hz).
    pub omega_hz: [f64; 2],
    /// ψ range (Hz).
    pub psi_hz: [f64; 2],
}

impl CpgActionMap {
    /// The paper's ranges.
    pub const PAPER: Self = Self {
        clip: 1.0,
        mu: [1.0, 2.0],
        omega_hz: [0.0, 4.5],
        psi_hz: [-1.5, 1.5],
    };

    /// Map a network output to CPG setpoints. Returns the setpoints and whether any input
    /// was non-finite (replaced by 0).
    pub fn map(&self, u: &[f32; NUM_ACTIONS]) -> (CpgSetpoints, bool) {
        let mut sp = CpgSetpoints::STAND;
        let mut bad = false;
        for leg in 0..NUM_LEGS {
            sp.mu[leg] = scale(u[leg], self.clip, self.mu, &mut bad);
            sp.omega_hz[leg] = scale(u[NUM_LEGS + leg], self.clip, self.omega_hz, &mut bad);
            sp.psi_hz[leg] = scale(u[2 * NUM_LEGS + leg], self.clip, self.psi_hz, &mut bad);
        }
        (sp, bad)
    }

    /// Inverse of [`Self::map`] for setpoints inside the ranges (used by tests and to
    /// express scripted gaits as actions).
    pub fn unmap(&self, sp: &CpgSetpoints) -> [f32; NUM_ACTIONS] {
        let mut u = [0.0f32; NUM_ACTIONS];
        for leg in 0..NUM_LEGS {
            u[leg] = unscale(sp.mu[leg], self.mu, self.clip);
            u[NUM_LEGS + leg] = unscale(sp.omega_hz[leg], self.omega_hz, self.clip);
            u[2 * NUM_LEGS + leg] = unscale(sp.psi_hz[leg], self.psi_hz, self.clip);
        }
        u
    }
}

impl Default for CpgActionMap {
    fn default() -> Self {
        Self::PAPER
    }
}

/// Joint-PD baseline mapping.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointPdActionMap {
    /// Network output clip (1.0).
    pub clip: f64,
    /// Offset scale (rad per unit action).
    pub scale: f64,
    /// Nominal joint positions, SDK order.
    pub nominal: [f64; NUM_JOINTS],
}

impl JointPdActionMap {
    /// legged_gym's A1 convention: scale 0.25 around the nominal pose.
    pub const PAPER: Self = Self {
        clip: 1.0,
        scale: 0.25,
        nominal: crate::model::NOMINAL_JOINT_POS,
    };

    /// Joint targets for a network output, and whether any input was non-finite.
    pub fn map(&self, u: &[f32; NUM_ACTIONS]) -> ([f64; NUM_JOINTS], bool) {
        let mut q = self.nominal;
        let mut bad = false;
        for j in 0..NUM_JOINTS {
            q[j] += self.scale * clip(u[j], self.clip, &mut bad);
        }
        (q, bad)
    }
}

impl Default for JointPdActionMap {
    fn default() -> Self {
        Self::PAPER
    }
}

#[inline]
fn clip(u: f32, c: f64, bad: &mut bool) -> f64 {
    let u = u as f64;
    if u.is_finite() {
        u.clamp(-c, c)
    } else {
        *bad = true;
        0.0
    }
}

#[inline]
fn scale(u: f32, c: f64, range: [f64; 2], bad: &mut bool) -> f64 {
    let v = clip(u, c, bad) / c;
    let out = range[0] + 0.5 * (v + 1.0) * (range[1] - range[0]);
    out.clamp(range[0].min(range[1]), range[0].max(range[1]))
}

#[inline]
fn unscale(v: f64, range: [f64; 2], c: f64) -> f32 {
    let span = range[1] - range[0];
    let u = if span != 0.0 {
        2.0 * (v - range[0]) / span - 1.0
    } else {
        0.0
    };
    (u.clamp(-1.0, 1.0) * c) as f32
}

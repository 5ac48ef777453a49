//! The open-loop coupled oscillator network (paper eq. 1–2), used to exercise the robot
//! model before any learning and as the paper's hand-designed comparison gaits.
//!
//! `r̈_i = a(a/4(μ − r_i) − ṙ_i)`,
//! `θ̇_i = 2π·ω_i(θ_i) + Σ_j r_j·w_ij·sin(θ_j − θ_i − φ_ij)`,
//! with a swing frequency while sin θ_i > 0 and a stance frequency otherwise (the usual
//! way to get a duty factor above 0.5 from one phase variable). The phase biases are
//! built from per-leg phase offsets: φ_ij = off_j − off_i, so the network settles at
//! θ_j − θ_i = φ_ij. r is integrated exactly (as in [`crate::cpg`]); θ with explicit Euler,
//! which at 1 kHz is far inside its stability bound for coupling weights of O(1–10).

use crate::cpg::{amplitude_closed_form, wrap_2pi, CpgState, DEFAULT_A};
use crate::NUM_LEGS;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// The ready gaits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Gait {
    /// Diagonal pairs (FR+RL, FL+RR) in antiphase.
    Trot,
    /// Four-beat lateral-sequence walk.
    Walk,
    /// Lateral pairs (FR+RR, FL+RL) in antiphase.
    Pace,
    /// Front pair and rear pair in antiphase.
    Bound,
}

impl Gait {
    /// Phase offsets per leg (FR, FL, RR, RL), rad.
    pub fn phase_offsets(self) -> [f64; NUM_LEGS] {
        match self {
            Gait::Trot => [0.0, PI, PI, 0.0],
            Gait::Pace => [0.0, PI, 0.0, PI],
            Gait::Bound => [0.0, 0.0, PI, PI],
            // RF → LH → LF → RH, a quarter cycle apart.
            Gait::Walk => [0.0, PI, 1.5 * PI, 0.5 * PI],
        }
    }

    /// Default (swing, stance) frequencies in Hz.
    pub fn default_frequencies(self) -> (f64, f64) {
        match self {
            Gait::Trot => (2.5, 1.5),
            Gait::Walk => (3.0, 1.0),
            Gait::Pace => (2.5, 1.5),
            Gait::Bound => (3.0, 2.0),
        }
    }
}

/// Parameters of the coupled network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoupledParams {
    /// Amplitude convergence factor a.
    pub a: f64,
    /// Target amplitude μ (same for all legs).
    pub mu: f64,
    /// Swing frequency (Hz), used while sin θ > 0.
    pub omega_swing_hz: f64,
    /// Stance frequency (Hz), used while sin θ ≤ 0.
    pub omega_stance_hz: f64,
    /// Coupling weights w_ij.
    pub w: [[f64; NUM_LEGS]; NUM_LEGS],
    /// Phase biases φ_ij.
    pub phase_bias: [[f64; NUM_LEGS]; NUM_LEGS],
}

impl CoupledParams {
    /// A gait with uniform coupling weight `w` (i ≠ j) and its default frequencies.
    pub fn gait(gait: Gait, mu: f64, w: f64) -> Self {
        let off = gait.phase_offsets();
        let mut wm = [[0.0; NUM_LEGS]; NUM_LEGS];
        let mut pb = [[0.0; NUM_LEGS]; NUM_LEGS];
        for i in 0..NUM_LEGS {
            for j in 0..NUM_LEGS {
                if i != j {
                    wm[i][j] = w;
                    pb[i][j] = off[j] - off[i];
                }
            }
        }
        let (sw, st) = gait.default_frequencies();
        Self {
            a: DEFAULT_A,
            mu,
            omega_swing_hz: sw,
            omega_stance_hz: st,
            w: wm,
            phase_bias: pb,
        }
    }
}

/// The coupled network's state and integrator.
#[derive(Debug, Clone)]
pub struct CoupledCpg {
    /// Parameters.
    pub params: CoupledParams,
    /// Current state (φ stays 0: the network steps straight ahead).
    pub state: CpgState,
}

impl CoupledCpg {
    /// A network at rest (r = 1) with the given initial phases.
    pub fn new(params: CoupledParams, theta0: [f64; NUM_LEGS]) -> Self {
        let mut state = CpgState::default();
        for (t, t0) in state.theta.iter_mut().zip(theta0) {
            *t = wrap_2pi(t0);
        }
        Self { params, state }
    }

    /// Advance by `dt` seconds.
    pub fn step(&mut self, dt: f64) {
        let p = &self.params;
        let s = &mut self.state;
        let mut theta_dot = [0.0; NUM_LEGS];
        for (i, td) in theta_dot.iter_mut().enumerate() {
            let f = if s.theta[i].sin() > 0.0 {
                p.omega_swing_hz
            } else {
                p.omega_stance_hz
            };
            let mut v = TAU * f;
            for j in 0..NUM_LEGS {
                if i != j {
                    v += s.r[j] * p.w[i][j] * (s.theta[j] - s.theta[i] - p.phase_bias[i][j]).sin();
                }
            }
            *td = v;
        }
        for (i, td) in theta_dot.into_iter().enumerate() {
            let (r, rd) = amplitude_closed_form(p.a, p.mu, s.r[i], s.r_dot[i], dt);
            s.r[i] = r;
            s.r_dot[i] = rd;
            s.theta_dot[i] = td;
            s.theta[i] = wrap_2pi(s.theta[i] + td * dt);
        }
    }
}

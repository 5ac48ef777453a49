//! The CPG-RL oscillators, one per leg (paper eq. 4–6), and their integrator.
//!
//! Each leg i has amplitude r, phase θ and orientation φ:
//! `r̈ = a(a/4(μ − r) − ṙ)`, `θ̇ = 2π·ω`, `φ̇ = 2π·ψ`, with a = 150 and no coupling.
//! The policy holds μ, ω, ψ constant between its 100 Hz updates (zero-order hold), and the
//! oscillators are integrated at the physics / PD rate (1 kHz by default).
//!
//! **Integrator: exact zero-order-hold discretization.** With μ held constant over a step
//! the amplitude equation is linear and critically damped (`ζ = 1`, `ω_n = a/2`), so its
//! solution over one step is known in closed form:
//! with `e = r − μ`, `λ = a/2`:
//! `e(t) = (e₀ + (ė₀ + λe₀)t)·e^{−λt}`, `ė(t) = (ė₀ − λ(ė₀ + λe₀)t)·e^{−λt}`.
//! θ and φ advance by exactly `2π·ω·dt` and `2π·ψ·dt`. This is exact (no truncation
//! error, no overshoot, no stability limit on dt), so the 1 kHz default and a 2 ms preset
//! integrate the same trajectory; explicit Euler (what public reimplementations use) is
//! only conditionally stable (`dt < 2/a` ≈ 13 ms here) and damps differently per dt.
//! θ is wrapped to [0, 2π); φ is wrapped to (−π, π] so the observation stays bounded.

use crate::NUM_LEGS;
use std::f64::consts::{PI, TAU};

/// Convergence factor a of the amplitude equation (paper: 150).
pub const DEFAULT_A: f64 = 150.0;

/// CPG setpoints chosen by the policy, per leg (FR, FL, RR, RL).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CpgSetpoints {
    /// Target amplitude μ (dimensionless, [1, 2]).
    pub mu: [f64; NUM_LEGS],
    /// Phase frequency ω (Hz, [0, 4.5]); θ̇ = 2π·ω.
    pub omega_hz: [f64; NUM_LEGS],
    /// Orientation frequency ψ (Hz, [−1.5, 1.5]); φ̇ = 2π·ψ.
    pub psi_hz: [f64; NUM_LEGS],
}

impl CpgSetpoints {
    /// Standing still: μ = 1 (no step), ω = ψ = 0.
    pub const STAND: Self = Self {
        mu: [1.0; NUM_LEGS],
        omega_hz: [0.0; NUM_LEGS],
        psi_hz: [0.0; NUM_LEGS],
    };
}

impl Default for CpgSetpoints {
    fn default() -> Self {
        Self::STAND
    }
}

/// State of the four oscillators.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CpgState {
    /// Amplitude r.
    pub r: [f64; NUM_LEGS],
    /// Amplitude rate ṙ (1/s).
    pub r_dot: [f64; NUM_LEGS],
    /// Phase θ in [0, 2π).
    pub theta: [f64; NUM_LEGS],
    /// Phase rate θ̇ (rad/s).
    pub theta_dot: [f64; NUM_LEGS],
    /// Orientation φ in (−π, π].
    pub phi: [f64; NUM_LEGS],
    /// Orientation rate φ̇ (rad/s).
    pub phi_dot: [f64; NUM_LEGS],
}

impl Default for CpgState {
    fn default() -> Self {
        Self {
            r: [1.0; NUM_LEGS],
            r_dot: [0.0; NUM_LEGS],
            theta: [0.0; NUM_LEGS],
            theta_dot: [0.0; NUM_LEGS],
            phi: [0.0; NUM_LEGS],
            phi_dot: [0.0; NUM_LEGS],
        }
    }
}

impl CpgState {
    /// The state the robot starts walking from: r = 1 (no step, the feet at the
    /// standing pose), φ = 0, and the trot's phase offsets θ = (0, π, π, 0) for
    /// (FR, FL, RR, RL) — diagonal pairs in phase, one member of the training
    /// distribution of initial states (actor `cpg.init_phase = "trot"`, θ₀ = 0). With
    /// sin θ = 0 every foot is at z = −h, so the switch from standing is continuous; θ = 0
    /// on every leg instead (the [`Default`]) is a pronk start the policies never saw in
    /// training.
    pub fn trot_start() -> Self {
        Self {
            theta: [0.0, PI, PI, 0.0],
            ..Self::default()
        }
    }
}

/// Wrap an angle to [0, 2π).
#[inline]
pub fn wrap_2pi(x: f64) -> f64 {
    let y = x.rem_euclid(TAU);
    // rem_euclid can return exactly TAU for tiny negative inputs.
    if y >= TAU {
        0.0
    } else {
        y
    }
}

/// Wrap an angle to (−π, π].
#[inline]
pub fn wrap_pi(x: f64) -> f64 {
    let y = PI - (PI - x).rem_euclid(TAU);
    if y <= -PI {
        y + TAU
    } else {
        y
    }
}

/// The four uncoupled CPG-RL oscillators with their exact integrator.
#[derive(Debug, Clone)]
pub struct Cpg {
    /// Convergence factor a.
    pub a: f64,
    /// Current state.
    pub state: CpgState,
    /// Current setpoints (held between policy updates).
    pub setpoints: CpgSetpoints,
    // Cached step coefficients for the last dt: (dt, e^{−λdt}).
    cache_dt: f64,
    cache_decay: f64,
}

impl Cpg {
    /// New oscillators with convergence factor `a`, at rest (r = 1, θ = φ = 0).
    pub fn new(a: f64) -> Self {
        Self {
            a,
            state: CpgState::default(),
            setpoints: CpgSetpoints::STAND,
            cache_dt: f64::NAN,
            cache_decay: 0.0,
        }
    }

    /// Replace the setpoints (called at the policy rate).
    pub fn set_setpoints(&mut self, sp: CpgSetpoints) {
        self.setpoints = sp;
        for i in 0..NUM_LEGS {
            self.state.theta_dot[i] = TAU * sp.omega_hz[i];
            self.state.phi_dot[i] = TAU * sp.psi_hz[i];
        }
    }

    /// Reset the state (e.g. at an episode start); rates follow the current setpoints.
    pub fn reset(&mut self, r: [f64; NUM_LEGS], theta: [f64; NUM_LEGS], phi: [f64; NUM_LEGS]) {
        self.state.r = r;
        self.state.r_dot = [0.0; NUM_LEGS];
        for i in 0..NUM_LEGS {
            self.state.theta[i] = wrap_2pi(theta[i]);
            self.state.phi[i] = wrap_pi(phi[i]);
        }
        let sp = self.setpoints;
        self.set_setpoints(sp);
    }

    /// Advance all four oscillators by `dt` seconds with the setpoints held constant.
    #[inline]
    pub fn step(&mut self, dt: f64) {
        let lambda = 0.5 * self.a;
        if dt != self.cache_dt {
            self.cache_dt = dt;
            self.cache_decay = (-lambda * dt).exp();
        }
        let decay = self.cache_decay;
        let s = &mut self.state;
        let sp = &self.setpoints;
        for i in 0..NUM_LEGS {
            let e0 = s.r[i] - sp.mu[i];
            let ed0 = s.r_dot[i];
            let c = ed0 + lambda * e0;
            s.r[i] = sp.mu[i] + (e0 + c * dt) * decay;
            s.r_dot[i] = (ed0 - lambda * c * dt) * decay;
            s.theta_dot[i] = TAU * sp.omega_hz[i];
            s.phi_dot[i] = TAU * sp.psi_hz[i];
            s.theta[i] = wrap_2pi(s.theta[i] + s.theta_dot[i] * dt);
            s.phi[i] = wrap_pi(s.phi[i] + s.phi_dot[i] * dt);
        }
    }
}

impl Default for Cpg {
    fn default() -> Self {
        Self::new(DEFAULT_A)
    }
}

/// Closed-form amplitude response from (r₀, ṙ₀) toward a constant μ after time `t`.
pub fn amplitude_closed_form(a: f64, mu: f64, r0: f64, r_dot0: f64, t: f64) -> (f64, f64) {
    let lambda = 0.5 * a;
    let e0 = r0 - mu;
    let c = r_dot0 + lambda * e0;
    let decay = (-lambda * t).exp();
    (mu + (e0 + c * t) * decay, (r_dot0 - lambda * c * t) * decay)
}

/// Time after which a critically damped step from rest stays within `tol` (relative)
/// of its target: the root of `(1 + λt)e^{−λt} = tol`, found by Newton's method.
pub fn settling_time(a: f64, tol: f64) -> f64 {
    let lambda = 0.5 * a;
    // Solve g(s) = (1 + s)e^{−s} − tol = 0 for s = λt; g'(s) = −s e^{−s}.
    let mut s: f64 = (1.0 / tol).ln() + 1.0;
    for _ in 0..50 {
        let g = (1.0 + s) * (-s).exp() - tol;
        let dg = -s * (-s).exp();
        let next = s - g / dg;
        if (next - s).abs() < 1e-14 {
            s = next;
            break;
        }
        s = next;
    }
    s / lambda
}

//! Gait metrics from sampled foot contacts and foot heights: duty factor, gait period,
//! foot ground clearance — the quantities of the paper's Table I.
//!
//! Pure bookkeeping, no I/O. Feed one sample per control period with
//! [`GaitTracker::push`]; only *complete* phases count (a stance or swing cut by the start
//! or the end of the window is discarded), so a window's figures do not depend on where
//! it starts inside the cycle.
//!
//! Conventions:
//! - `duty_factor` is the paper's: mean stance duration / mean swing duration (Table I
//!   reports 1.74 for CPG-RL at 0.5 m/s and 0.87 for Joint PD, so it is a ratio, not a
//!   fraction); `stance_fraction` = stance / (stance + swing) is given beside it.
//! - `period` is the time between successive touch-downs of the same foot, averaged per
//!   leg over the window and then the median over the legs; stance and swing durations
//!   are medians over all phases. Contact chatter shorter than [`DEFAULT_MIN_PHASE_S`]
//!   is not a phase (a foot that bounces on touch-down must not halve the period).
//! - `clearance` is the mean over swings of the highest foot-centre height minus the foot
//!   radius.

use deploy::NUM_LEGS;
use serde::Serialize;

/// Per-leg running state.
#[derive(Debug, Clone, Default)]
struct LegTrack {
    /// Debounced contact (None before the first sample).
    state: Option<bool>,
    /// A contact change seen but not yet held for `min_phase_s`: (new state, first time).
    candidate: Option<(bool, f64)>,
    /// Time the current phase started (None while the phase is cut by the window start).
    phase_start: Option<f64>,
    /// Time of the last touch-down.
    last_touchdown: Option<f64>,
    /// Highest foot height since the last lift-off.
    swing_max: f64,
    stance: Vec<f64>,
    swing: Vec<f64>,
    periods: Vec<f64>,
    clearance: Vec<f64>,
}

/// Accumulates contact samples of four feet.
#[derive(Debug, Clone)]
pub struct GaitTracker {
    legs: [LegTrack; NUM_LEGS],
    foot_radius: f64,
    min_phase_s: f64,
}

/// Gait figures of one window (NaN where no complete phase was seen).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct GaitMetrics {
    /// Median stance duration / median swing duration (the paper's duty factor).
    pub duty_factor: f64,
    /// Stance / (stance + swing).
    pub stance_fraction: f64,
    /// Mean time between touch-downs of one foot, median over the legs (s).
    pub period: f64,
    /// Median stance duration (s).
    pub stance_s: f64,
    /// Median swing duration (s).
    pub swing_s: f64,
    /// Mean highest foot height above the ground per swing (m).
    pub clearance: f64,
    /// Complete swings seen (all legs).
    pub swings: usize,
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

fn median(v: impl Iterator<Item = f64>) -> f64 {
    let mut x: Vec<f64> = v.filter(|x| x.is_finite()).collect();
    if x.is_empty() {
        return f64::NAN;
    }
    x.sort_by(f64::total_cmp);
    let n = x.len();
    if n % 2 == 1 {
        x[n / 2]
    } else {
        0.5 * (x[n / 2 - 1] + x[n / 2])
    }
}

/// Contact changes shorter than this are contact chatter, not gait phases (s).
pub const DEFAULT_MIN_PHASE_S: f64 = 0.05;

impl GaitTracker {
    /// A tracker for feet of radius `foot_radius` (m), debouncing contacts with
    /// [`DEFAULT_MIN_PHASE_S`].
    pub fn new(foot_radius: f64) -> Self {
        Self::with_min_phase(foot_radius, DEFAULT_MIN_PHASE_S)
    }

    /// A tracker that only accepts a contact change once it has held for `min_phase_s`
    /// (0 = every sample counts). The phase boundary is the first sample of the change.
    pub fn with_min_phase(foot_radius: f64, min_phase_s: f64) -> Self {
        Self {
            legs: Default::default(),
            foot_radius,
            min_phase_s,
        }
    }

    /// One sample at time `t`: contact booleans and foot-centre heights above the ground.
    pub fn push(&mut self, t: f64, contact: [bool; NUM_LEGS], foot_z: [f64; NUM_LEGS]) {
        for (l, leg) in self.legs.iter_mut().enumerate() {
            let c = contact[l];
            leg.swing_max = leg.swing_max.max(foot_z[l]);
            let Some(state) = leg.state else {
                leg.state = Some(c);
                leg.swing_max = foot_z[l];
                continue;
            };
            if c == state {
                leg.candidate = None;
                continue;
            }
            let t_first = match leg.candidate {
                Some((s, t0)) if s == c => t0,
                _ => {
                    leg.candidate = Some((c, t));
                    t
                }
            };
            if t - t_first + 1e-9 < self.min_phase_s {
                continue;
            }
            // Confirmed change `state` → `c` at `t_first`.
            if let Some(t0) = leg.phase_start {
                if state {
                    leg.stance.push(t_first - t0);
                } else {
                    leg.swing.push(t_first - t0);
                    leg.clearance.push(leg.swing_max - self.foot_radius);
                }
            }
            if c {
                if let Some(td) = leg.last_touchdown {
                    leg.periods.push(t_first - td);
                }
                leg.last_touchdown = Some(t_first);
            } else {
                leg.swing_max = foot_z[l];
            }
            leg.phase_start = Some(t_first);
            leg.state = Some(c);
            leg.candidate = None;
        }
    }

    /// The figures so far.
    pub fn metrics(&self) -> GaitMetrics {
        let all = |f: fn(&LegTrack) -> &Vec<f64>| {
            median(self.legs.iter().flat_map(move |l| f(l).iter().copied()))
        };
        let stance = all(|l| &l.stance);
        let swing = all(|l| &l.swing);
        GaitMetrics {
            duty_factor: stance / swing,
            stance_fraction: stance / (stance + swing),
            // Per leg: touch-downs per unit time (first to last touch-down); then the
            // median over the legs.
            period: median(
                self.legs
                    .iter()
                    .filter(|l| !l.periods.is_empty())
                    .map(|l| l.periods.iter().sum::<f64>() / l.periods.len() as f64),
            ),
            stance_s: stance,
            swing_s: swing,
            clearance: mean(self.legs.iter().flat_map(|l| l.clearance.iter().copied())),
            swings: self.legs.iter().map(|l| l.swing.len()).sum(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scripted gait: period T, stance fraction s, leg offsets, sampled at dt.
    fn scripted(t_period: f64, stance: f64, dt: f64, dur: f64, lift: f64) -> GaitTracker {
        let mut g = GaitTracker::new(0.02);
        let offs = [0.0, 0.5, 0.5, 0.0];
        let n = (dur / dt).round() as usize;
        for k in 0..n {
            let t = k as f64 * dt;
            let mut c = [false; NUM_LEGS];
            let mut z = [0.02; NUM_LEGS];
            for l in 0..NUM_LEGS {
                let ph = (t / t_period + offs[l] + 0.13).fract();
                c[l] = ph < stance;
                if !c[l] {
                    let s = (ph - stance) / (1.0 - stance);
                    z[l] = 0.02 + lift * (std::f64::consts::PI * s).sin();
                }
            }
            g.push(t, c, z);
        }
        g
    }

    #[test]
    fn trot_with_known_duty_factor_and_period() {
        // Paper-like: period 0.75 s, stance/swing 1.74 → stance fraction 0.635.
        let sf = 1.74 / 2.74;
        let m = scripted(0.75, sf, 0.001, 10.0, 0.08).metrics();
        assert!((m.period - 0.75).abs() < 2e-3, "{m:?}");
        assert!((m.duty_factor - 1.74).abs() < 0.02, "{m:?}");
        assert!((m.stance_fraction - sf).abs() < 3e-3, "{m:?}");
        assert!((m.clearance - 0.08).abs() < 1e-3, "{m:?}");
        assert!(m.swings >= 4 * 12, "{m:?}");
    }

    #[test]
    fn policy_rate_sampling_and_short_swings() {
        // 100 Hz samples, period 0.5 s, stance fraction 0.4 (duty factor 0.667).
        let m = scripted(0.5, 0.4, 0.01, 8.0, 0.05).metrics();
        assert!((m.period - 0.5).abs() < 0.011, "{m:?}");
        assert!((m.duty_factor - 0.4 / 0.6).abs() < 0.05, "{m:?}");
    }

    #[test]
    fn contact_chatter_is_not_a_phase() {
        // The scripted gait plus one-sample contact drop-outs in the middle of stances.
        let (dt, period, sf) = (0.01, 0.5, 0.6);
        let mut g = GaitTracker::new(0.02);
        let mut raw = GaitTracker::with_min_phase(0.02, 0.0);
        for k in 0..800 {
            let t = k as f64 * dt;
            let mut c = [false; NUM_LEGS];
            for l in 0..NUM_LEGS {
                let ph = (t / period + [0.0, 0.5, 0.5, 0.0][l] + 0.05).fract();
                c[l] = ph < sf && k % 50 != 17;
            }
            g.push(t, c, [0.05; NUM_LEGS]);
            raw.push(t, c, [0.05; NUM_LEGS]);
        }
        let (m, r) = (g.metrics(), raw.metrics());
        assert!((m.period - period).abs() < 0.011, "{m:?}");
        assert!(
            r.period < 0.8 * period,
            "chatter should fool the raw tracker: {r:?}"
        );
    }

    #[test]
    fn standing_has_no_phases() {
        let mut g = GaitTracker::new(0.02);
        for k in 0..1000 {
            g.push(k as f64 * 0.01, [true; 4], [0.02; 4]);
        }
        let m = g.metrics();
        assert!(m.period.is_nan() && m.duty_factor.is_nan());
        assert_eq!(m.swings, 0);
    }
}

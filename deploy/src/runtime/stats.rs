//! Timing of the robot threads (histograms, overruns) and the end-of-run report.

use super::RealtimeReport;
use crate::safety::{Mode, Transition};

/// A histogram with 1 µs bins up to `N` µs (the last bin collects the rest).
#[derive(Debug, Clone)]
pub struct Histogram {
    bins: Vec<u32>,
    count: u64,
    max_us: f64,
}

impl Histogram {
    /// Bins up to `max_us` µs.
    pub fn new(max_us: usize) -> Self {
        Self {
            bins: vec![0; max_us.max(1) + 1],
            count: 0,
            max_us: 0.0,
        }
    }

    /// Record a duration in µs.
    #[inline]
    pub fn record(&mut self, us: f64) {
        let last = self.bins.len() - 1;
        let i = if us.is_finite() && us > 0.0 {
            (us as usize).min(last)
        } else {
            0
        };
        self.bins[i] += 1;
        self.count += 1;
        if us > self.max_us {
            self.max_us = us;
        }
    }

    /// Number of samples.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Quantile in µs (bin lower edge; 0 if empty).
    pub fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let target = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut acc = 0u64;
        for (i, &b) in self.bins.iter().enumerate() {
            acc += b as u64;
            if acc >= target {
                return i as f64;
            }
        }
        self.max_us
    }

    /// Largest sample (µs).
    pub fn max(&self) -> f64 {
        self.max_us
    }
}

/// Timing of the 1 kHz thread.
#[derive(Debug, Clone)]
pub struct TickStats {
    /// Start-to-start period (µs).
    pub period: Histogram,
    /// Work per tick (µs).
    pub work: Histogram,
    /// Periods above 1.5 × nominal.
    pub overruns: u64,
    /// Ticks.
    pub ticks: u64,
    /// Ticks in Policy mode, and of those the ticks each foot was in contact.
    pub policy_ticks: u64,
    /// Per foot (FR, FL, RR, RL): Policy ticks in contact.
    pub stance_ticks: [u64; crate::NUM_LEGS],
    /// Sum over Policy ticks of the estimator's forward velocity (m/s).
    pub est_vx_sum: f64,
}

impl TickStats {
    /// Fraction of the Policy ticks each foot was in contact (0 before walking).
    pub fn stance_fraction(&self) -> [f64; crate::NUM_LEGS] {
        self.stance_ticks
            .map(|n| n as f64 / self.policy_ticks.max(1) as f64)
    }

    /// Mean estimated forward velocity while walking (m/s; 0 before walking).
    pub fn est_vx_mean(&self) -> f64 {
        self.est_vx_sum / self.policy_ticks.max(1) as f64
    }
}

/// What [`Runtime::run`](super::Runtime::run) returns.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// 1 kHz timing.
    pub ticks: TickStats,
    /// Inference timing.
    pub inference: Histogram,
    /// Final mode.
    pub mode: Mode,
    /// Transitions.
    pub transitions: Vec<Transition>,
    /// Driver counters.
    pub driver: crate::a1::DriverStats,
    /// Controller counters.
    pub controller: crate::controller::ControllerStats,
    /// Log records dropped.
    pub log_dropped: u64,
    /// Version of the policy in use at the end.
    pub policy_version: u64,
    /// Policies installed after the start.
    pub policy_loads: u64,
    /// The scheduling the 1 kHz thread actually ran with.
    pub realtime: RealtimeReport,
    /// The scheduling the policy thread actually ran with.
    pub policy_realtime: RealtimeReport,
}

impl RunReport {
    /// The `"realtime"` object of the run's JSON line: requested and actual mode,
    /// priority, CPU, memory lock, spin, the refusal reason (if any), and the policy
    /// thread's mode and priority.
    pub fn realtime_json(&self) -> serde_json::Value {
        let (r, p) = (&self.realtime, &self.policy_realtime);
        let requested = if r.requested.is_some() {
            "realtime"
        } else {
            "normal"
        };
        serde_json::json!({
            "requested": requested,
            "mode": r.mode.name(),
            "priority": r.priority,
            "cpu": r.cpu,
            "mlock": r.mlock,
            "spin_us": r.spin_us,
            "refused": r.refused,
            "policy_thread": {"mode": p.mode.name(), "priority": p.priority, "refused": p.refused},
        })
    }
}

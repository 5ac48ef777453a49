//! Timing of the robot threads (histograms, overruns) and the end-of-run report.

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
}

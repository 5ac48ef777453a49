//! The 100 Hz policy thread: observation, inference, the optional command feedback.

use super::realtime::{self, RealtimeReport, RealtimeRequest};
use super::shared::{PolicyInput, PolicyOutput};
use super::{Histogram, Shared};
use crate::action::NUM_ACTIONS;
use crate::command::CommandLimits;
use crate::feedback::CommandFeedback;
use crate::obs::{ObsInput, ObsLayout};
use crate::policy::Mlp;
use crate::runlog::{LogRecord, LogSink, PolicyRecord, MAX_OBS};
use crate::safety::NonFiniteIn;
use crate::NUM_JOINTS;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The 100 Hz side.
pub struct PolicyWorker {
    pub(super) mlp: Mlp,
    pub(super) layout: ObsLayout,
    pub(super) nominal: [f64; NUM_JOINTS],
    pub(super) obs: Vec<f32>,
    pub(super) shared: Arc<Shared>,
    pub(super) log: Option<LogSink>,
    pub(super) last_in: u64,
    pub(super) seq: u64,
    /// The command feedback loop (None = off) and the input time of its last update.
    pub(super) feedback: Option<CommandFeedback>,
    pub(super) feedback_t: Option<f64>,
    pub(super) limits: CommandLimits,
    /// Inference time (µs).
    pub inference: Histogram,
}

impl PolicyWorker {
    /// The command the network sees: the operator's, or with the feedback loop on and
    /// the robot walking, the operator's + the loop's trim (clamped to the limits).
    fn policy_command(&mut self, inp: &PolicyInput) -> [f64; 3] {
        let Some(f) = &mut self.feedback else {
            return inp.command;
        };
        if !inp.walking {
            f.reset();
            self.feedback_t = None;
            return inp.command;
        }
        // One policy period nominally; a stalled or late step integrates at most 50 ms.
        let dt = self
            .feedback_t
            .map_or(0.0, |t0| (inp.t - t0).clamp(0.0, 0.05));
        self.feedback_t = Some(inp.t);
        let (v, w) = (inp.robot.base_lin_vel, inp.robot.base_ang_vel);
        self.limits
            .clamp_velocity(f.update(inp.command, [v[0], v[1], w[2]], dt))
    }

    /// The command feedback's current trim (vx, vy, ωz); None when it is off.
    pub fn feedback_trim(&self) -> Option<[f64; 3]> {
        self.feedback.as_ref().map(|f| f.trim())
    }

    /// One policy step on the newest input. Returns false when there was no new input or
    /// the policy is stalled (fault injection).
    pub fn step(&mut self) -> bool {
        if self.shared.worker_swap_pending.load(Ordering::Acquire) {
            let mut slot = self
                .shared
                .worker_swap
                .lock()
                .unwrap_or_else(|e| e.into_inner());
            if let Some(w) = slot.take() {
                let w = *w;
                self.mlp = w.mlp;
                self.layout = w.layout;
                self.nominal = w.nominal;
                self.obs = w.obs;
                self.limits = w.limits;
            }
            self.shared
                .worker_swap_pending
                .store(false, Ordering::Release);
        }
        if self.shared.hooks.stall_policy.load(Ordering::Relaxed) {
            return false;
        }
        let inp = *self.shared.input.lock().unwrap_or_else(|e| e.into_inner());
        if inp.seq == self.last_in {
            return false;
        }
        self.last_in = inp.seq;
        let t0 = Instant::now();
        let command = self.policy_command(&inp);
        let oi = ObsInput {
            robot: &inp.robot,
            cpg: &inp.cpg,
            command,
            last_action: &inp.last_action,
            nominal_joint_pos: &self.nominal,
            foot_h_gc: inp.foot_h_gc,
        };
        let mut fault = None;
        let mut action = [0.0f32; NUM_ACTIONS];
        if self.layout.build(&oi, &mut self.obs).is_err() || !self.obs.iter().all(|v| v.is_finite())
        {
            fault = Some(NonFiniteIn::Observation);
        } else {
            self.mlp.act(&self.obs, &mut action);
            if self.shared.hooks.nan_action.load(Ordering::Relaxed) {
                action[0] = f32::NAN;
            }
            if !action.iter().all(|v| v.is_finite()) {
                fault = Some(NonFiniteIn::Action);
            }
        }
        let us = t0.elapsed().as_secs_f64() * 1e6;
        self.inference.record(us);
        self.seq += 1;
        *self.shared.output.lock().unwrap_or_else(|e| e.into_inner()) = PolicyOutput {
            seq: self.seq,
            action,
            fault,
        };
        if let Some(log) = &self.log {
            let mut obs = [0.0f32; MAX_OBS];
            let n = self.obs.len().min(MAX_OBS);
            obs[..n].copy_from_slice(&self.obs[..n]);
            log.record(LogRecord::Policy(PolicyRecord {
                t: inp.t,
                obs,
                len: n,
                action,
                inference_us: us as f32,
            }));
        }
        true
    }

    /// Run at `policy_hz` until `quit`, in normal mode.
    pub fn run(self, policy_hz: u32) -> Histogram {
        self.run_with(policy_hz, None).0
    }

    /// Run at `policy_hz` until `quit`, with `rt` applied to this thread first
    /// ([`realtime::enter`]; [`Runtime::run`](super::Runtime::run) passes
    /// [`RealtimeRequest::policy_thread`] of its own request, and only once the 1 kHz
    /// thread was granted SCHED_FIFO, so a refusal is logged once). In real-time mode the
    /// period is slept to absolute deadlines (`clock_nanosleep` TIMER_ABSTIME, no spin:
    /// at 100 Hz with a 3-period timeout a wake-up latency of tens of µs does not matter,
    /// and a spin would only take CPU from the 1 kHz thread). Returns the inference
    /// histogram and what took effect on this thread.
    pub fn run_with(
        mut self,
        policy_hz: u32,
        rt: Option<RealtimeRequest>,
    ) -> (Histogram, RealtimeReport) {
        let guard = realtime::enter(rt.as_ref());
        let spin = guard.spin();
        let period = Duration::from_secs_f64(1.0 / policy_hz.max(1) as f64);
        let mut next = Instant::now() + period;
        while !self.shared.hooks.quit.load(Ordering::Relaxed) {
            self.step();
            match spin {
                Some(spin) => {
                    realtime::sleep_until(next, spin);
                    advance(&mut next, period);
                }
                None => sleep_until(&mut next, period),
            }
        }
        let report = guard.report().clone();
        drop(guard);
        (self.inference, report)
    }
}

fn sleep_until(next: &mut Instant, period: Duration) {
    let now = Instant::now();
    if *next > now {
        std::thread::sleep(*next - now);
    }
    advance(next, period);
}

fn advance(next: &mut Instant, period: Duration) {
    *next += period;
    let now = Instant::now();
    if now > *next + period {
        *next = now + period; // far behind: skip instead of bursting
    }
}

//! State shared between the 1 kHz thread, the policy thread and observers.

use super::prepare::{PreparedPolicy, WorkerPolicy};
use super::RuntimeError;
use crate::action::NUM_ACTIONS;
use crate::cpg::CpgState;
use crate::estimator::Estimate;
use crate::runlog::{EventRecord, LogRecord, LogSink};
use crate::safety::{Mode, NonFiniteIn, Transition};
use crate::state::RobotState;
use crate::{NUM_JOINTS, NUM_LEGS};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// Fault injection for rehearsals and tests, and the operator's asynchronous stop.
#[derive(Debug, Default)]
pub struct Hooks {
    /// The policy thread produces nothing while set.
    pub stall_policy: AtomicBool,
    /// The policy thread replaces its action with NaN while set.
    pub nan_action: AtomicBool,
    /// Operator stop (Ctrl-C handler): the next tick goes to Damping.
    pub stop: AtomicBool,
    /// End the run (after the next tick, which is sent as damping).
    pub quit: AtomicBool,
}

/// What the 1 kHz thread publishes for observers (copied with `try_lock` each tick).
#[derive(Debug, Clone, Copy)]
pub struct Status {
    /// Run time (s).
    pub t: f64,
    /// Mode.
    pub mode: Mode,
    /// State as used.
    pub robot: RobotState,
    /// Joint targets sent.
    pub q_cmd: [f64; NUM_JOINTS],
    /// Kp sent.
    pub kp: f64,
    /// Commanded foot z in each hip frame (FK of `q_cmd`).
    pub foot_z_cmd: [f64; NUM_LEGS],
    /// Estimator output.
    pub est: Estimate,
    /// h and g_c in use.
    pub h_gc: [f64; 2],
    /// Velocity command.
    pub command: [f64; 3],
    /// Tick of the newest LowState.
    pub state_tick: u32,
    /// Ticks run.
    pub ticks: u64,
    /// The newest raw `footForce` readings (FR, FL, RR, RL; what `deploy calibrate`
    /// averages).
    pub foot_force_raw: [f64; NUM_LEGS],
}

/// A transition as observed by the 1 kHz thread.
#[derive(Debug, Clone, Copy)]
pub struct TransitionEvent {
    /// Wall-clock instant of the tick that made it.
    pub at: Instant,
    /// The transition.
    pub tr: Transition,
    /// Tick (µs, robot clock) of the newest LowState at that moment.
    pub state_tick: u32,
    /// Age of the newest LowState at that moment (s; None: never received).
    pub state_age_s: Option<f64>,
}

/// Input snapshot for the policy.
#[derive(Debug, Clone, Copy)]
pub(super) struct PolicyInput {
    pub(super) seq: u64,
    pub(super) t: f64,
    pub(super) robot: RobotState,
    pub(super) cpg: CpgState,
    pub(super) command: [f64; 3],
    pub(super) last_action: [f32; NUM_ACTIONS],
    /// The foot mapping's h and g_c at that moment (the user may change them).
    pub(super) foot_h_gc: [f64; 2],
    /// The safety FSM is in Policy (the command feedback integrates only then).
    pub(super) walking: bool,
}

/// Output of one policy step.
#[derive(Debug, Clone, Copy)]
pub(super) struct PolicyOutput {
    pub(super) seq: u64,
    pub(super) action: [f32; NUM_ACTIONS],
    pub(super) fault: Option<NonFiniteIn>,
}

/// State shared between the threads and with observers.
#[derive(Debug)]
pub struct Shared {
    /// Fault injection and operator stop.
    pub hooks: Hooks,
    pub(super) input: Mutex<PolicyInput>,
    pub(super) output: Mutex<PolicyOutput>,
    /// Newest status.
    pub status: Mutex<Status>,
    /// Every transition with its wall-clock instant.
    pub transitions: Mutex<Vec<TransitionEvent>>,
    /// Start of the run.
    pub start: Instant,
    /// Version (file metadata) of the policy in use.
    pub policy_version: AtomicU64,
    /// Policies installed after the start.
    pub policy_loads: AtomicU64,
    pub(super) pending_policy: Mutex<Option<Box<PreparedPolicy>>>,
    pub(super) policy_pending: AtomicBool,
    pub(super) worker_swap: Mutex<Option<Box<WorkerPolicy>>>,
    pub(super) worker_swap_pending: AtomicBool,
    pub(super) rates: (u32, u32),
    /// The runtime's own command box ([`RuntimeConfig::limits`](super::RuntimeConfig)) and
    /// the command feedback: a policy offered later gets its limits from them.
    pub(super) base_limits: crate::command::CommandLimits,
    pub(super) feedback: Option<crate::feedback::FeedbackConfig>,
    /// Dropped at the end of [`Runtime::run`] so the log writer can finish while observers
    /// still hold the `Shared`.
    pub(super) log: Mutex<Option<LogSink>>,
}

impl Shared {
    /// Copy of the newest status.
    pub fn status(&self) -> Status {
        *self.status.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Copy of the transitions so far.
    pub fn transitions(&self) -> Vec<TransitionEvent> {
        self.transitions
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Queue a prepared policy (newest wins); the 1 kHz thread installs it when the FSM
    /// allows ([runtime module doc](crate::runtime)). Returns the version of a queued policy
    /// it replaced. Refused when its control rates differ from the running ones.
    pub fn offer_policy(&self, mut p: PreparedPolicy) -> Result<Option<u64>, RuntimeError> {
        if (p.pd_hz, p.policy_hz) != self.rates {
            return Err(RuntimeError::Config(format!(
                "policy rates pd {} Hz / policy {} Hz differ from the running {} / {} Hz",
                p.pd_hz, p.policy_hz, self.rates.0, self.rates.1
            )));
        }
        let limits = super::prepare::effective_limits(
            &self.base_limits,
            p.trained.as_ref(),
            self.feedback.as_ref(),
        )?;
        p.worker.limits = limits;
        let mut slot = self
            .pending_policy
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        let old = slot.replace(Box::new(p)).map(|o| o.version);
        self.policy_pending.store(true, Ordering::Release);
        Ok(old)
    }

    /// Version of the policy waiting to be installed, if any.
    pub fn pending_policy_version(&self) -> Option<u64> {
        self.pending_policy
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .map(|p| p.version)
    }

    /// Run time (s) now.
    pub fn now_s(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }

    /// Put an event (policy loads, refusals) into the run log's `/fsm` channel.
    pub fn event(&self, level: u8, text: &str) {
        if let Some(log) = &*self.log.lock().unwrap_or_else(|e| e.into_inner()) {
            log.record(LogRecord::Event(EventRecord::new(
                self.now_s(),
                level,
                text,
            )));
        }
    }
}

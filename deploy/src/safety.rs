//! The robot's safety state machine — pure logic, no I/O, no allocation.
//!
//! ```text
//!   Passive ──stand──▶ StandUp ──walk (ramp done)──▶ Policy
//!      ▲                  │                            │
//!      └──── passive ─────┴──────── any fault / stop ──┴──▶ Damping (latched)
//!                                                              │
//!      Passive ◀────────────────── passive (state fresh) ──────┘
//! ```
//!
//! - **Passive** and **Damping** command Kp 0, Kd [`SafetyConfig::damping_kd`] > 0 (the
//!   joints are damped, nothing is held). Damping is latched: only an operator `passive`
//!   request leaves it, and only with a fresh, finite state.
//! - **StandUp** ramps from the measured pose (taken at the transition) to the standing
//!   pose over [`SafetyConfig::stand_up_s`] (smoothstep), with the policy's Kp/Kd.
//! - **Policy** runs the controller.
//!
//! Faults ([`Fault`]), checked by [`Safety::tick`] every 1 kHz tick in every mode except
//! Passive/Damping (where only the operator acts): LowState older than
//! [`SafetyConfig::state_timeout_s`] (or never received), policy output older than
//! [`SafetyConfig::policy_timeout_periods`] periods (Policy only), NaN/Inf in the state or
//! the targets (and, reported by the caller, in the observation or the action), roll or
//! pitch beyond [`SafetyConfig::max_tilt`], joint targets clamped on more than
//! [`SafetyConfig::max_clamp_streak`] consecutive ticks, estimated motor torque
//! `|Kp(q_d − q) − Kd·dq|` above `torque_limit + torque_margin` for
//! [`SafetyConfig::torque_streak`] consecutive ticks, operator stop. Every transition is
//! returned as a [`Transition`] with its reason; the caller logs it.
//!
//! Policies may only be (re)loaded while [`Safety::may_load_policy`] (Passive, StandUp).

use crate::NUM_JOINTS;
use std::fmt;

/// Modes of the state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Motors damped, waiting for the operator.
    Passive,
    /// Ramping to the standing pose.
    StandUp,
    /// Running the policy.
    Policy,
    /// Fault: motors damped, latched.
    Damping,
}

impl Mode {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Passive => "passive",
            Mode::StandUp => "stand_up",
            Mode::Policy => "policy",
            Mode::Damping => "damping",
        }
    }
}

/// Where a non-finite value was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NonFiniteIn {
    /// The robot state (LowState or estimator).
    State,
    /// The observation vector.
    Observation,
    /// The network output.
    Action,
    /// The joint targets.
    Targets,
}

/// Why the robot went to Damping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// No LowState for `age_s` (None: never received).
    StaleState {
        /// Age of the newest state (s).
        age_s: Option<f64>,
    },
    /// No new policy output for `age_s`.
    StalePolicy {
        /// Age of the newest output (s).
        age_s: f64,
    },
    /// NaN/Inf somewhere.
    NonFinite(NonFiniteIn),
    /// Roll or pitch beyond the limit.
    Tilt {
        /// Roll (rad).
        roll: f64,
        /// Pitch (rad).
        pitch: f64,
    },
    /// Joint targets clamped on too many consecutive ticks.
    JointLimits {
        /// Consecutive ticks.
        streak: u32,
    },
    /// Estimated torque above the limit.
    Torque {
        /// Joint.
        joint: usize,
        /// Estimated torque (N·m).
        tau: f64,
    },
    /// The operator stopped the robot.
    OperatorStop,
    /// The driver failed (socket error) or refused a command.
    Driver,
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Fault::StaleState { age_s: Some(a) } => {
                write!(f, "stale LowState: {:.1} ms old", a * 1e3)
            }
            Fault::StaleState { age_s: None } => write!(f, "no LowState received"),
            Fault::StalePolicy { age_s } => {
                write!(f, "stale policy output: {:.1} ms old", age_s * 1e3)
            }
            Fault::NonFinite(w) => write!(f, "NaN/Inf in {w:?}"),
            Fault::Tilt { roll, pitch } => {
                write!(
                    f,
                    "tilt beyond limit: roll {roll:.3} rad, pitch {pitch:.3} rad"
                )
            }
            Fault::JointLimits { streak } => {
                write!(f, "joint targets clamped on {streak} consecutive ticks")
            }
            Fault::Torque { joint, tau } => {
                write!(f, "estimated torque {tau:.1} N·m on joint {joint}")
            }
            Fault::OperatorStop => write!(f, "operator stop"),
            Fault::Driver => write!(f, "driver error"),
        }
    }
}

/// Operator requests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// Passive → StandUp.
    Stand,
    /// StandUp (ramp done) → Policy.
    Walk,
    /// StandUp → Passive, or Damping → Passive.
    Passive,
    /// Anything → Damping.
    Stop,
}

/// Why a transition happened.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reason {
    /// Operator request.
    Operator(Request),
    /// A fault.
    Fault(Fault),
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Reason::Operator(r) => write!(f, "operator {r:?}"),
            Reason::Fault(x) => write!(f, "fault: {x}"),
        }
    }
}

/// One transition of the state machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Time (s since start of the run).
    pub t: f64,
    /// From.
    pub from: Mode,
    /// To.
    pub to: Mode,
    /// Why.
    pub reason: Reason,
}

impl fmt::Display for Transition {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} → {} at {:.4} s ({})",
            self.from.name(),
            self.to.name(),
            self.t,
            self.reason
        )
    }
}

/// A request that was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refused {
    /// Current mode.
    pub mode: Mode,
    /// Request.
    pub request: Request,
    /// Why.
    pub why: &'static str,
}

/// Limits and timings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyConfig {
    /// Maximal LowState age (s).
    pub state_timeout_s: f64,
    /// Policy period (s) (from the policy file).
    pub policy_period_s: f64,
    /// Maximal policy output age in policy periods.
    pub policy_timeout_periods: f64,
    /// Roll / pitch limit (rad).
    pub max_tilt: f64,
    /// Consecutive clamped ticks before a fault.
    pub max_clamp_streak: u32,
    /// Motor torque limit (N·m) (from the policy file).
    pub torque_limit: f64,
    /// Extra torque tolerated before a fault (N·m).
    pub torque_margin: f64,
    /// Consecutive over-torque ticks before a fault.
    pub torque_streak: u32,
    /// Stand-up ramp duration (s).
    pub stand_up_s: f64,
    /// Kd of Passive / Damping.
    pub damping_kd: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            state_timeout_s: 0.010,
            policy_period_s: 0.010,
            policy_timeout_periods: 3.0,
            max_tilt: 0.8,
            max_clamp_streak: 50,
            torque_limit: crate::model::TORQUE_LIMIT,
            torque_margin: 10.0,
            torque_streak: 3,
            stand_up_s: 2.0,
            damping_kd: crate::model::DAMPING_KD,
        }
    }
}

/// What [`Safety::tick`] looks at.
#[derive(Debug, Clone, Copy)]
pub struct TickInputs<'a> {
    /// Now (s since start).
    pub now: f64,
    /// Age of the newest LowState (None: never received).
    pub state_age_s: Option<f64>,
    /// Age of the newest policy output (None: none yet in this Policy phase).
    pub policy_age_s: Option<f64>,
    /// State finite (LowState and estimator).
    pub state_finite: bool,
    /// Roll, pitch (rad).
    pub roll_pitch: (f64, f64),
    /// Measured joint angles.
    pub q: &'a [f64; NUM_JOINTS],
    /// Measured joint velocities.
    pub dq: &'a [f64; NUM_JOINTS],
    /// Joint targets about to be sent.
    pub q_des: &'a [f64; NUM_JOINTS],
    /// Kp about to be sent.
    pub kp: f64,
    /// Kd about to be sent.
    pub kd: f64,
    /// The targets of this tick had to be clamped to the joint limits.
    pub clamped: bool,
    /// A fault the caller found (NaN in observation/action, driver error).
    pub external: Option<Fault>,
}

/// The state machine.
#[derive(Debug, Clone)]
pub struct Safety {
    /// Configuration.
    pub config: SafetyConfig,
    mode: Mode,
    since: f64,
    clamp_streak: u32,
    torque_streak: u32,
    /// Transitions so far.
    pub transitions: u64,
    /// Ticks with clamped targets (total).
    pub clamped_ticks: u64,
}

impl Safety {
    /// Start in Passive.
    pub fn new(config: SafetyConfig) -> Self {
        Self {
            config,
            mode: Mode::Passive,
            since: 0.0,
            clamp_streak: 0,
            torque_streak: 0,
            transitions: 0,
            clamped_ticks: 0,
        }
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Time of the last transition.
    pub fn since(&self) -> f64 {
        self.since
    }

    /// Policies may be (re)loaded now.
    pub fn may_load_policy(&self) -> bool {
        matches!(self.mode, Mode::Passive | Mode::StandUp)
    }

    /// Stand-up progress in [0, 1] (smoothstep of elapsed / duration); 1 outside StandUp.
    pub fn stand_up_progress(&self, now: f64) -> f64 {
        if self.mode != Mode::StandUp {
            return 1.0;
        }
        let s = ((now - self.since) / self.config.stand_up_s.max(1e-6)).clamp(0.0, 1.0);
        s * s * (3.0 - 2.0 * s)
    }

    fn go(&mut self, to: Mode, now: f64, reason: Reason) -> Transition {
        let tr = Transition {
            t: now,
            from: self.mode,
            to,
            reason,
        };
        self.mode = to;
        self.since = now;
        self.clamp_streak = 0;
        self.torque_streak = 0;
        self.transitions += 1;
        tr
    }

    /// Force Damping (fault found outside [`Self::tick`]). None if already damping.
    pub fn fault(&mut self, now: f64, fault: Fault) -> Option<Transition> {
        (self.mode != Mode::Damping).then(|| self.go(Mode::Damping, now, Reason::Fault(fault)))
    }

    /// An operator request. `state_ok`: a fresh, finite state is available.
    pub fn request(
        &mut self,
        req: Request,
        now: f64,
        state_ok: bool,
    ) -> Result<Option<Transition>, Refused> {
        let refuse = |why| Refused {
            mode: self.mode,
            request: req,
            why,
        };
        let op = Reason::Operator(req);
        match (self.mode, req) {
            (Mode::Damping, Request::Stop) => Ok(None),
            (_, Request::Stop) => Ok(Some(self.go(
                Mode::Damping,
                now,
                Reason::Fault(Fault::OperatorStop),
            ))),
            (Mode::Passive, Request::Stand) if state_ok => {
                Ok(Some(self.go(Mode::StandUp, now, op)))
            }
            (Mode::Passive, Request::Stand) => Err(refuse("no fresh robot state")),
            (Mode::StandUp, Request::Walk) if self.stand_up_progress(now) >= 1.0 => {
                Ok(Some(self.go(Mode::Policy, now, op)))
            }
            (Mode::StandUp, Request::Walk) => Err(refuse("stand-up ramp not finished")),
            (Mode::StandUp | Mode::Damping, Request::Passive) if state_ok => {
                Ok(Some(self.go(Mode::Passive, now, op)))
            }
            (Mode::Damping, Request::Passive) => Err(refuse("no fresh robot state")),
            (Mode::Passive, Request::Passive) | (Mode::StandUp, Request::Stand) => Ok(None),
            (Mode::Policy, Request::Walk) => Ok(None),
            _ => Err(refuse("not allowed in this mode")),
        }
    }

    /// The per-tick checks. Returns the transition to Damping when one fires.
    pub fn tick(&mut self, inp: &TickInputs<'_>) -> Option<Transition> {
        if matches!(self.mode, Mode::Passive | Mode::Damping) {
            return None;
        }
        let f = self.check(inp)?;
        Some(self.go(Mode::Damping, inp.now, Reason::Fault(f)))
    }

    fn check(&mut self, inp: &TickInputs<'_>) -> Option<Fault> {
        let c = self.config;
        if let Some(f) = inp.external {
            return Some(f);
        }
        match inp.state_age_s {
            Some(a) if a <= c.state_timeout_s => {}
            age_s => return Some(Fault::StaleState { age_s }),
        }
        if !inp.state_finite {
            return Some(Fault::NonFinite(NonFiniteIn::State));
        }
        if !(inp.q_des.iter().all(|v| v.is_finite()) && inp.kp.is_finite() && inp.kd.is_finite()) {
            return Some(Fault::NonFinite(NonFiniteIn::Targets));
        }
        let (roll, pitch) = inp.roll_pitch;
        if !(roll.abs() <= c.max_tilt && pitch.abs() <= c.max_tilt) {
            return Some(Fault::Tilt { roll, pitch });
        }
        if self.mode == Mode::Policy {
            let limit = c.policy_timeout_periods * c.policy_period_s;
            let age = inp.policy_age_s.unwrap_or((inp.now - self.since).max(0.0));
            if age > limit {
                return Some(Fault::StalePolicy { age_s: age });
            }
        }
        if inp.clamped {
            self.clamp_streak += 1;
            self.clamped_ticks += 1;
            if self.clamp_streak > c.max_clamp_streak {
                return Some(Fault::JointLimits {
                    streak: self.clamp_streak,
                });
            }
        } else {
            self.clamp_streak = 0;
        }
        let mut worst = (0usize, 0.0f64);
        for j in 0..NUM_JOINTS {
            let tau = inp.kp * (inp.q_des[j] - inp.q[j]) - inp.kd * inp.dq[j];
            if tau.abs() > worst.1.abs() || !tau.is_finite() {
                worst = (j, tau);
            }
        }
        let within = worst.1.abs() <= c.torque_limit + c.torque_margin; // false for NaN
        if !within {
            self.torque_streak += 1;
            if self.torque_streak >= c.torque_streak {
                return Some(Fault::Torque {
                    joint: worst.0,
                    tau: worst.1,
                });
            }
        } else {
            self.torque_streak = 0;
        }
        None
    }
}

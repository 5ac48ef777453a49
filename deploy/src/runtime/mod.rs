//! The robot loop: a 1 kHz I/O + control thread and a 100 Hz policy thread.
//!
//! **1 kHz tick** ([`Runtime::tick_at`], run by [`Runtime::run`] on the caller's thread):
//! read the newest LowState (`driver.try_recv`, non-blocking), fill the
//! [`RobotState`](crate::state::RobotState) (IMU, joints, contacts from foot force, base
//! velocity from the [`Estimator`](crate::estimator::Estimator)), poll the operator's
//! [`CommandSource`](crate::command::CommandSource), then by mode:
//! Passive/Damping → Kp 0, Kd > 0; StandUp → ramp from the measured pose to the standing
//! pose; Policy → apply the newest policy output
//! ([`Controller::apply_action`](crate::controller::Controller::apply_action)) and
//! [`Controller::tick`](crate::controller::Controller::tick) (CPG → foot → IK, the exact
//! code the actors run). The [`Safety`](crate::safety::Safety) checks run on the targets
//! about to be sent; the command goes out with the policy file's Kp/Kd (the motor boards
//! run the PD). The tick neither allocates nor blocks: the driver socket is non-blocking,
//! the policy exchange uses `try_lock` on small `Copy` slots, the log uses a bounded
//! `try_send` (tested with a counting allocator in `deploy/tests/runtime_noalloc.rs`).
//! Tracing is only emitted on transitions (rare events).
//!
//! **Policy step** ([`PolicyWorker::step`], every 1/policy_hz on its own thread): copy the
//! newest input snapshot, build the observation from the policy file's layout, run
//! [`Mlp::act`](crate::policy::Mlp::act), publish the output with a sequence number. A
//! NaN/Inf in the observation or the action is reported with the output and faults the
//! robot.
//!
//! Every number — gains, torque limit, rates, action ranges, CPG parameters, h and g_c
//! defaults, nominal pose — comes from the policy file's metadata.
//!
//! **Policy (re)load** ([`prepare_policy`], [`Shared::offer_policy`]): a verified policy is
//! turned into a controller and an inference network on the caller's thread (allocation
//! happens there), then queued; newest wins. The 1 kHz thread installs it only while the
//! safety FSM is in Passive or StandUp
//! ([`Safety::may_load_policy`](crate::safety::Safety::may_load_policy)) — never while
//! walking or damping: a policy that arrives then **waits in the queue** until the robot is
//! back in Passive. In StandUp it is installed only if its standing pose and Kp/Kd equal
//! the current ones (the ramp must not jump); otherwise it waits for Passive too. The policy
//! thread swaps its network at its next step, and `walk` is refused until it has. A policy
//! with other control rates than the running one is refused at [`Shared::offer_policy`].
//!
//! Timing: the tick-period and tick-work histograms (1 µs bins) and the overrun counter
//! (period > 1.5 × nominal) are kept in [`TickStats`]; inference time in the worker's.
//!
//! One job per submodule: `control` (the 1 kHz [`Runtime`]), `worker` (the policy thread's
//! [`PolicyWorker`]), `shared` (the cross-thread [`Shared`] state, [`Status`], [`Hooks`]),
//! `prepare` ([`prepare_policy`], [`controller_config`]), `setup` ([`build`]), `config`
//! ([`RuntimeConfig`]), `stats` ([`Histogram`], [`TickStats`], [`RunReport`]), `realtime`
//! (the optional SCHED_FIFO / mlockall / CPU affinity mode and the absolute-deadline
//! sleeper: [`realtime::enter`], [`realtime::sleep_until`]) and `error` ([`RuntimeError`]).

mod config;
mod control;
mod error;
mod prepare;
pub mod realtime;
mod setup;
mod shared;
mod stats;
mod worker;

pub use config::RuntimeConfig;
pub use control::Runtime;
pub use error::RuntimeError;
pub use prepare::{controller_config, prepare_policy, PreparedPolicy};
pub use realtime::{RealtimeArgs, RealtimeMode, RealtimeReport, RealtimeRequest};
pub use setup::build;
pub use shared::{Hooks, Shared, Status, TransitionEvent};
pub use stats::{Histogram, RunReport, TickStats};
pub use worker::PolicyWorker;

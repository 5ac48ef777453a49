//! Operator commands: the velocity command (vx, vy, yaw rate), the paper's on-the-fly
//! body height h and swing clearance g_c, and the state-machine requests — behind the
//! [`CommandSource`] trait. Sources: stdin lines ([`stdin_commands`]), a channel
//! ([`ChannelCommands`]), the zenoh command key's [`broker::RobotCommand`]s
//! ([`robot_commands`]: a bounded queue the zenoh callback fills with `try_send`, dropping
//! and counting when full), and several at once ([`MergedCommands`]).
//!
//! A [`broker::RobotCommand`] is a complete operator setting: `stop` → [`Command::Stop`]
//! (damping; the other fields are ignored), otherwise [`Command::Velocity`],
//! [`Command::Height`] and [`Command::Clearance`] ([`expand_robot_command`]).
//!
//! The line protocol ([`parse_line`], one command per line, e.g. on stdin):
//!
//! | line | command |
//! |---|---|
//! | `v <vx> <vy> <wz>` | velocity command (m/s, m/s, rad/s) |
//! | `h <m>` | body height |
//! | `gc <m>` | swing ground clearance |
//! | `stand` | Passive → StandUp |
//! | `walk` | StandUp → Policy |
//! | `passive` | back to Passive (from StandUp or Damping) |
//! | `stop`, `q`, a line of spaces, an empty line | operator stop → Damping |
//! | `quit` | stop and end the process |
//!
//! Every value is clamped to [`CommandLimits`] by [`CommandLimits::clamp`] before use: the
//! policy file's trained box (`trained_for`, [`CommandLimits::for_policy`]) within the
//! runtime's own limits; a file without `trained_for` gets the defaults.

use broker::RobotCommand;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use thiserror::Error;

/// One operator command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Velocity command, body frame (vx m/s, vy m/s, yaw rate rad/s).
    Velocity([f64; 3]),
    /// Body height h (m).
    Height(f64),
    /// Swing ground clearance g_c (m).
    Clearance(f64),
    /// Start the stand-up ramp.
    Stand,
    /// Start the policy.
    Walk,
    /// Back to Passive.
    Passive,
    /// Operator stop (Damping).
    Stop,
    /// Stop and end the process.
    Quit,
}

/// A line that is not a command.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CommandError {
    /// Unknown word or wrong arity.
    #[error(
        "unknown command {0:?} (v vx vy wz | h m | gc m | stand | walk | passive | stop | quit)"
    )]
    Unknown(String),
    /// A number that does not parse or is not finite.
    #[error("bad number {0:?}")]
    BadNumber(String),
}

/// Parse one line of the protocol (module doc).
pub fn parse_line(line: &str) -> Result<Command, CommandError> {
    let mut it = line.split_whitespace();
    let Some(word) = it.next() else {
        return Ok(Command::Stop);
    };
    let mut nums = [0.0f64; 3];
    let mut n = 0;
    for s in it {
        let v: f64 = s
            .parse()
            .map_err(|_| CommandError::BadNumber(s.to_string()))?;
        if !v.is_finite() || n == 3 {
            return Err(if v.is_finite() {
                CommandError::Unknown(line.to_string())
            } else {
                CommandError::BadNumber(s.to_string())
            });
        }
        nums[n] = v;
        n += 1;
    }
    match (word, n) {
        ("v", 3) => Ok(Command::Velocity(nums)),
        ("h", 1) => Ok(Command::Height(nums[0])),
        ("gc", 1) => Ok(Command::Clearance(nums[0])),
        ("stand", 0) => Ok(Command::Stand),
        ("walk", 0) => Ok(Command::Walk),
        ("passive", 0) => Ok(Command::Passive),
        ("stop" | "q", 0) => Ok(Command::Stop),
        ("quit", 0) => Ok(Command::Quit),
        _ => Err(CommandError::Unknown(line.to_string())),
    }
}

/// Trained command ranges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandLimits {
    /// vx range (m/s).
    pub vx: [f64; 2],
    /// vy range (m/s).
    pub vy: [f64; 2],
    /// Yaw-rate range (rad/s).
    pub yaw_rate: [f64; 2],
    /// h range (m).
    pub h: [f64; 2],
    /// g_c range (m).
    pub g_c: [f64; 2],
}

impl Default for CommandLimits {
    /// The paper's omnidirectional ranges (vx, vy, ωz ∈ [−1, 1]) and the documented
    /// defaults h ∈ [0.17, 0.32] m, g_c ∈ [0.0, 0.12] m: the box for a policy file that
    /// does not say what it was trained for.
    fn default() -> Self {
        Self {
            vx: [-1.0, 1.0],
            vy: [-1.0, 1.0],
            yaw_rate: [-1.0, 1.0],
            h: [0.17, 0.32],
            g_c: [0.0, 0.12],
        }
    }
}

/// Axis names of the velocity command, in order.
pub const VELOCITY_AXES: [&str; 3] = ["vx", "vy", "yaw_rate"];

impl CommandLimits {
    /// The box a policy was trained for (its `trained_for`), or `None` when the file does
    /// not say.
    pub fn trained(meta: &crate::policy::PolicyMeta) -> Option<Self> {
        meta.trained_for.as_ref().map(|t| Self {
            vx: t.vx,
            vy: t.vy,
            yaw_rate: t.yaw_rate,
            h: t.h,
            g_c: t.g_c,
        })
    }

    /// The limits to run `meta`'s policy with: its trained box within `self`, or `self`
    /// when the file does not say what it was trained for.
    pub fn for_policy(&self, meta: &crate::policy::PolicyMeta) -> Self {
        Self::trained(meta).map_or(*self, |t| self.intersect(&t))
    }

    /// Both boxes at once, per range; where they do not overlap, the point of `other`
    /// nearest to `self`'s range (so the result always lies in `other`).
    pub fn intersect(&self, other: &Self) -> Self {
        let i = |a: [f64; 2], b: [f64; 2]| {
            let (lo, hi) = (a[0].max(b[0]), a[1].min(b[1]));
            if lo <= hi {
                [lo, hi]
            } else {
                let p = if a[1] < b[0] { b[0] } else { b[1] };
                [p, p]
            }
        };
        Self {
            vx: i(self.vx, other.vx),
            vy: i(self.vy, other.vy),
            yaw_rate: i(self.yaw_rate, other.yaw_rate),
            h: i(self.h, other.h),
            g_c: i(self.g_c, other.g_c),
        }
    }

    /// The velocity axes (vx, vy, ωz) whose range is a single value: a policy trained so
    /// never saw that command change, and cannot follow it (no command feedback there).
    pub fn fixed_axes(&self) -> [bool; 3] {
        [self.vx, self.vy, self.yaw_rate].map(|[lo, hi]| lo == hi)
    }

    /// Clamp a velocity command (vx, vy, ωz) into the ranges.
    pub fn clamp_velocity(&self, [x, y, w]: [f64; 3]) -> [f64; 3] {
        [
            x.clamp(self.vx[0], self.vx[1]),
            y.clamp(self.vy[0], self.vy[1]),
            w.clamp(self.yaw_rate[0], self.yaw_rate[1]),
        ]
    }

    /// Clamp a command's values into the ranges (requests pass unchanged).
    pub fn clamp(&self, c: Command) -> Command {
        let cl = |v: f64, r: [f64; 2]| v.clamp(r[0], r[1]);
        match c {
            Command::Velocity(v) => Command::Velocity(self.clamp_velocity(v)),
            Command::Height(h) => Command::Height(cl(h, self.h)),
            Command::Clearance(g) => Command::Clearance(cl(g, self.g_c)),
            other => other,
        }
    }
}

/// Where commands come from. `poll` must not block and must not allocate: it is called
/// from the 1 kHz thread.
pub trait CommandSource: Send {
    /// The next pending command, if any.
    fn poll(&mut self) -> Option<Command>;
}

/// Commands sent through a channel (tests, other threads).
#[derive(Debug)]
pub struct ChannelCommands(pub mpsc::Receiver<Command>);

impl ChannelCommands {
    /// A source and the sender feeding it.
    pub fn new() -> (mpsc::Sender<Command>, Self) {
        let (tx, rx) = mpsc::channel();
        (tx, Self(rx))
    }
}

impl CommandSource for ChannelCommands {
    fn poll(&mut self) -> Option<Command> {
        self.0.try_recv().ok()
    }
}

/// No commands at all.
#[derive(Debug, Default)]
pub struct NoCommands;

impl CommandSource for NoCommands {
    fn poll(&mut self) -> Option<Command> {
        None
    }
}

/// Lines from stdin, parsed on a reader thread (bad lines are logged and skipped). End of
/// input sends nothing (the robot keeps its state; stop with `stop` or Ctrl-C).
pub fn stdin_commands() -> ChannelCommands {
    let (tx, src) = ChannelCommands::new();
    std::thread::Builder::new()
        .name("stdin-commands".into())
        .spawn(move || {
            use std::io::BufRead;
            for line in std::io::stdin().lock().lines() {
                let Ok(line) = line else { break };
                match parse_line(&line) {
                    Ok(c) => {
                        if tx.send(c).is_err() {
                            break;
                        }
                    }
                    Err(e) => tracing::warn!(%e, "ignored command line"),
                }
            }
        })
        .ok();
    src
}

/// Several sources, polled in order (e.g. stdin and the zenoh command key).
pub struct MergedCommands(pub Vec<Box<dyn CommandSource>>);

impl CommandSource for MergedCommands {
    fn poll(&mut self) -> Option<Command> {
        self.0.iter_mut().find_map(|s| s.poll())
    }
}

/// The [`Command`]s of one [`RobotCommand`] (module doc); returns how many of `out` are set.
pub fn expand_robot_command(rc: &RobotCommand, out: &mut [Command; 3]) -> usize {
    if rc.stop {
        out[0] = Command::Stop;
        return 1;
    }
    out[0] = Command::Velocity([rc.vx as f64, rc.vy as f64, rc.yaw_rate as f64]);
    out[1] = Command::Height(rc.h as f64);
    out[2] = Command::Clearance(rc.g_c as f64);
    3
}

/// Counters of a [`robot_commands`] queue.
#[derive(Debug, Default)]
pub struct RobotCommandCounters {
    /// Accepted into the queue.
    pub queued: AtomicU64,
    /// Dropped because the queue was full.
    pub dropped_full: AtomicU64,
}

/// The producer side (the zenoh callback): never blocks.
#[derive(Debug, Clone)]
pub struct RobotCommandSender {
    tx: mpsc::SyncSender<RobotCommand>,
    /// Counters shared with the owner.
    pub counters: Arc<RobotCommandCounters>,
}

impl RobotCommandSender {
    /// Queue `rc`; when the queue is full it is dropped and counted. False when dropped
    /// (full, or the runtime is gone).
    pub fn offer(&self, rc: RobotCommand) -> bool {
        match self.tx.try_send(rc) {
            Ok(()) => {
                self.counters.queued.fetch_add(1, Ordering::Relaxed);
                true
            }
            Err(_) => {
                self.counters.dropped_full.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }
}

/// The consumer side, polled by the 1 kHz thread: `try_recv` on a bounded channel and a
/// fixed 3-slot expansion buffer — no allocation, no blocking.
#[derive(Debug)]
pub struct RobotCommands {
    rx: mpsc::Receiver<RobotCommand>,
    buf: [Command; 3],
    len: usize,
    next: usize,
}

/// A bounded queue of `capacity` [`RobotCommand`]s: the sender for the zenoh callback and
/// the [`CommandSource`] for the runtime.
pub fn robot_commands(capacity: usize) -> (RobotCommandSender, RobotCommands) {
    let (tx, rx) = mpsc::sync_channel(capacity.max(1));
    (
        RobotCommandSender {
            tx,
            counters: Arc::new(RobotCommandCounters::default()),
        },
        RobotCommands {
            rx,
            buf: [Command::Stop; 3],
            len: 0,
            next: 0,
        },
    )
}

impl CommandSource for RobotCommands {
    fn poll(&mut self) -> Option<Command> {
        if self.next >= self.len {
            let rc = self.rx.try_recv().ok()?;
            self.len = expand_robot_command(&rc, &mut self.buf);
            self.next = 0;
        }
        let c = self.buf[self.next];
        self.next += 1;
        Some(c)
    }
}

//! One MCAP file per run, written by a writer thread so the 1 kHz thread never blocks:
//! records go through a bounded channel ([`LogSink::record`] uses `try_send`: when the
//! channel is full the record is dropped and counted, never waited for).
//!
//! Channels (message encoding `json`, schema encoding `jsonschema`):
//!
//! | topic | schema | rate |
//! |---|---|---|
//! | `/lowstate` | `cpgrl.LowState` (IMU, q/dq/tauEst ×12, foot forces, tick) | 1 kHz |
//! | `/lowcmd` | `cpgrl.LowCmd` (mode, q, dq, kp, kd, tau ×12) | 1 kHz |
//! | `/cpg` | `cpgrl.CpgState` (r, ṙ, θ, θ̇, φ, φ̇, h, g_c, command) | 1 kHz |
//! | `/estimator` | `cpgrl.Estimate` (v body/world, pos, stance, var) | 1 kHz |
//! | `/timing` | `cpgrl.Timing` (tick period and work µs, mode) | 1 kHz |
//! | `/observation` | `cpgrl.Observation` | policy rate |
//! | `/action` | `cpgrl.Action` | policy rate |
//! | `/fsm` | `foxglove.Log` (every transition with its reason, `name` "safety"; policy loads and refusals, `name` "policy") | on event |
//! | `/tf` | `foxglove.FrameTransforms` (`world` → `base` from the estimator + IMU) | 100 Hz |
//!
//! Log time = run time since start (ns), so Foxglove plots align across channels.

use crate::a1::{LowCmd, LowState};
use crate::cpg::CpgState;
use crate::estimator::Estimate;
use crate::safety::{Mode, Reason, Transition};
use crate::{NUM_JOINTS, NUM_LEGS};
use mcap::records::MessageHeader;
use mcap::{WriteOptions, Writer};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;
use thiserror::Error;

/// Largest observation logged.
pub const MAX_OBS: usize = 128;

/// Logging errors.
#[derive(Debug, Error)]
pub enum LogError {
    /// File error.
    #[error("log file {path}: {err}")]
    Io {
        /// File.
        path: PathBuf,
        /// Error.
        err: std::io::Error,
    },
    /// MCAP error.
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    /// JSON error.
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
}

/// One 1 kHz record.
#[derive(Debug, Clone, Copy)]
pub struct TickRecord {
    /// Run time (s).
    pub t: f64,
    /// Mode.
    pub mode: Mode,
    /// Newest LowState.
    pub low_state: LowState,
    /// Command sent.
    pub low_cmd: LowCmd,
    /// Oscillators.
    pub cpg: CpgState,
    /// Body height and clearance in use.
    pub h_gc: [f64; 2],
    /// Velocity command.
    pub command: [f64; 3],
    /// Estimator output.
    pub est: Estimate,
    /// Base orientation used (w, x, y, z).
    pub quat: [f64; 4],
    /// Tick period (µs).
    pub period_us: f32,
    /// Work time of the previous tick (µs).
    pub work_us: f32,
}

/// One policy-rate record.
#[derive(Debug, Clone, Copy)]
pub struct PolicyRecord {
    /// Run time (s).
    pub t: f64,
    /// Observation (first `len` values).
    pub obs: [f32; MAX_OBS],
    /// Observation length.
    pub len: usize,
    /// Network output.
    pub action: [f32; 12],
    /// Inference time (µs).
    pub inference_us: f32,
}

/// Longest event text (bytes, UTF-8; longer texts are cut at a character boundary).
pub const EVENT_TEXT: usize = 200;

/// A text event (policy installed / refused) held by value, so it can be logged from the
/// 1 kHz thread without allocating.
#[derive(Debug, Clone, Copy)]
pub struct EventRecord {
    /// Run time (s).
    pub t: f64,
    /// foxglove.Log level (2 INFO, 3 WARNING, 4 ERROR).
    pub level: u8,
    text: [u8; EVENT_TEXT],
    len: usize,
}

struct FixedBuf<'a> {
    buf: &'a mut [u8; EVENT_TEXT],
    len: usize,
}

impl std::fmt::Write for FixedBuf<'_> {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        for c in s.chars() {
            let n = c.len_utf8();
            if self.len + n > EVENT_TEXT {
                return Err(std::fmt::Error);
            }
            c.encode_utf8(&mut self.buf[self.len..self.len + n]);
            self.len += n;
        }
        Ok(())
    }
}

impl EventRecord {
    /// An event with `text` (cut to [`EVENT_TEXT`] bytes).
    pub fn new(t: f64, level: u8, text: &str) -> Self {
        Self::fmt(t, level, format_args!("{text}"))
    }

    /// An event formatted into the fixed buffer (no allocation).
    pub fn fmt(t: f64, level: u8, args: std::fmt::Arguments<'_>) -> Self {
        let mut text = [0u8; EVENT_TEXT];
        let mut w = FixedBuf {
            buf: &mut text,
            len: 0,
        };
        let _ = std::fmt::Write::write_fmt(&mut w, args);
        let len = w.len;
        Self {
            t,
            level,
            text,
            len,
        }
    }

    /// The text.
    pub fn text(&self) -> &str {
        std::str::from_utf8(&self.text[..self.len]).unwrap_or("")
    }
}

/// Anything the robot logs. Variants are held by value on purpose: boxing would
/// allocate in the 1 kHz path (the channel's slots are allocated once).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
pub enum LogRecord {
    /// 1 kHz.
    Tick(TickRecord),
    /// Policy rate.
    Policy(PolicyRecord),
    /// A state-machine transition.
    Transition(Transition),
    /// A policy event.
    Event(EventRecord),
}

/// The sending side, cloned into every thread that logs.
#[derive(Debug, Clone)]
pub struct LogSink {
    tx: SyncSender<LogRecord>,
    dropped: Arc<AtomicU64>,
}

impl LogSink {
    /// Hand a record to the writer; dropped (and counted) when the channel is full.
    #[inline]
    pub fn record(&self, r: LogRecord) {
        match self.tx.try_send(r) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// A sink whose receiver the caller keeps (tests).
    pub fn channel(capacity: usize) -> (Self, Receiver<LogRecord>) {
        let (tx, rx) = sync_channel(capacity);
        (
            Self {
                tx,
                dropped: Arc::new(AtomicU64::new(0)),
            },
            rx,
        )
    }
}

/// Summary of a finished log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogSummary {
    /// Messages written.
    pub messages: u64,
    /// Records dropped because the channel was full.
    pub dropped: u64,
}

/// The writer thread.
pub struct RunLog {
    sink: LogSink,
    handle: Option<JoinHandle<Result<u64, LogError>>>,
}

impl RunLog {
    /// Create `path` and start the writer thread with a channel of `capacity` records.
    pub fn create(path: &Path, capacity: usize) -> Result<Self, LogError> {
        let file = File::create(path).map_err(|err| LogError::Io {
            path: path.to_path_buf(),
            err,
        })?;
        let writer = McapLog::new(BufWriter::new(file))?;
        let (sink, rx) = LogSink::channel(capacity);
        let handle = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || writer.run(rx))
            .map_err(|err| LogError::Io {
                path: path.to_path_buf(),
                err,
            })?;
        Ok(Self {
            sink,
            handle: Some(handle),
        })
    }

    /// A sink for the threads that log.
    pub fn sink(&self) -> LogSink {
        self.sink.clone()
    }

    /// Close the channel (after every sink clone is dropped), finish the file.
    pub fn finish(mut self) -> Result<LogSummary, LogError> {
        let dropped = self.sink.dropped();
        let (tx, _) = sync_channel(1);
        self.sink.tx = tx; // drop our sender
        let messages = match self.handle.take() {
            Some(h) => h.join().unwrap_or(Ok(0))?,
            None => 0,
        };
        Ok(LogSummary { messages, dropped })
    }
}

struct Channels {
    low_state: u16,
    low_cmd: u16,
    cpg: u16,
    est: u16,
    timing: u16,
    obs: u16,
    action: u16,
    fsm: u16,
    tf: u16,
}

struct McapLog {
    w: Writer<BufWriter<File>>,
    ch: Channels,
    seq: u32,
    messages: u64,
    ticks: u64,
}

fn obj_schema(title: &str) -> String {
    serde_json::json!({"type": "object", "title": title}).to_string()
}

fn time_schema() -> serde_json::Value {
    serde_json::json!({
        "type": "object",
        "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}
    })
}

fn log_schema() -> String {
    serde_json::json!({
        "title": "foxglove.Log",
        "type": "object",
        "properties": {
            "timestamp": time_schema(),
            "level": {"type": "integer", "description": "0 UNKNOWN, 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL"},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer"}
        }
    })
    .to_string()
}

fn tf_schema() -> String {
    let v3 = serde_json::json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}});
    let q = serde_json::json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"},
        "w": {"type": "number"}}});
    serde_json::json!({
        "title": "foxglove.FrameTransforms",
        "type": "object",
        "properties": {"transforms": {"type": "array", "items": {
            "type": "object",
            "properties": {
                "timestamp": time_schema(),
                "parent_frame_id": {"type": "string"},
                "child_frame_id": {"type": "string"},
                "translation": v3,
                "rotation": q
            }
        }}}
    })
    .to_string()
}

#[derive(Serialize)]
struct Stamp {
    sec: u64,
    nsec: u32,
}

fn stamp(t: f64) -> Stamp {
    let ns = (t.max(0.0) * 1e9) as u64;
    Stamp {
        sec: ns / 1_000_000_000,
        nsec: (ns % 1_000_000_000) as u32,
    }
}

#[derive(Serialize)]
struct LowStateJson {
    tick: u32,
    quaternion: [f32; 4],
    gyroscope: [f32; 3],
    accelerometer: [f32; 3],
    rpy: [f32; 3],
    q: [f32; NUM_JOINTS],
    dq: [f32; NUM_JOINTS],
    tau_est: [f32; NUM_JOINTS],
    foot_force: [i16; NUM_LEGS],
}

#[derive(Serialize)]
struct LowCmdJson {
    mode: [u8; NUM_JOINTS],
    q: [f32; NUM_JOINTS],
    dq: [f32; NUM_JOINTS],
    kp: [f32; NUM_JOINTS],
    kd: [f32; NUM_JOINTS],
    tau: [f32; NUM_JOINTS],
}

#[derive(Serialize)]
struct CpgJson {
    r: [f64; NUM_LEGS],
    r_dot: [f64; NUM_LEGS],
    theta: [f64; NUM_LEGS],
    theta_dot: [f64; NUM_LEGS],
    phi: [f64; NUM_LEGS],
    phi_dot: [f64; NUM_LEGS],
    h: f64,
    g_c: f64,
    command: [f64; 3],
}

#[derive(Serialize)]
struct EstJson {
    v_body: [f64; 3],
    v_world: [f64; 3],
    pos: [f64; 3],
    stance: u8,
    var: [f64; 3],
}

#[derive(Serialize)]
struct TimingJson {
    period_us: f32,
    work_us: f32,
    mode: &'static str,
}

impl McapLog {
    fn new(out: BufWriter<File>) -> Result<Self, LogError> {
        let mut w = Writer::with_options(out, WriteOptions::new().profile("cpgrl-robot"))?;
        let mut add = |topic: &str, schema_name: &str, schema: String| {
            let sid = w.add_schema(schema_name, "jsonschema", schema.as_bytes())?;
            w.add_channel(sid, topic, "json", &BTreeMap::new())
        };
        let ch = Channels {
            low_state: add("/lowstate", "cpgrl.LowState", obj_schema("cpgrl.LowState"))?,
            low_cmd: add("/lowcmd", "cpgrl.LowCmd", obj_schema("cpgrl.LowCmd"))?,
            cpg: add("/cpg", "cpgrl.CpgState", obj_schema("cpgrl.CpgState"))?,
            est: add("/estimator", "cpgrl.Estimate", obj_schema("cpgrl.Estimate"))?,
            timing: add("/timing", "cpgrl.Timing", obj_schema("cpgrl.Timing"))?,
            obs: add(
                "/observation",
                "cpgrl.Observation",
                obj_schema("cpgrl.Observation"),
            )?,
            action: add("/action", "cpgrl.Action", obj_schema("cpgrl.Action"))?,
            fsm: add("/fsm", "foxglove.Log", log_schema())?,
            tf: add("/tf", "foxglove.FrameTransforms", tf_schema())?,
        };
        Ok(Self {
            w,
            ch,
            seq: 0,
            messages: 0,
            ticks: 0,
        })
    }

    fn put<T: Serialize>(&mut self, channel: u16, t: f64, msg: &T) -> Result<(), LogError> {
        let data = serde_json::to_vec(msg)?;
        let ns = (t.max(0.0) * 1e9) as u64;
        self.w.write_to_known_channel(
            &MessageHeader {
                channel_id: channel,
                sequence: self.seq,
                log_time: ns,
                publish_time: ns,
            },
            &data,
        )?;
        self.seq = self.seq.wrapping_add(1);
        self.messages += 1;
        Ok(())
    }

    fn run(mut self, rx: Receiver<LogRecord>) -> Result<u64, LogError> {
        for r in rx.iter() {
            self.write(r)?;
        }
        self.w.finish()?;
        Ok(self.messages)
    }

    fn write(&mut self, r: LogRecord) -> Result<(), LogError> {
        match r {
            LogRecord::Tick(k) => {
                let s = &k.low_state;
                let m = &s.motor_state;
                let ls = LowStateJson {
                    tick: s.tick,
                    quaternion: s.imu.quaternion,
                    gyroscope: s.imu.gyroscope,
                    accelerometer: s.imu.accelerometer,
                    rpy: s.imu.rpy,
                    q: std::array::from_fn(|j| m[j].q),
                    dq: std::array::from_fn(|j| m[j].dq),
                    tau_est: std::array::from_fn(|j| m[j].tau_est),
                    foot_force: s.foot_force,
                };
                self.put(self.ch.low_state, k.t, &ls)?;
                let c = &k.low_cmd.motor_cmd;
                let lc = LowCmdJson {
                    mode: std::array::from_fn(|j| c[j].mode),
                    q: std::array::from_fn(|j| c[j].q),
                    dq: std::array::from_fn(|j| c[j].dq),
                    kp: std::array::from_fn(|j| c[j].kp),
                    kd: std::array::from_fn(|j| c[j].kd),
                    tau: std::array::from_fn(|j| c[j].tau),
                };
                self.put(self.ch.low_cmd, k.t, &lc)?;
                let p = &k.cpg;
                let cpg = CpgJson {
                    r: p.r,
                    r_dot: p.r_dot,
                    theta: p.theta,
                    theta_dot: p.theta_dot,
                    phi: p.phi,
                    phi_dot: p.phi_dot,
                    h: k.h_gc[0],
                    g_c: k.h_gc[1],
                    command: k.command,
                };
                self.put(self.ch.cpg, k.t, &cpg)?;
                let e = &k.est;
                let est = EstJson {
                    v_body: e.v_body,
                    v_world: e.v_world,
                    pos: e.pos,
                    stance: e.stance,
                    var: e.var,
                };
                self.put(self.ch.est, k.t, &est)?;
                let timing = TimingJson {
                    period_us: k.period_us,
                    work_us: k.work_us,
                    mode: k.mode.name(),
                };
                self.put(self.ch.timing, k.t, &timing)?;
                if self.ticks.is_multiple_of(10) {
                    let [w, x, y, z] = k.quat;
                    let tf = serde_json::json!({"transforms": [{
                        "timestamp": stamp(k.t),
                        "parent_frame_id": "world",
                        "child_frame_id": "base",
                        "translation": {"x": e.pos[0], "y": e.pos[1], "z": e.pos[2]},
                        "rotation": {"x": x, "y": y, "z": z, "w": w}
                    }]});
                    self.put(self.ch.tf, k.t, &tf)?;
                }
                self.ticks += 1;
            }
            LogRecord::Policy(p) => {
                let n = p.len.min(MAX_OBS);
                let obs = serde_json::json!({"obs": &p.obs[..n], "inference_us": p.inference_us});
                self.put(self.ch.obs, p.t, &obs)?;
                let act = serde_json::json!({"action": p.action});
                self.put(self.ch.action, p.t, &act)?;
            }
            LogRecord::Transition(tr) => {
                let level = match tr.reason {
                    Reason::Operator(_) => 2,
                    Reason::Fault(_) => 4,
                };
                let msg = serde_json::json!({
                    "timestamp": stamp(tr.t),
                    "level": level,
                    "message": tr.to_string(),
                    "name": "safety",
                    "file": "deploy/src/safety.rs",
                    "line": 0
                });
                self.put(self.ch.fsm, tr.t, &msg)?;
            }
            LogRecord::Event(e) => {
                let msg = serde_json::json!({
                    "timestamp": stamp(e.t),
                    "level": e.level,
                    "message": e.text(),
                    "name": "policy",
                    "file": "deploy/src/runtime.rs",
                    "line": 0
                });
                self.put(self.ch.fsm, e.t, &msg)?;
            }
        }
        Ok(())
    }
}

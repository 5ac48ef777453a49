//! Versioned wire messages: one fixed binary header + one payload per zenoh sample.
//!
//! # Header (52 bytes, all integers little-endian)
//!
//! | offset | size | field | notes |
//! |---:|---:|---|---|
//! | 0 | 4 | magic | `b"CPGR"` |
//! | 4 | 2 | format version | [`FORMAT_VERSION`] (= 2); any other value is rejected |
//! | 6 | 2 | kind | [`Kind`] as u16 |
//! | 8 | 8 | run id hash | [`RunHash::of`]: first 8 bytes (LE) of SHA-256(run id UTF-8) |
//! | 16 | 4 | sender id | actor id for actors; 0 for the learner by convention |
//! | 20 | 8 | incarnation | random per process start ([`new_incarnation`]), never 0 |
//! | 28 | 8 | policy version | version the sender acted on / publishes |
//! | 36 | 8 | sequence number | per sender incarnation, starts at 0, +1 per message ([`Outbox`]) |
//! | 44 | 4 | payload length | bytes after the header; must equal the sample length − 52 |
//! | 48 | 4 | checksum | CRC-32 (IEEE 802.3 / zlib polynomial, `crc32fast`) of bytes 0..48 followed by the payload |
//! | 52 | n | payload | per kind, below |
//!
//! The checksum detects corruption, not forgery: policies carry an Ed25519 signature that the
//! deploy side verifies, and the router enforces who may publish what (ACL, mTLS).
//! CRC-32 was chosen over SHA-256 because it runs at memory speed (see `bench-wire`), while a
//! 600 KB trajectory chunk would spend longer in SHA-256 than on the loopback wire.
//!
//! # Payloads (little-endian; f32 arrays are IEEE-754 binary32, time-major)
//!
//! - [`RunSpec`]: `u8` encoding (1 = JSON, 2 = TOML), then UTF-8 text to the end. Opaque here.
//! - [`Policy`]: `[u8; 64]` Ed25519 signature, `[u8; 32]` signer key id, `u32` A, `f32[A]`
//!   action std (exploration noise of the actors; A = 0: none), then the policy file
//!   (`*.safetensors`, non-empty) to the end. The signature covers the file bytes only
//!   ([`crate::signing`]); the std is not part of what deploy runs. Format 1 had no std
//!   section (the policy file holds no std tensor, actors need it to explore): format 2 added it,
//!   and a format-1 message is rejected as [`RejectReason::WrongVersion`].
//! - [`TrajectoryChunk`]: seven `u32` counts `T, N, obs_dim, act_dim, R, K, E`, then
//!   `obs f32[T·N·obs_dim]`, `actions f32[T·N·act_dim]`, `log_probs f32[T·N]`,
//!   `values f32[T·N]`, `rewards f32[T·N]`, `reward_term_sums f32[R]`, `flags u8[T·N]`,
//!   `bootstrap_obs f32[N·obs_dim]`, `timeout_index u32[K]`, `timeout_obs f32[K·obs_dim]`,
//!   `episode_returns f32[E]`, `episode_lengths u32[E]`. Element `(t, n)` is at flat index
//!   `t·N + n`. See the struct for the meaning and the checks.
//! - [`Credit`]: `u32` actor id, `u64` cumulative grant, `u64` learner incarnation (20 bytes).
//! - [`Metrics`]: UTF-8 JSON text (whole payload). Opaque here.
//! - [`RobotCommand`]: `f32` vx, vy, yaw rate, h, g_c, then `u8` stop (0 or 1) (21 bytes).
//!
//! # Decoding is bounded and total
//!
//! [`Codec::decode`] never panics and never allocates more than the declared payload length,
//! which is capped per kind by [`Limits`] before anything else is read. Every rejection is a
//! [`DecodeError`] with a [`RejectReason`] that receivers count in [`RejectCounters`].

use std::collections::hash_map::RandomState;
use std::collections::{BTreeMap, HashMap};
use std::hash::{BuildHasher, Hasher};
use std::sync::atomic::{AtomicU64, Ordering};

use serde::Serialize;
use sha2::{Digest, Sha256};
use thiserror::Error;

/// First four bytes of every message.
pub const MAGIC: [u8; 4] = *b"CPGR";
/// The only format version this build reads and writes.
pub const FORMAT_VERSION: u16 = 2;
/// Size of the fixed header in bytes.
pub const HEADER_LEN: usize = 52;
/// Byte offset of the checksum inside the header.
const CHECKSUM_AT: usize = 48;

/// Bit 0 of a trajectory flag byte: the episode ended in a terminal state (no bootstrap).
pub const FLAG_TERMINATED: u8 = 1;
/// Bit 1 of a trajectory flag byte: the episode was cut by a time limit (bootstrap from the
/// observation in `timeout_obs` if present).
pub const FLAG_TRUNCATED: u8 = 2;
const FLAG_MASK: u8 = FLAG_TERMINATED | FLAG_TRUNCATED;

/// Message kind (header bytes 6..8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[repr(u16)]
pub enum Kind {
    /// [`RunSpec`].
    RunSpec = 1,
    /// [`Policy`].
    Policy = 2,
    /// [`TrajectoryChunk`].
    TrajectoryChunk = 3,
    /// [`Credit`].
    Credit = 4,
    /// [`Metrics`].
    Metrics = 5,
    /// [`RobotCommand`].
    RobotCommand = 6,
}

impl Kind {
    /// Every kind, in wire order.
    pub const ALL: [Kind; 6] = [
        Kind::RunSpec,
        Kind::Policy,
        Kind::TrajectoryChunk,
        Kind::Credit,
        Kind::Metrics,
        Kind::RobotCommand,
    ];

    /// The kind for a wire value, if known.
    pub fn from_u16(v: u16) -> Option<Kind> {
        Kind::ALL.get(usize::from(v).wrapping_sub(1)).copied()
    }
}

/// 64-bit run identifier carried in every header: the first 8 bytes (little-endian) of
/// SHA-256 of the run id's UTF-8 bytes. Computed once per process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct RunHash(pub u64);

impl RunHash {
    /// Hash of `run_id`.
    pub fn of(run_id: &str) -> RunHash {
        let d = Sha256::digest(run_id.as_bytes());
        let mut b = [0u8; 8];
        b.copy_from_slice(&d[..8]);
        RunHash(u64::from_le_bytes(b))
    }
}

/// A fresh random, non-zero incarnation id (call once per process start).
///
/// Uses std's randomly keyed SipHash (`RandomState`, seeded from the OS) over the time and pid,
/// so no extra crate is needed.
pub fn new_incarnation() -> u64 {
    let mut h = RandomState::new().build_hasher();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    h.write_u128(now);
    h.write_u32(std::process::id());
    h.finish().max(1)
}

/// Decoded header fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Message kind.
    pub kind: Kind,
    /// Run id hash.
    pub run: RunHash,
    /// Sender id.
    pub sender: u32,
    /// Sender's incarnation id.
    pub incarnation: u64,
    /// Policy version.
    pub policy_version: u64,
    /// Sequence number.
    pub seq: u64,
    /// Payload length in bytes.
    pub payload_len: u32,
}

/// Per-message header fields the sender chooses (kind, run and length come from the codec).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Meta {
    /// Sender id.
    pub sender: u32,
    /// Sender's incarnation id.
    pub incarnation: u64,
    /// Policy version.
    pub policy_version: u64,
    /// Sequence number.
    pub seq: u64,
}

/// Size and shape bounds the decoder enforces (and the encoder checks before sending).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Limits {
    /// Max payload bytes of a [`RunSpec`].
    pub max_run_spec: u32,
    /// Max payload bytes of a [`Policy`].
    pub max_policy: u32,
    /// Max payload bytes of a [`TrajectoryChunk`].
    pub max_trajectory: u32,
    /// Max payload bytes of a [`Metrics`].
    pub max_metrics: u32,
    /// Max `T` of a chunk.
    pub max_steps: u32,
    /// Max `N` of a chunk.
    pub max_envs: u32,
    /// Max observation dimension.
    pub max_obs_dim: u32,
    /// Max action dimension.
    pub max_act_dim: u32,
    /// Max number of reward terms `R`.
    pub max_reward_terms: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_run_spec: 1 << 20,
            max_policy: 64 << 20,
            max_trajectory: 64 << 20,
            max_metrics: 1 << 20,
            max_steps: 4096,
            max_envs: 65_536,
            max_obs_dim: 4096,
            max_act_dim: 256,
            max_reward_terms: 64,
        }
    }
}

impl Limits {
    /// Max payload bytes for `kind` (fixed-size kinds: their exact size).
    pub fn max_payload(&self, kind: Kind) -> u32 {
        match kind {
            Kind::RunSpec => self.max_run_spec,
            Kind::Policy => self.max_policy,
            Kind::TrajectoryChunk => self.max_trajectory,
            Kind::Credit => Credit::WIRE_LEN as u32,
            Kind::Metrics => self.max_metrics,
            Kind::RobotCommand => RobotCommand::WIRE_LEN as u32,
        }
    }
}

/// Why a message was rejected (one counter each in [`RejectCounters`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum RejectReason {
    /// Shorter than the header or than the declared payload.
    Truncated,
    /// Longer than header + declared payload, or bytes left after the payload fields.
    TrailingBytes,
    /// Magic is not `CPGR`.
    BadMagic,
    /// Unsupported format version.
    WrongVersion,
    /// Unknown kind value.
    UnknownKind,
    /// A known kind, but not the one the receiver expects on this key.
    WrongKind,
    /// Declared payload larger than the limit for its kind.
    Oversized,
    /// CRC mismatch.
    BadChecksum,
    /// Message of another run.
    WrongRun,
    /// NaN or ±Inf in an f32 field.
    NonFinite,
    /// Zero/absurd dimensions, inconsistent lengths, bad flag bits, bad enum values, bad indices.
    BadShape,
    /// Text field is not UTF-8.
    InvalidUtf8,
    /// Duplicate or out-of-order sequence number ([`SeqFilter`]).
    Stale,
}

impl RejectReason {
    /// Every reason, in counter order.
    pub const ALL: [RejectReason; 13] = [
        RejectReason::Truncated,
        RejectReason::TrailingBytes,
        RejectReason::BadMagic,
        RejectReason::WrongVersion,
        RejectReason::UnknownKind,
        RejectReason::WrongKind,
        RejectReason::Oversized,
        RejectReason::BadChecksum,
        RejectReason::WrongRun,
        RejectReason::NonFinite,
        RejectReason::BadShape,
        RejectReason::InvalidUtf8,
        RejectReason::Stale,
    ];

    /// Stable snake_case name (metrics key).
    pub fn name(self) -> &'static str {
        match self {
            RejectReason::Truncated => "truncated",
            RejectReason::TrailingBytes => "trailing_bytes",
            RejectReason::BadMagic => "bad_magic",
            RejectReason::WrongVersion => "wrong_version",
            RejectReason::UnknownKind => "unknown_kind",
            RejectReason::WrongKind => "wrong_kind",
            RejectReason::Oversized => "oversized",
            RejectReason::BadChecksum => "bad_checksum",
            RejectReason::WrongRun => "wrong_run",
            RejectReason::NonFinite => "non_finite",
            RejectReason::BadShape => "bad_shape",
            RejectReason::InvalidUtf8 => "invalid_utf8",
            RejectReason::Stale => "stale",
        }
    }
}

/// A rejected message.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DecodeError {
    /// Fewer bytes than needed for the header or a field.
    #[error("truncated {field}: need {need} bytes, have {have}")]
    Truncated {
        /// What was being read.
        field: &'static str,
        /// Bytes needed.
        need: usize,
        /// Bytes available.
        have: usize,
    },
    /// Bytes beyond the end of the message or of the payload fields.
    #[error("{extra} trailing bytes after {field}")]
    TrailingBytes {
        /// Where the extra bytes start.
        field: &'static str,
        /// How many.
        extra: usize,
    },
    /// Wrong magic.
    #[error("bad magic {0:02x?}")]
    BadMagic([u8; 4]),
    /// Unsupported format version.
    #[error("unsupported format version {got} (this build speaks {FORMAT_VERSION})")]
    WrongVersion {
        /// Version on the wire.
        got: u16,
    },
    /// Unknown kind value.
    #[error("unknown message kind {0}")]
    UnknownKind(u16),
    /// Known but unexpected kind.
    #[error("expected a {expected:?} message, got {got:?}")]
    WrongKind {
        /// What the receiver wanted.
        expected: Kind,
        /// What arrived.
        got: Kind,
    },
    /// Declared payload above the kind's limit.
    #[error("{kind:?} payload of {len} bytes exceeds the limit of {max}")]
    Oversized {
        /// Kind.
        kind: Kind,
        /// Declared length.
        len: u64,
        /// Limit.
        max: u32,
    },
    /// CRC mismatch.
    #[error("bad checksum: header says {wire:#010x}, computed {computed:#010x}")]
    BadChecksum {
        /// Checksum on the wire.
        wire: u32,
        /// Checksum computed over the received bytes.
        computed: u32,
    },
    /// Message of another run.
    #[error("message of run {got:#018x}, expected {expected:#018x}")]
    WrongRun {
        /// Our run.
        expected: u64,
        /// The message's run.
        got: u64,
    },
    /// NaN or ±Inf.
    #[error("non-finite value in {field} at index {index}")]
    NonFinite {
        /// Array name.
        field: &'static str,
        /// Flat index of the first bad value.
        index: usize,
    },
    /// Inconsistent or out-of-range shape / value.
    #[error("bad shape: {field}: {detail}")]
    BadShape {
        /// Field.
        field: &'static str,
        /// What is wrong.
        detail: String,
    },
    /// Text is not UTF-8.
    #[error("{field} is not valid UTF-8")]
    InvalidUtf8 {
        /// Field.
        field: &'static str,
    },
    /// Duplicate / reordered sequence number.
    #[error("stale sequence number {seq} from sender {sender} (last accepted {last})")]
    Stale {
        /// Sender id.
        sender: u32,
        /// Received sequence number.
        seq: u64,
        /// Last accepted sequence number.
        last: u64,
    },
}

impl DecodeError {
    /// The counter bucket.
    pub fn reason(&self) -> RejectReason {
        match self {
            DecodeError::Truncated { .. } => RejectReason::Truncated,
            DecodeError::TrailingBytes { .. } => RejectReason::TrailingBytes,
            DecodeError::BadMagic(_) => RejectReason::BadMagic,
            DecodeError::WrongVersion { .. } => RejectReason::WrongVersion,
            DecodeError::UnknownKind(_) => RejectReason::UnknownKind,
            DecodeError::WrongKind { .. } => RejectReason::WrongKind,
            DecodeError::Oversized { .. } => RejectReason::Oversized,
            DecodeError::BadChecksum { .. } => RejectReason::BadChecksum,
            DecodeError::WrongRun { .. } => RejectReason::WrongRun,
            DecodeError::NonFinite { .. } => RejectReason::NonFinite,
            DecodeError::BadShape { .. } => RejectReason::BadShape,
            DecodeError::InvalidUtf8 { .. } => RejectReason::InvalidUtf8,
            DecodeError::Stale { .. } => RejectReason::Stale,
        }
    }
}

fn bad_shape(field: &'static str, detail: impl Into<String>) -> DecodeError {
    DecodeError::BadShape {
        field,
        detail: detail.into(),
    }
}

/// Why a message could not be encoded (the sender would have produced a rejectable message).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EncodeError {
    /// The payload fails the same checks the receiver applies.
    #[error("refusing to encode invalid {kind:?}: {source}")]
    Invalid {
        /// Kind.
        kind: Kind,
        /// The check that failed.
        #[source]
        source: DecodeError,
    },
}

/// Atomic per-reason reject counters plus an accepted counter; share one per receiver.
#[derive(Debug, Default)]
pub struct RejectCounters {
    accepted: AtomicU64,
    rejected: [AtomicU64; RejectReason::ALL.len()],
}

/// A point-in-time copy of [`RejectCounters`] (serializes to JSON for the metrics channel).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct RejectSnapshot {
    /// Messages accepted.
    pub accepted: u64,
    /// Total rejected.
    pub rejected_total: u64,
    /// Rejected per reason name (every reason present, zeros included).
    pub rejected: BTreeMap<&'static str, u64>,
}

impl RejectCounters {
    /// All zero.
    pub fn new() -> Self {
        Self::default()
    }

    /// Count one rejection.
    pub fn record(&self, err: &DecodeError) {
        self.rejected[err.reason() as usize].fetch_add(1, Ordering::Relaxed);
    }

    /// Count one accepted message.
    pub fn accept(&self) {
        self.accepted.fetch_add(1, Ordering::Relaxed);
    }

    /// Rejections for one reason so far.
    pub fn get(&self, reason: RejectReason) -> u64 {
        self.rejected[reason as usize].load(Ordering::Relaxed)
    }

    /// Accepted so far.
    pub fn accepted(&self) -> u64 {
        self.accepted.load(Ordering::Relaxed)
    }

    /// Count the outcome of a decode and pass it through (logs rejections at debug level).
    pub fn observe<T>(&self, r: Result<T, DecodeError>) -> Result<T, DecodeError> {
        match &r {
            Ok(_) => self.accept(),
            Err(e) => {
                tracing::debug!(reason = e.reason().name(), error = %e, "message rejected");
                self.record(e);
            }
        }
        r
    }

    /// Copy of all counters.
    pub fn snapshot(&self) -> RejectSnapshot {
        let rejected: BTreeMap<_, _> = RejectReason::ALL
            .iter()
            .map(|&r| (r.name(), self.get(r)))
            .collect();
        RejectSnapshot {
            accepted: self.accepted(),
            rejected_total: rejected.values().sum(),
            rejected,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Byte reader / writer helpers (bounds-checked; no panics)

/// Bounds-checked little-endian reader over one payload.
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn new(buf: &'a [u8]) -> Self {
        Reader { buf, pos: 0 }
    }

    fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    fn take(&mut self, field: &'static str, n: usize) -> Result<&'a [u8], DecodeError> {
        if n > self.remaining() {
            return Err(DecodeError::Truncated {
                field,
                need: n,
                have: self.remaining(),
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const K: usize>(&mut self, field: &'static str) -> Result<[u8; K], DecodeError> {
        let mut a = [0u8; K];
        a.copy_from_slice(self.take(field, K)?);
        Ok(a)
    }

    fn u8(&mut self, field: &'static str) -> Result<u8, DecodeError> {
        Ok(self.array::<1>(field)?[0])
    }

    fn u32(&mut self, field: &'static str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.array(field)?))
    }

    fn u64(&mut self, field: &'static str) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.array(field)?))
    }

    fn f32(&mut self, field: &'static str) -> Result<f32, DecodeError> {
        let x = f32::from_le_bytes(self.array(field)?);
        if !x.is_finite() {
            return Err(DecodeError::NonFinite { field, index: 0 });
        }
        Ok(x)
    }

    fn f32s(&mut self, field: &'static str, n: usize) -> Result<Vec<f32>, DecodeError> {
        let nbytes = n
            .checked_mul(4)
            .ok_or_else(|| bad_shape(field, "length overflows"))?;
        let b = self.take(field, nbytes)?;
        let v: Vec<f32> = b
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        check_finite(field, &v)?;
        Ok(v)
    }

    fn u32s(&mut self, field: &'static str, n: usize) -> Result<Vec<u32>, DecodeError> {
        let nbytes = n
            .checked_mul(4)
            .ok_or_else(|| bad_shape(field, "length overflows"))?;
        let b = self.take(field, nbytes)?;
        Ok(b.chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }

    fn rest(&mut self) -> &'a [u8] {
        let s = &self.buf[self.pos..];
        self.pos = self.buf.len();
        s
    }

    fn finish(&self, field: &'static str) -> Result<(), DecodeError> {
        match self.remaining() {
            0 => Ok(()),
            extra => Err(DecodeError::TrailingBytes { field, extra }),
        }
    }
}

fn check_finite(field: &'static str, xs: &[f32]) -> Result<(), DecodeError> {
    // Fast path: a branch-free fold the compiler vectorizes; locate the index only on failure.
    if xs.iter().fold(true, |ok, x| ok & x.is_finite()) {
        return Ok(());
    }
    let index = xs.iter().position(|x| !x.is_finite()).unwrap_or(0);
    Err(DecodeError::NonFinite { field, index })
}

fn put_u32(out: &mut Vec<u8>, x: u32) {
    out.extend_from_slice(&x.to_le_bytes());
}

fn put_u64(out: &mut Vec<u8>, x: u64) {
    out.extend_from_slice(&x.to_le_bytes());
}

fn put_f32s(out: &mut Vec<u8>, xs: &[f32]) {
    let start = out.len();
    out.resize(start + 4 * xs.len(), 0);
    for (dst, x) in out[start..].chunks_exact_mut(4).zip(xs) {
        dst.copy_from_slice(&x.to_le_bytes());
    }
}

fn put_u32s(out: &mut Vec<u8>, xs: &[u32]) {
    let start = out.len();
    out.resize(start + 4 * xs.len(), 0);
    for (dst, x) in out[start..].chunks_exact_mut(4).zip(xs) {
        dst.copy_from_slice(&x.to_le_bytes());
    }
}

fn utf8<'a>(field: &'static str, b: &'a [u8]) -> Result<&'a str, DecodeError> {
    std::str::from_utf8(b).map_err(|_| DecodeError::InvalidUtf8 { field })
}

// ---------------------------------------------------------------------------------------------
// Payloads

/// A message body with a fixed [`Kind`].
pub trait Payload: Sized {
    /// The header kind.
    const KIND: Kind;
    /// Exact encoded payload length in bytes.
    fn encoded_len(&self) -> usize;
    /// The receiver-side checks (shapes, finiteness, limits), applied before encoding too.
    fn validate(&self, limits: &Limits) -> Result<(), DecodeError>;
    /// Append the payload bytes (assumes [`Payload::validate`] passed).
    fn write(&self, out: &mut Vec<u8>);
    /// Parse and validate a whole payload.
    fn read(r: &mut Reader<'_>, limits: &Limits) -> Result<Self, DecodeError>;
}

/// How a [`RunSpec`] body is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum SpecEncoding {
    /// JSON text.
    Json = 1,
    /// TOML text.
    Toml = 2,
}

/// The run spec: config text plus the settings the learner owns, opaque to the broker.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunSpec {
    /// Text format.
    pub encoding: SpecEncoding,
    /// UTF-8 text.
    pub text: String,
}

impl Payload for RunSpec {
    const KIND: Kind = Kind::RunSpec;
    fn encoded_len(&self) -> usize {
        1 + self.text.len()
    }
    fn validate(&self, _: &Limits) -> Result<(), DecodeError> {
        Ok(())
    }
    fn write(&self, out: &mut Vec<u8>) {
        out.push(self.encoding as u8);
        out.extend_from_slice(self.text.as_bytes());
    }
    fn read(r: &mut Reader<'_>, _: &Limits) -> Result<Self, DecodeError> {
        let encoding = match r.u8("run_spec.encoding")? {
            1 => SpecEncoding::Json,
            2 => SpecEncoding::Toml,
            v => return Err(bad_shape("run_spec.encoding", format!("unknown value {v}"))),
        };
        let text = utf8("run_spec.text", r.rest())?.to_owned();
        Ok(RunSpec { encoding, text })
    }
}

/// A policy file with its signature (verified by deploy, opaque here) and the actors'
/// exploration std.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    /// Ed25519 signature over the policy file bytes (all zero: unsigned).
    pub signature: [u8; 64],
    /// Opaque id of the signing key (e.g. the Ed25519 public key itself).
    pub signer_key_id: [u8; 32],
    /// Per-action std of the Gaussian exploration noise, `[A]` (A ≤ `max_act_dim`; every
    /// value finite and > 0). Empty for policies that are not meant for exploration (deploy).
    pub action_std: Vec<f32>,
    /// The `*.safetensors` policy file (non-empty).
    pub file: Vec<u8>,
}

impl Payload for Policy {
    const KIND: Kind = Kind::Policy;
    fn encoded_len(&self) -> usize {
        64 + 32 + 4 + 4 * self.action_std.len() + self.file.len()
    }
    fn validate(&self, limits: &Limits) -> Result<(), DecodeError> {
        if self.action_std.len() > limits.max_act_dim as usize {
            return Err(bad_shape(
                "policy.action_std",
                format!("{} > {}", self.action_std.len(), limits.max_act_dim),
            ));
        }
        check_finite("policy.action_std", &self.action_std)?;
        if let Some(i) = self.action_std.iter().position(|s| *s <= 0.0) {
            return Err(bad_shape("policy.action_std", format!("not > 0 at {i}")));
        }
        if self.file.is_empty() {
            return Err(bad_shape("policy.file", "empty"));
        }
        Ok(())
    }
    fn write(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.signature);
        out.extend_from_slice(&self.signer_key_id);
        put_u32(out, self.action_std.len() as u32);
        put_f32s(out, &self.action_std);
        out.extend_from_slice(&self.file);
    }
    fn read(r: &mut Reader<'_>, limits: &Limits) -> Result<Self, DecodeError> {
        let signature = r.array("policy.signature")?;
        let signer_key_id = r.array("policy.signer_key_id")?;
        let a = r.u32("policy.action_std_len")?;
        if a > limits.max_act_dim {
            return Err(bad_shape(
                "policy.action_std",
                format!("{a} > {}", limits.max_act_dim),
            ));
        }
        let action_std = r.f32s("policy.action_std", a as usize)?;
        let p = Policy {
            signature,
            signer_key_id,
            action_std,
            file: r.rest().to_vec(),
        };
        p.validate(limits)?;
        Ok(p)
    }
}

/// `T` steps of `N` environments from one actor, plus what the learner needs to bootstrap.
///
/// Arrays are time-major: element `(t, n)` (and its `d`-th component) is at flat index
/// `(t·N + n)·dim + d`. Checks on both encode and decode:
/// - `1 ≤ T ≤ max_steps`, `1 ≤ N ≤ max_envs`, `1 ≤ obs_dim ≤ max_obs_dim`,
///   `1 ≤ act_dim ≤ max_act_dim`, `R ≤ max_reward_terms`; every array has its exact length;
/// - every f32 is finite;
/// - `flags[i]` uses only [`FLAG_TERMINATED`] and [`FLAG_TRUNCATED`];
/// - `timeout_index` is strictly increasing, `< T·N`, and every listed step has the truncated
///   flag. `timeout_obs[k]` is the observation *after* step `timeout_index[k]` (the last state
///   before the auto-reset) for bootstrapping `V(s')` at time-outs. It is optional per step: an
///   actor may send none (`K = 0`) and the learner then falls back to its approximation;
/// - at most `T·N` finished episodes; `episode_lengths[i] ≥ 1`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrajectoryChunk {
    /// T.
    pub n_steps: u32,
    /// N.
    pub n_envs: u32,
    /// Observation dimension.
    pub obs_dim: u32,
    /// Action dimension.
    pub act_dim: u32,
    /// Observations fed to the policy at each step, `[T·N·obs_dim]`.
    pub obs: Vec<f32>,
    /// Actions taken (pre-clip samples), `[T·N·act_dim]`.
    pub actions: Vec<f32>,
    /// Behaviour log-probabilities, `[T·N]`.
    pub log_probs: Vec<f32>,
    /// Value estimates at each step, `[T·N]` (may be zeros if the learner recomputes).
    pub values: Vec<f32>,
    /// Rewards, `[T·N]`.
    pub rewards: Vec<f32>,
    /// Optional per-term reward sums over the chunk, `[R]` (R = 0: absent); names come from the run spec.
    pub reward_term_sums: Vec<f32>,
    /// Per step flags, `[T·N]`.
    pub flags: Vec<u8>,
    /// Observation after the last step, `[N·obs_dim]`.
    pub bootstrap_obs: Vec<f32>,
    /// Flat step indices `t·N + n` that timed out and carry a final observation, `[K]`.
    pub timeout_index: Vec<u32>,
    /// Final observations for those steps, `[K·obs_dim]`.
    pub timeout_obs: Vec<f32>,
    /// Undiscounted returns of the episodes that finished in this chunk, `[E]`.
    pub episode_returns: Vec<f32>,
    /// Their lengths in steps, `[E]`.
    pub episode_lengths: Vec<u32>,
}

/// Checked `a·b` for shape arithmetic.
fn mul(field: &'static str, a: usize, b: usize) -> Result<usize, DecodeError> {
    a.checked_mul(b)
        .ok_or_else(|| bad_shape(field, format!("{a}·{b} overflows")))
}

struct ChunkDims {
    tn: usize,
    obs: usize,
    act: usize,
    n_obs: usize,
    r: usize,
    k: usize,
    e: usize,
}

impl ChunkDims {
    #[allow(clippy::too_many_arguments)]
    fn check(
        l: &Limits,
        t: u32,
        n: u32,
        obs: u32,
        act: u32,
        r: u32,
        k: u32,
        e: u32,
    ) -> Result<ChunkDims, DecodeError> {
        let dim = |field, v: u32, max: u32| {
            if v == 0 || v > max {
                Err(bad_shape(field, format!("{v} not in 1..={max}")))
            } else {
                Ok(v as usize)
            }
        };
        let t = dim("chunk.n_steps", t, l.max_steps)?;
        let n = dim("chunk.n_envs", n, l.max_envs)?;
        let obs = dim("chunk.obs_dim", obs, l.max_obs_dim)?;
        let act = dim("chunk.act_dim", act, l.max_act_dim)?;
        if r > l.max_reward_terms {
            return Err(bad_shape(
                "chunk.reward_terms",
                format!("{r} > {}", l.max_reward_terms),
            ));
        }
        let tn = mul("chunk.T·N", t, n)?;
        let (k, e) = (k as usize, e as usize);
        if k > tn {
            return Err(bad_shape("chunk.timeouts", format!("{k} > T·N = {tn}")));
        }
        if e > tn {
            return Err(bad_shape("chunk.episodes", format!("{e} > T·N = {tn}")));
        }
        Ok(ChunkDims {
            tn,
            obs,
            act,
            n_obs: n,
            r: r as usize,
            k,
            e,
        })
    }

    /// Exact payload bytes for these dims (all arithmetic checked).
    fn payload_len(&self) -> Result<usize, DecodeError> {
        let f = "chunk.length";
        // (element count, element size) of every section after the seven u32 counts.
        let sections = [
            (mul(f, self.tn, self.obs)?, 4),
            (mul(f, self.tn, self.act)?, 4),
            (mul(f, self.tn, 3)?, 4),
            (self.r, 4),
            (self.tn, 1),
            (mul(f, self.n_obs, self.obs)?, 4),
            (self.k, 4),
            (mul(f, self.k, self.obs)?, 4),
            (self.e, 4),
            (self.e, 4),
        ];
        let mut total = 7 * 4usize;
        for (count, size) in sections {
            total = total
                .checked_add(mul(f, count, size)?)
                .ok_or_else(|| bad_shape(f, "overflow"))?;
        }
        Ok(total)
    }
}

impl TrajectoryChunk {
    fn dims(&self, l: &Limits) -> Result<ChunkDims, DecodeError> {
        let as_u32 = |field, v: usize| {
            u32::try_from(v).map_err(|_| bad_shape(field, format!("{v} entries")))
        };
        ChunkDims::check(
            l,
            self.n_steps,
            self.n_envs,
            self.obs_dim,
            self.act_dim,
            as_u32("chunk.reward_terms", self.reward_term_sums.len())?,
            as_u32("chunk.timeouts", self.timeout_index.len())?,
            as_u32("chunk.episodes", self.episode_returns.len())?,
        )
    }

    fn check_contents(&self, d: &ChunkDims) -> Result<(), DecodeError> {
        let len = |field: &'static str, got: usize, expected: usize| {
            if got == expected {
                Ok(())
            } else {
                Err(bad_shape(
                    field,
                    format!("length {got}, expected {expected}"),
                ))
            }
        };
        len("obs", self.obs.len(), d.tn * d.obs)?;
        len("actions", self.actions.len(), d.tn * d.act)?;
        len("log_probs", self.log_probs.len(), d.tn)?;
        len("values", self.values.len(), d.tn)?;
        len("rewards", self.rewards.len(), d.tn)?;
        len("flags", self.flags.len(), d.tn)?;
        len("bootstrap_obs", self.bootstrap_obs.len(), d.n_obs * d.obs)?;
        len("timeout_obs", self.timeout_obs.len(), d.k * d.obs)?;
        len("episode_lengths", self.episode_lengths.len(), d.e)?;
        for (field, xs) in [
            ("obs", &self.obs),
            ("actions", &self.actions),
            ("log_probs", &self.log_probs),
            ("values", &self.values),
            ("rewards", &self.rewards),
            ("reward_term_sums", &self.reward_term_sums),
            ("bootstrap_obs", &self.bootstrap_obs),
            ("timeout_obs", &self.timeout_obs),
            ("episode_returns", &self.episode_returns),
        ] {
            check_finite(field, xs)?;
        }
        if let Some(i) = self.flags.iter().position(|f| f & !FLAG_MASK != 0) {
            return Err(bad_shape(
                "flags",
                format!("unknown bits {:#04x} at {i}", self.flags[i]),
            ));
        }
        let mut prev: Option<u32> = None;
        for &ix in &self.timeout_index {
            let flag = self.flags.get(ix as usize).copied();
            if prev.is_some_and(|p| ix <= p) {
                return Err(bad_shape("timeout_index", "not strictly increasing"));
            }
            match flag {
                None => return Err(bad_shape("timeout_index", format!("{ix} ≥ T·N = {}", d.tn))),
                Some(f) if f & FLAG_TRUNCATED == 0 => {
                    return Err(bad_shape(
                        "timeout_index",
                        format!("step {ix} is not flagged truncated"),
                    ))
                }
                Some(_) => {}
            }
            prev = Some(ix);
        }
        if let Some(i) = self.episode_lengths.iter().position(|&l| l == 0) {
            return Err(bad_shape("episode_lengths", format!("zero length at {i}")));
        }
        Ok(())
    }
}

impl Payload for TrajectoryChunk {
    const KIND: Kind = Kind::TrajectoryChunk;
    fn encoded_len(&self) -> usize {
        7 * 4
            + 4 * (self.obs.len()
                + self.actions.len()
                + self.log_probs.len()
                + self.values.len()
                + self.rewards.len()
                + self.reward_term_sums.len()
                + self.bootstrap_obs.len()
                + self.timeout_index.len()
                + self.timeout_obs.len()
                + self.episode_returns.len()
                + self.episode_lengths.len())
            + self.flags.len()
    }
    fn validate(&self, limits: &Limits) -> Result<(), DecodeError> {
        let d = self.dims(limits)?;
        // Proves every shape product fits in usize (limits are user-configurable).
        d.payload_len()?;
        self.check_contents(&d)
    }
    fn write(&self, out: &mut Vec<u8>) {
        for x in [
            self.n_steps,
            self.n_envs,
            self.obs_dim,
            self.act_dim,
            self.reward_term_sums.len() as u32,
            self.timeout_index.len() as u32,
            self.episode_returns.len() as u32,
        ] {
            put_u32(out, x);
        }
        put_f32s(out, &self.obs);
        put_f32s(out, &self.actions);
        put_f32s(out, &self.log_probs);
        put_f32s(out, &self.values);
        put_f32s(out, &self.rewards);
        put_f32s(out, &self.reward_term_sums);
        out.extend_from_slice(&self.flags);
        put_f32s(out, &self.bootstrap_obs);
        put_u32s(out, &self.timeout_index);
        put_f32s(out, &self.timeout_obs);
        put_f32s(out, &self.episode_returns);
        put_u32s(out, &self.episode_lengths);
    }
    fn read(r: &mut Reader<'_>, limits: &Limits) -> Result<Self, DecodeError> {
        let t = r.u32("chunk.n_steps")?;
        let n = r.u32("chunk.n_envs")?;
        let obs = r.u32("chunk.obs_dim")?;
        let act = r.u32("chunk.act_dim")?;
        let nr = r.u32("chunk.reward_terms")?;
        let k = r.u32("chunk.timeouts")?;
        let e = r.u32("chunk.episodes")?;
        let d = ChunkDims::check(limits, t, n, obs, act, nr, k, e)?;
        // The counts fix the exact payload length: check it before allocating anything.
        let expected = d.payload_len()?;
        let have = r.remaining() + 7 * 4;
        if have != expected {
            return Err(bad_shape(
                "chunk.length",
                format!("payload is {have} bytes, shape needs {expected}"),
            ));
        }
        let c = TrajectoryChunk {
            n_steps: t,
            n_envs: n,
            obs_dim: obs,
            act_dim: act,
            obs: r.f32s("obs", d.tn * d.obs)?,
            actions: r.f32s("actions", d.tn * d.act)?,
            log_probs: r.f32s("log_probs", d.tn)?,
            values: r.f32s("values", d.tn)?,
            rewards: r.f32s("rewards", d.tn)?,
            reward_term_sums: r.f32s("reward_term_sums", d.r)?,
            flags: r.take("flags", d.tn)?.to_vec(),
            bootstrap_obs: r.f32s("bootstrap_obs", d.n_obs * d.obs)?,
            timeout_index: r.u32s("timeout_index", d.k)?,
            timeout_obs: r.f32s("timeout_obs", d.k * d.obs)?,
            episode_returns: r.f32s("episode_returns", d.e)?,
            episode_lengths: r.u32s("episode_lengths", d.e)?,
        };
        c.check_contents(&d)?;
        Ok(c)
    }
}

/// Credits from the learner to one actor.
///
/// `grant` is **cumulative**: the total number of trajectory chunks this learner incarnation has
/// allowed this actor to send so far. Cumulative grants make lost, duplicated or reordered
/// credit messages harmless (the actor keeps the maximum); a new `learner_incarnation` resets
/// the count. See [`crate::session::CreditGate`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Credit {
    /// The actor the grant is for.
    pub actor_id: u32,
    /// Cumulative grant.
    pub grant: u64,
    /// The learner incarnation that issued it.
    pub learner_incarnation: u64,
}

impl Credit {
    /// Payload size.
    pub const WIRE_LEN: usize = 20;
}

impl Payload for Credit {
    const KIND: Kind = Kind::Credit;
    fn encoded_len(&self) -> usize {
        Self::WIRE_LEN
    }
    fn validate(&self, _: &Limits) -> Result<(), DecodeError> {
        Ok(())
    }
    fn write(&self, out: &mut Vec<u8>) {
        put_u32(out, self.actor_id);
        put_u64(out, self.grant);
        put_u64(out, self.learner_incarnation);
    }
    fn read(r: &mut Reader<'_>, _: &Limits) -> Result<Self, DecodeError> {
        Ok(Credit {
            actor_id: r.u32("credit.actor_id")?,
            grant: r.u64("credit.grant")?,
            learner_incarnation: r.u64("credit.learner_incarnation")?,
        })
    }
}

/// Metrics as JSON text (opaque here).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Metrics {
    /// UTF-8 JSON.
    pub json: String,
}

impl Payload for Metrics {
    const KIND: Kind = Kind::Metrics;
    fn encoded_len(&self) -> usize {
        self.json.len()
    }
    fn validate(&self, _: &Limits) -> Result<(), DecodeError> {
        Ok(())
    }
    fn write(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(self.json.as_bytes());
    }
    fn read(r: &mut Reader<'_>, _: &Limits) -> Result<Self, DecodeError> {
        Ok(Metrics {
            json: utf8("metrics.json", r.rest())?.to_owned(),
        })
    }
}

/// A command to one robot's deploy process (ranges are the deploy side's business; here only
/// finiteness and the stop byte are checked).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotCommand {
    /// Forward velocity, m/s.
    pub vx: f32,
    /// Lateral velocity, m/s.
    pub vy: f32,
    /// Yaw rate, rad/s.
    pub yaw_rate: f32,
    /// CPG body height h, m.
    pub h: f32,
    /// CPG swing ground clearance g_c, m.
    pub g_c: f32,
    /// Stop (go to damping) when true.
    pub stop: bool,
}

impl RobotCommand {
    /// Payload size.
    pub const WIRE_LEN: usize = 21;
}

impl Payload for RobotCommand {
    const KIND: Kind = Kind::RobotCommand;
    fn encoded_len(&self) -> usize {
        Self::WIRE_LEN
    }
    fn validate(&self, _: &Limits) -> Result<(), DecodeError> {
        check_finite(
            "robot_command",
            &[self.vx, self.vy, self.yaw_rate, self.h, self.g_c],
        )
    }
    fn write(&self, out: &mut Vec<u8>) {
        put_f32s(out, &[self.vx, self.vy, self.yaw_rate, self.h, self.g_c]);
        out.push(u8::from(self.stop));
    }
    fn read(r: &mut Reader<'_>, _: &Limits) -> Result<Self, DecodeError> {
        let vx = r.f32("robot_command.vx")?;
        let vy = r.f32("robot_command.vy")?;
        let yaw_rate = r.f32("robot_command.yaw_rate")?;
        let h = r.f32("robot_command.h")?;
        let g_c = r.f32("robot_command.g_c")?;
        let stop = match r.u8("robot_command.stop")? {
            0 => false,
            1 => true,
            v => {
                return Err(bad_shape(
                    "robot_command.stop",
                    format!("{v} is not 0 or 1"),
                ))
            }
        };
        Ok(RobotCommand {
            vx,
            vy,
            yaw_rate,
            h,
            g_c,
            stop,
        })
    }
}

/// Any decoded message.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// [`RunSpec`].
    RunSpec(RunSpec),
    /// [`Policy`].
    Policy(Policy),
    /// [`TrajectoryChunk`].
    TrajectoryChunk(TrajectoryChunk),
    /// [`Credit`].
    Credit(Credit),
    /// [`Metrics`].
    Metrics(Metrics),
    /// [`RobotCommand`].
    RobotCommand(RobotCommand),
}

// ---------------------------------------------------------------------------------------------
// Codec

/// Encoder/decoder bound to one run and one set of [`Limits`].
#[derive(Debug, Clone)]
pub struct Codec {
    run: RunHash,
    limits: Limits,
}

fn checksum(header_prefix: &[u8], payload: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(header_prefix);
    h.update(payload);
    h.finalize()
}

impl Codec {
    /// Codec for `run_id` with `limits`.
    pub fn new(run_id: &str, limits: Limits) -> Codec {
        Codec {
            run: RunHash::of(run_id),
            limits,
        }
    }

    /// The run hash written into headers.
    pub fn run(&self) -> RunHash {
        self.run
    }

    /// The limits.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Encode `payload` into `out` (cleared first; its capacity is reused). Returns the
    /// message length. Refuses payloads the receiver would reject.
    pub fn encode<P: Payload>(
        &self,
        meta: &Meta,
        payload: &P,
        out: &mut Vec<u8>,
    ) -> Result<usize, EncodeError> {
        let invalid = |source| EncodeError::Invalid {
            kind: P::KIND,
            source,
        };
        payload.validate(&self.limits).map_err(invalid)?;
        let len = payload.encoded_len();
        let max = self.limits.max_payload(P::KIND);
        if len > max as usize {
            return Err(invalid(DecodeError::Oversized {
                kind: P::KIND,
                len: len as u64,
                max,
            }));
        }
        out.clear();
        out.reserve(HEADER_LEN + len);
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(P::KIND as u16).to_le_bytes());
        put_u64(out, self.run.0);
        put_u32(out, meta.sender);
        put_u64(out, meta.incarnation);
        put_u64(out, meta.policy_version);
        put_u64(out, meta.seq);
        put_u32(out, len as u32);
        put_u32(out, 0);
        payload.write(out);
        debug_assert_eq!(out.len(), HEADER_LEN + len);
        let crc = checksum(&out[..CHECKSUM_AT], &out[HEADER_LEN..]);
        out[CHECKSUM_AT..HEADER_LEN].copy_from_slice(&crc.to_le_bytes());
        Ok(out.len())
    }

    /// Encode into a fresh, exactly sized `Vec` (handy to move into a `ZBytes` without a copy).
    pub fn encode_to_vec<P: Payload>(
        &self,
        meta: &Meta,
        payload: &P,
    ) -> Result<Vec<u8>, EncodeError> {
        let mut v = Vec::new();
        self.encode(meta, payload, &mut v)?;
        Ok(v)
    }

    /// Check the header, length, checksum and run; return the header and the payload bytes.
    pub fn decode_header<'a>(&self, bytes: &'a [u8]) -> Result<(Header, &'a [u8]), DecodeError> {
        let mut r = Reader::new(bytes);
        let h = r.take("header", HEADER_LEN)?;
        let mut r = Reader::new(h);
        let magic: [u8; 4] = r.array("magic")?;
        if magic != MAGIC {
            return Err(DecodeError::BadMagic(magic));
        }
        let version = u16::from_le_bytes(r.array("version")?);
        if version != FORMAT_VERSION {
            return Err(DecodeError::WrongVersion { got: version });
        }
        let kind_raw = u16::from_le_bytes(r.array("kind")?);
        let kind = Kind::from_u16(kind_raw).ok_or(DecodeError::UnknownKind(kind_raw))?;
        let run = RunHash(r.u64("run")?);
        let sender = r.u32("sender")?;
        let incarnation = r.u64("incarnation")?;
        let policy_version = r.u64("policy_version")?;
        let seq = r.u64("seq")?;
        let payload_len = r.u32("payload_len")?;
        let wire_crc = r.u32("checksum")?;
        let max = self.limits.max_payload(kind);
        if payload_len > max {
            return Err(DecodeError::Oversized {
                kind,
                len: u64::from(payload_len),
                max,
            });
        }
        let payload = &bytes[HEADER_LEN..];
        let plen = payload_len as usize;
        if payload.len() < plen {
            return Err(DecodeError::Truncated {
                field: "payload",
                need: plen,
                have: payload.len(),
            });
        }
        if payload.len() > plen {
            return Err(DecodeError::TrailingBytes {
                field: "payload",
                extra: payload.len() - plen,
            });
        }
        let computed = checksum(&bytes[..CHECKSUM_AT], payload);
        if computed != wire_crc {
            return Err(DecodeError::BadChecksum {
                wire: wire_crc,
                computed,
            });
        }
        if run != self.run {
            return Err(DecodeError::WrongRun {
                expected: self.run.0,
                got: run.0,
            });
        }
        Ok((
            Header {
                kind,
                run,
                sender,
                incarnation,
                policy_version,
                seq,
                payload_len,
            },
            payload,
        ))
    }

    /// Decode a message of the kind `P`; any other kind is [`DecodeError::WrongKind`].
    pub fn decode_as<P: Payload>(&self, bytes: &[u8]) -> Result<(Header, P), DecodeError> {
        let (h, payload) = self.decode_header(bytes)?;
        if h.kind != P::KIND {
            return Err(DecodeError::WrongKind {
                expected: P::KIND,
                got: h.kind,
            });
        }
        Ok((h, read_payload(payload, &self.limits)?))
    }

    /// Decode a message of any kind.
    pub fn decode(&self, bytes: &[u8]) -> Result<(Header, Message), DecodeError> {
        let (h, p) = self.decode_header(bytes)?;
        let l = &self.limits;
        let m = match h.kind {
            Kind::RunSpec => Message::RunSpec(read_payload(p, l)?),
            Kind::Policy => Message::Policy(read_payload(p, l)?),
            Kind::TrajectoryChunk => Message::TrajectoryChunk(read_payload(p, l)?),
            Kind::Credit => Message::Credit(read_payload(p, l)?),
            Kind::Metrics => Message::Metrics(read_payload(p, l)?),
            Kind::RobotCommand => Message::RobotCommand(read_payload(p, l)?),
        };
        Ok((h, m))
    }

    /// [`Codec::decode_as`] and count the outcome in `counters`.
    pub fn decode_as_counted<P: Payload>(
        &self,
        bytes: &[u8],
        counters: &RejectCounters,
    ) -> Result<(Header, P), DecodeError> {
        counters.observe(self.decode_as(bytes))
    }

    /// [`Codec::decode`] and count the outcome in `counters`.
    pub fn decode_counted(
        &self,
        bytes: &[u8],
        counters: &RejectCounters,
    ) -> Result<(Header, Message), DecodeError> {
        counters.observe(self.decode(bytes))
    }
}

/// Recompute the checksum of an encoded message in place after editing its bytes (for fault
/// injection and tests). Returns `false` (and does nothing) if `buf` is shorter than a header.
pub fn reseal(buf: &mut [u8]) -> bool {
    if buf.len() < HEADER_LEN {
        return false;
    }
    let crc = checksum(&buf[..CHECKSUM_AT], &buf[HEADER_LEN..]);
    buf[CHECKSUM_AT..HEADER_LEN].copy_from_slice(&crc.to_le_bytes());
    true
}

fn read_payload<P: Payload>(payload: &[u8], limits: &Limits) -> Result<P, DecodeError> {
    let mut r = Reader::new(payload);
    let p = P::read(&mut r, limits)?;
    r.finish("payload fields")?;
    Ok(p)
}

/// A sender's encoder: fixed sender id and incarnation, sequence numbers assigned in order,
/// one reusable buffer.
#[derive(Debug)]
pub struct Outbox {
    codec: Codec,
    sender: u32,
    incarnation: u64,
    next_seq: u64,
    buf: Vec<u8>,
}

impl Outbox {
    /// Outbox for `sender` in this process incarnation.
    pub fn new(codec: Codec, sender: u32, incarnation: u64) -> Outbox {
        Outbox {
            codec,
            sender,
            incarnation,
            next_seq: 0,
            buf: Vec::new(),
        }
    }

    /// The incarnation id.
    pub fn incarnation(&self) -> u64 {
        self.incarnation
    }

    /// Sequence number the next message will get.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Encode into the internal buffer and return it; the sequence number advances only on
    /// success.
    pub fn encode<P: Payload>(
        &mut self,
        policy_version: u64,
        payload: &P,
    ) -> Result<&[u8], EncodeError> {
        let meta = Meta {
            sender: self.sender,
            incarnation: self.incarnation,
            policy_version,
            seq: self.next_seq,
        };
        self.codec.encode(&meta, payload, &mut self.buf)?;
        self.next_seq += 1;
        Ok(&self.buf)
    }

    /// Like [`Outbox::encode`], but into a fresh `Vec` the caller owns.
    pub fn encode_to_vec<P: Payload>(
        &mut self,
        policy_version: u64,
        payload: &P,
    ) -> Result<Vec<u8>, EncodeError> {
        let meta = Meta {
            sender: self.sender,
            incarnation: self.incarnation,
            policy_version,
            seq: self.next_seq,
        };
        let v = self.codec.encode_to_vec(&meta, payload)?;
        self.next_seq += 1;
        Ok(v)
    }
}

/// Drops duplicated or reordered messages: per `(kind, sender, incarnation)` only strictly
/// increasing sequence numbers pass. Memory grows with the number of distinct incarnations
/// seen; call [`SeqFilter::forget`] when a sender's liveliness token goes away.
#[derive(Debug, Default)]
pub struct SeqFilter {
    last: HashMap<(Kind, u32, u64), u64>,
}

impl SeqFilter {
    /// Empty filter.
    pub fn new() -> Self {
        Self::default()
    }

    /// Accept `h` if its sequence number is new for its stream.
    pub fn check(&mut self, h: &Header) -> Result<(), DecodeError> {
        let key = (h.kind, h.sender, h.incarnation);
        match self.last.get_mut(&key) {
            Some(last) if h.seq <= *last => Err(DecodeError::Stale {
                sender: h.sender,
                seq: h.seq,
                last: *last,
            }),
            Some(last) => {
                *last = h.seq;
                Ok(())
            }
            None => {
                self.last.insert(key, h.seq);
                Ok(())
            }
        }
    }

    /// Forget every stream of `(sender, incarnation)`.
    pub fn forget(&mut self, sender: u32, incarnation: u64) {
        self.last
            .retain(|&(_, s, i), _| !(s == sender && i == incarnation));
    }
}

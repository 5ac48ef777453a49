//! Why a message is refused: [`RejectReason`] buckets, the [`DecodeError`] / [`EncodeError`]
//! details, and the atomic [`RejectCounters`] receivers keep per reason.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};

use serde::Serialize;
use thiserror::Error;

use super::{Kind, FORMAT_VERSION};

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
    /// Duplicate or out-of-order sequence number ([`SeqFilter`](super::SeqFilter)).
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

pub(super) fn bad_shape(field: &'static str, detail: impl Into<String>) -> DecodeError {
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

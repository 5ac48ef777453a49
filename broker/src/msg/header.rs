//! The fixed 52-byte message header: magic, format version, [`Kind`], run hash, sender
//! identity and sequence fields.

use std::collections::hash_map::RandomState;
use std::hash::{BuildHasher, Hasher};

use serde::Serialize;
use sha2::{Digest, Sha256};

/// First four bytes of every message.
pub const MAGIC: [u8; 4] = *b"CPGR";
/// The only format version this build reads and writes.
pub const FORMAT_VERSION: u16 = 2;
/// Size of the fixed header in bytes.
pub const HEADER_LEN: usize = 52;
/// Byte offset of the checksum inside the header.
pub(super) const CHECKSUM_AT: usize = 48;

/// Message kind (header bytes 6..8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[repr(u16)]
pub enum Kind {
    /// [`RunSpec`](super::RunSpec).
    RunSpec = 1,
    /// [`Policy`](super::Policy).
    Policy = 2,
    /// [`TrajectoryChunk`](super::TrajectoryChunk).
    TrajectoryChunk = 3,
    /// [`Credit`](super::Credit).
    Credit = 4,
    /// [`Metrics`](super::Metrics).
    Metrics = 5,
    /// [`RobotCommand`](super::RobotCommand).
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

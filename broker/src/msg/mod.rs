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
//! It is CRC-32 rather than SHA-256 because CRC-32 runs at memory speed (see `bench-wire`),
//! while SHA-256 over a large trajectory chunk takes longer than sending it on loopback.
//!
//! # Payloads (little-endian; f32 arrays are IEEE-754 binary32, time-major)
//!
//! - [`RunSpec`]: `u8` encoding (1 = JSON, 2 = TOML), then UTF-8 text to the end. Opaque here.
//! - [`Policy`]: `[u8; 64]` Ed25519 signature, `[u8; 32]` signer key id, `u32` A, `f32[A]`
//!   action std (exploration noise of the actors; A = 0: none), then the policy file
//!   (`*.safetensors`, non-empty) to the end. The signature covers the file bytes only
//!   ([`crate::signing`]); the std is not part of what deploy runs. The std travels here
//!   because the policy file holds no std tensor and actors need it to explore; a format-1
//!   message (which has no std section) is rejected as [`RejectReason::WrongVersion`].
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

mod bytes;
mod codec;
mod command;
mod credit;
mod header;
mod limits;
mod metrics;
mod outbox;
mod payload;
mod policy;
mod reject;
mod run_spec;
mod trajectory;

pub use bytes::Reader;
pub use codec::{reseal, Codec};
pub use command::RobotCommand;
pub use credit::Credit;
pub use header::{new_incarnation, Header, Kind, Meta, RunHash, FORMAT_VERSION, HEADER_LEN, MAGIC};
pub use limits::Limits;
pub use metrics::Metrics;
pub use outbox::{Outbox, SeqFilter};
pub use payload::{Message, Payload};
pub use policy::Policy;
pub use reject::{DecodeError, EncodeError, RejectCounters, RejectReason, RejectSnapshot};
pub use run_spec::{RunSpec, SpecEncoding};
pub use trajectory::{TrajectoryChunk, FLAG_TERMINATED, FLAG_TRUNCATED};

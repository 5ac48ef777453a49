//! cpgrl's wire: zenoh key expressions ([`keys`]), versioned binary messages with bounded,
//! total codecs ([`msg`]), and zenoh session / router configuration with the traffic classes
//! the cluster uses ([`session`]). The `broker` binary is a zenoh router built on the same
//! pinned zenoh; it keeps each run's last `policy/final` and `policy/latest` ([`store`]) so
//! a robot started after training still gets them. [`signing`] signs and verifies policy
//! files (Ed25519).

pub mod cli;
pub mod keys;
pub mod msg;
pub mod session;
pub mod signing;
pub mod store;

pub use keys::{validate_id, KeyError, RunKeys};
pub use msg::{
    new_incarnation, Codec, Credit, DecodeError, EncodeError, Header, Kind, Limits, Message, Meta,
    Metrics, Outbox, Payload, Policy, RejectCounters, RejectReason, RejectSnapshot, RobotCommand,
    RunHash, RunSpec, SeqFilter, SpecEncoding, TrajectoryChunk,
};
pub use session::{AclSpec, CreditGate, SessionError, TlsFiles, TlsLayout};

//! The [`Payload`] trait every message body implements, and the [`Message`] enum of any
//! decoded body.

use super::{
    Credit, DecodeError, Kind, Limits, Metrics, Policy, Reader, RobotCommand, RunSpec,
    TrajectoryChunk,
};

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

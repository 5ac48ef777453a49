//! The [`Credit`] payload: the learner's cumulative flow-control grant to one actor.

use super::bytes::{put_u32, put_u64};
use super::{DecodeError, Kind, Limits, Payload, Reader};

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

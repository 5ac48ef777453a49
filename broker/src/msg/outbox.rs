//! Sequence numbers: the sender-side [`Outbox`] assigns them in order, the receiver-side
//! [`SeqFilter`] drops duplicated or reordered messages.

use std::collections::HashMap;

use super::{Codec, DecodeError, EncodeError, Header, Kind, Meta, Payload};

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

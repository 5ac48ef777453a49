//! The [`Metrics`] payload: JSON metrics text, opaque to the broker.

use super::bytes::utf8;
use super::{DecodeError, Kind, Limits, Payload, Reader};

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

//! The [`RunSpec`] payload: the run's config text, opaque to the broker.

use super::bytes::utf8;
use super::reject::bad_shape;
use super::{DecodeError, Kind, Limits, Payload, Reader};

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

//! The [`Policy`] payload: a signed policy file plus the actors' exploration std.

use super::bytes::{check_finite, put_f32s, put_u32};
use super::reject::bad_shape;
use super::{DecodeError, Kind, Limits, Payload, Reader};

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

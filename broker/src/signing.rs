//! Ed25519 signatures of policy files (the [`crate::msg::Policy`] `signature` /
//! `signer_key_id` fields).
//!
//! - The signature covers exactly the policy file bytes (`Policy::file`), so deploy verifies
//!   what it will load; the actors' exploration std is not signed (it never reaches a robot,
//!   and who may publish policies at all is the router ACL's job).
//! - `signer_key_id` is the 32-byte Ed25519 public key of the signer.
//! - Unsigned policies carry an all-zero signature and key id ([`UNSIGNED`]).
//! - A signing key file holds the 32-byte secret seed as 64 hex digits (whitespace ignored),
//!   e.g. `od -An -tx1 -N32 /dev/urandom | tr -d ' \n' > policy-signing.key`; never commit it.
//!   The public key (what deploy trusts) is printed by `learner pubkey --key <file>`.
//!
//! This module is the one Ed25519 implementation of the project: hex parsing, detached
//! signing and strict verification ([`hex_bytes`], [`sign_detached`], [`verify_detached`])
//! are also what `deploy::signing` (the robot's `.sig` files) is built on.

use std::path::{Path, PathBuf};

use ed25519_dalek::{Signature, Signer as _, SigningKey, VerifyingKey};
use thiserror::Error;

use crate::msg::Policy;

/// Signature and key id of an unsigned policy.
pub const UNSIGNED: ([u8; 64], [u8; 32]) = ([0; 64], [0; 32]);

/// Key loading or verification failure.
#[derive(Debug, Error)]
pub enum SigningError {
    /// The key file could not be read.
    #[error("reading key {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Not 64 hex digits.
    #[error("key is not 32 bytes of hex: {0}")]
    BadKey(String),
    /// The policy is unsigned.
    #[error("policy is unsigned")]
    Unsigned,
    /// Signed by a key we do not trust.
    #[error("policy signed by an untrusted key {0}")]
    UntrustedKey(String),
    /// The signature does not match the file.
    #[error("bad policy signature")]
    BadSignature,
}

/// Parse hex into exactly `N` bytes; whitespace anywhere is ignored. The error says why.
pub fn hex_bytes<const N: usize>(s: &str) -> Result<[u8; N], String> {
    let h: String = s.chars().filter(|c| !c.is_whitespace()).collect();
    if h.len() != 2 * N || !h.is_ascii() {
        return Err(format!(
            "expected {} hex digits, got {}",
            2 * N,
            h.chars().count()
        ));
    }
    let mut out = [0u8; N];
    hex::decode_to_slice(&h, &mut out).map_err(|e| match e {
        // The first digit of the byte that is not hex.
        hex::FromHexError::InvalidHexCharacter { index, .. } => {
            format!("not hex at digit {}", index - index % 2)
        }
        e => e.to_string(),
    })?;
    Ok(out)
}

fn hex32(s: &str) -> Result<[u8; 32], SigningError> {
    hex_bytes::<32>(s).map_err(SigningError::BadKey)
}

/// Detached Ed25519 signature of `file` by `key`.
pub fn sign_detached(key: &SigningKey, file: &[u8]) -> [u8; 64] {
    key.sign(file).to_bytes()
}

/// Strict Ed25519 verification (`verify_strict`: no malleable or small-order signatures)
/// of a detached `signature` over `file` with the public key `key`.
pub fn verify_detached(
    file: &[u8],
    signature: &[u8; 64],
    key: &[u8; 32],
) -> Result<(), SigningError> {
    let vk = VerifyingKey::from_bytes(key)
        .map_err(|e| SigningError::BadKey(format!("not an Ed25519 public key: {e}")))?;
    vk.verify_strict(file, &Signature::from_bytes(signature))
        .map_err(|_| SigningError::BadSignature)
}

/// Lowercase hex of bytes.
pub fn to_hex(b: &[u8]) -> String {
    hex::encode(b)
}

/// A policy signer (the learner's Ed25519 key).
#[derive(Debug, Clone)]
pub struct PolicySigner {
    key: SigningKey,
}

impl PolicySigner {
    /// From the 32-byte secret seed.
    pub fn from_seed(seed: [u8; 32]) -> Self {
        Self {
            key: SigningKey::from_bytes(&seed),
        }
    }

    /// From 64 hex digits.
    pub fn from_hex(s: &str) -> Result<Self, SigningError> {
        Ok(Self::from_seed(hex32(s)?))
    }

    /// From a key file (64 hex digits).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, SigningError> {
        let path = path.as_ref();
        let s = std::fs::read_to_string(path).map_err(|source| SigningError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_hex(&s)
    }

    /// The public key (= the `signer_key_id` of every policy it signs).
    pub fn public_key(&self) -> [u8; 32] {
        self.key.verifying_key().to_bytes()
    }

    /// `(signature, signer_key_id)` for a policy file.
    pub fn sign(&self, file: &[u8]) -> ([u8; 64], [u8; 32]) {
        (sign_detached(&self.key, file), self.public_key())
    }
}

/// A public key from 64 hex digits.
pub fn public_key_from_hex(s: &str) -> Result<[u8; 32], SigningError> {
    hex32(s)
}

/// Check that `policy` is signed by one of `trusted` public keys.
pub fn verify(policy: &Policy, trusted: &[[u8; 32]]) -> Result<(), SigningError> {
    if (policy.signature, policy.signer_key_id) == UNSIGNED {
        return Err(SigningError::Unsigned);
    }
    if !trusted.contains(&policy.signer_key_id) {
        return Err(SigningError::UntrustedKey(to_hex(&policy.signer_key_id)));
    }
    verify_detached(&policy.file, &policy.signature, &policy.signer_key_id).map_err(|e| match e {
        SigningError::BadKey(_) => SigningError::UntrustedKey(to_hex(&policy.signer_key_id)),
        e => e,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sign_verify_and_tamper() {
        let s = PolicySigner::from_hex(&"07".repeat(32)).unwrap();
        let file = b"policy bytes".to_vec();
        let (signature, signer_key_id) = s.sign(&file);
        let mut p = Policy {
            signature,
            signer_key_id,
            action_std: vec![1.0],
            file,
        };
        verify(&p, &[s.public_key()]).unwrap();
        assert!(matches!(
            verify(&p, &[[1; 32]]),
            Err(SigningError::UntrustedKey(_))
        ));
        p.file[0] ^= 1;
        assert!(matches!(
            verify(&p, &[s.public_key()]),
            Err(SigningError::BadSignature)
        ));
        (p.signature, p.signer_key_id) = UNSIGNED;
        assert!(matches!(
            verify(&p, &[s.public_key()]),
            Err(SigningError::Unsigned)
        ));
        assert!(PolicySigner::from_hex("abc").is_err());
        assert!(PolicySigner::from_hex(&"zz".repeat(32)).is_err());
        // Hex with whitespace anywhere; the shared primitives agree with the signer.
        let spaced = "07 ".repeat(32);
        assert_eq!(hex_bytes::<32>(&spaced).unwrap(), [7; 32]);
        assert!(hex_bytes::<4>("0102030")
            .unwrap_err()
            .contains("8 hex digits"));
        assert_eq!(hex_bytes::<2>("0aG1").unwrap_err(), "not hex at digit 2");
        assert_eq!(hex_bytes::<2>("ABcd").unwrap(), [0xab, 0xcd]);
        assert_eq!(to_hex(&[0x00, 0x0f, 0xa0, 0xff]), "000fa0ff");
        let sig = sign_detached(&SigningKey::from_bytes(&[7; 32]), b"x");
        verify_detached(b"x", &sig, &s.public_key()).unwrap();
        assert!(matches!(
            verify_detached(b"y", &sig, &s.public_key()),
            Err(SigningError::BadSignature)
        ));
    }
}

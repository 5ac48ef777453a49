//! Policy signatures: Ed25519 (ed25519-dalek 2, `verify_strict`) over the **exact bytes of
//! the policy file**, detached.
//!
//! Files (all text, lower-case hex, one line, surrounding whitespace ignored):
//! - `<policy>.sig`: the 64-byte signature as 128 hex digits (a raw 64-byte file is
//!   accepted too);
//! - public key (on the robot): 32 bytes as 64 hex digits;
//! - secret key (learner side, written with mode 0600): the 32-byte Ed25519 seed as 64
//!   hex digits.
//!
//! [`load_policy`] is what the robot calls: read the file, check the signature against the
//! public key (unless explicitly insecure), then parse it with
//! [`PolicyFile::from_bytes`], which checks the tensors' SHA-256. Each failure has its own
//! [`SigningError`] variant with a readable reason. Keys are generated from the operating
//! system's randomness (`/dev/urandom`), so no extra dependency is needed.
//!
//! The primitives (hex, detached sign, strict verify) are `broker::signing`'s — one Ed25519
//! implementation for the learner, the actors and the robot. [`check_policy_message`] checks
//! a policy that arrived over zenoh (`broker::msg::Policy`: signature and signer key id in
//! the message) against the robot's trusted keys, then the SHA-256, exactly like a file.

use crate::policy::{PolicyError, PolicyFile};
use broker::signing as wire;
use ed25519_dalek::{Signature, SigningKey, VerifyingKey};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why a signature or key was refused.
#[derive(Debug, Error)]
pub enum SigningError {
    /// A file could not be read or written.
    #[error("{path}: {err}")]
    Io {
        /// File.
        path: PathBuf,
        /// Error.
        err: std::io::Error,
    },
    /// Not the expected hex / length.
    #[error("{what} is malformed: {why}")]
    Malformed {
        /// Which file.
        what: &'static str,
        /// Why.
        why: String,
    },
    /// The signature does not verify with this key.
    #[error("signature verification failed (wrong key or modified file)")]
    BadSignature,
    /// A policy message without a signature.
    #[error("policy is unsigned")]
    Unsigned,
    /// A policy message signed by a key the robot does not trust.
    #[error("policy signed by an untrusted key {0}")]
    UntrustedKey(String),
    /// No signature but one is required.
    #[error("no signature file {0} (use --insecure-no-signature only for rehearsal)")]
    MissingSignature(PathBuf),
    /// No public key given and not insecure.
    #[error("no public key given (--pubkey), refusing an unverified policy")]
    NoPublicKey,
    /// The policy itself is invalid (includes the SHA-256 check).
    #[error("policy refused: {0}")]
    Policy(#[from] PolicyError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SigningError + '_ {
    move |err| SigningError::Io {
        path: path.to_path_buf(),
        err,
    }
}

/// Lower-case hex.
pub use broker::signing::to_hex;

/// Parse hex (whitespace ignored) into exactly `N` bytes.
pub fn from_hex<const N: usize>(s: &str, what: &'static str) -> Result<[u8; N], SigningError> {
    wire::hex_bytes::<N>(s).map_err(|why| SigningError::Malformed { what, why })
}

/// Sign policy bytes.
pub fn sign(policy_bytes: &[u8], key: &SigningKey) -> Signature {
    Signature::from_bytes(&wire::sign_detached(key, policy_bytes))
}

/// Verify policy bytes against a detached signature and a public key (strict).
pub fn verify(
    policy_bytes: &[u8],
    sig: &Signature,
    key: &VerifyingKey,
) -> Result<(), SigningError> {
    wire::verify_detached(policy_bytes, &sig.to_bytes(), key.as_bytes())
        .map_err(|_| SigningError::BadSignature)
}

/// What the robot calls for a policy that arrived over zenoh: the message's Ed25519
/// signature must verify with its signer key id and that key must be one of `trusted`
/// (`broker::signing::verify`), then the file is parsed and its tensors' SHA-256 checked.
pub fn check_policy_message(
    policy: &broker::msg::Policy,
    trusted: &[[u8; 32]],
) -> Result<PolicyFile, SigningError> {
    wire::verify(policy, trusted).map_err(|e| match e {
        wire::SigningError::Unsigned => SigningError::Unsigned,
        wire::SigningError::UntrustedKey(k) => SigningError::UntrustedKey(k),
        wire::SigningError::BadSignature => SigningError::BadSignature,
        wire::SigningError::BadKey(why) => SigningError::Malformed {
            what: "signer key id",
            why,
        },
        wire::SigningError::Io { path, source } => SigningError::Io { path, err: source },
    })?;
    Ok(PolicyFile::from_bytes(&policy.file)?)
}

/// A trusted public key given on the command line: a key file (64 hex digits, as written
/// by `deploy keygen` / printed by `learner pubkey`) or the 64 hex digits themselves.
pub fn parse_trusted_key(arg: &str) -> Result<[u8; 32], SigningError> {
    let path = Path::new(arg);
    if path.is_file() {
        return Ok(read_public_key(path)?.to_bytes());
    }
    let raw = from_hex::<32>(arg, "trusted key (neither a file nor 64 hex digits)")?;
    VerifyingKey::from_bytes(&raw).map_err(|e| SigningError::Malformed {
        what: "trusted key",
        why: e.to_string(),
    })?;
    Ok(raw)
}

/// A new key from the OS's randomness.
pub fn generate_key() -> Result<SigningKey, SigningError> {
    use std::io::Read;
    let path = Path::new("/dev/urandom");
    let mut seed = [0u8; 32];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut seed))
        .map_err(io(path))?;
    Ok(SigningKey::from_bytes(&seed))
}

/// `<policy>.sig` next to a policy.
pub fn sig_path(policy: &Path) -> PathBuf {
    let mut s = policy.as_os_str().to_os_string();
    s.push(".sig");
    PathBuf::from(s)
}

/// Read a signature file (hex or raw 64 bytes).
pub fn read_signature(path: &Path) -> Result<Signature, SigningError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    let raw: [u8; 64] = if bytes.len() == 64 {
        bytes.try_into().unwrap_or([0; 64])
    } else {
        let s = std::str::from_utf8(&bytes).map_err(|_| SigningError::Malformed {
            what: "signature file",
            why: "neither 64 raw bytes nor hex text".into(),
        })?;
        from_hex::<64>(s, "signature file")?
    };
    Ok(Signature::from_bytes(&raw))
}

/// Read a public key file (hex).
pub fn read_public_key(path: &Path) -> Result<VerifyingKey, SigningError> {
    let s = std::fs::read_to_string(path).map_err(io(path))?;
    let raw = from_hex::<32>(&s, "public key file")?;
    VerifyingKey::from_bytes(&raw).map_err(|e| SigningError::Malformed {
        what: "public key file",
        why: e.to_string(),
    })
}

/// Read a secret key file (hex seed).
pub fn read_secret_key(path: &Path) -> Result<SigningKey, SigningError> {
    let s = std::fs::read_to_string(path).map_err(io(path))?;
    Ok(SigningKey::from_bytes(&from_hex::<32>(
        &s,
        "secret key file",
    )?))
}

/// Write `<out>` (secret, mode 0600) and `<out>.pub`.
pub fn write_keypair(key: &SigningKey, out: &Path) -> Result<PathBuf, SigningError> {
    use std::io::Write;
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.mode(0o600);
    }
    let mut f = opts.open(out).map_err(io(out))?;
    writeln!(f, "{}", to_hex(&key.to_bytes())).map_err(io(out))?;
    let mut p = out.as_os_str().to_os_string();
    p.push(".pub");
    let pub_path = PathBuf::from(p);
    std::fs::write(
        &pub_path,
        format!("{}\n", to_hex(&key.verifying_key().to_bytes())),
    )
    .map_err(io(&pub_path))?;
    Ok(pub_path)
}

/// Sign a policy file and write `<policy>.sig` (hex). Returns the signature path.
pub fn sign_file(policy: &Path, key: &SigningKey) -> Result<PathBuf, SigningError> {
    let bytes = std::fs::read(policy).map_err(io(policy))?;
    let sig = sign(&bytes, key);
    let out = sig_path(policy);
    std::fs::write(&out, format!("{}\n", to_hex(&sig.to_bytes()))).map_err(io(&out))?;
    Ok(out)
}

/// How a loaded policy was checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verified {
    /// Signature and SHA-256 verified.
    Signed,
    /// Only the SHA-256 (rehearsal: `--insecure-no-signature`).
    Insecure,
}

/// Check policy bytes (signature unless `insecure`, then format and SHA-256).
pub fn check_policy_bytes(
    bytes: &[u8],
    sig: Option<&Signature>,
    key: Option<&VerifyingKey>,
    insecure: bool,
) -> Result<(PolicyFile, Verified), SigningError> {
    let how = if insecure {
        Verified::Insecure
    } else {
        let key = key.ok_or(SigningError::NoPublicKey)?;
        let sig = sig.ok_or_else(|| SigningError::MissingSignature(PathBuf::new()))?;
        verify(bytes, sig, key)?;
        Verified::Signed
    };
    Ok((PolicyFile::from_bytes(bytes)?, how))
}

/// What the robot calls: read `policy`, verify `<policy>.sig` with the key in `pubkey`
/// (unless `insecure`), parse and SHA-check it.
pub fn load_policy(
    policy: &Path,
    pubkey: Option<&Path>,
    insecure: bool,
) -> Result<(PolicyFile, Verified), SigningError> {
    let bytes = std::fs::read(policy).map_err(io(policy))?;
    if insecure {
        tracing::warn!(
            policy = %policy.display(),
            "INSECURE: policy signature NOT checked (--insecure-no-signature); rehearsal only"
        );
        return check_policy_bytes(&bytes, None, None, true);
    }
    let key = read_public_key(pubkey.ok_or(SigningError::NoPublicKey)?)?;
    let sp = sig_path(policy);
    if !sp.exists() {
        return Err(SigningError::MissingSignature(sp));
    }
    let sig = read_signature(&sp)?;
    check_policy_bytes(&bytes, Some(&sig), Some(&key), false)
}

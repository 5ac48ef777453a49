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

use crate::policy::{PolicyError, PolicyFile};
use ed25519_dalek::{Signature, Signer, SigningKey, VerifyingKey};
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
pub fn to_hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Parse hex into exactly `N` bytes.
pub fn from_hex<const N: usize>(s: &str, what: &'static str) -> Result<[u8; N], SigningError> {
    let s = s.trim();
    let bad = |why: String| SigningError::Malformed { what, why };
    if s.len() != 2 * N || !s.is_ascii() {
        return Err(bad(format!(
            "expected {} hex digits, got {}",
            2 * N,
            s.len()
        )));
    }
    let mut out = [0u8; N];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(&s[2 * i..2 * i + 2], 16)
            .map_err(|_| bad(format!("not hex at digit {}", 2 * i)))?;
    }
    Ok(out)
}

/// Sign policy bytes.
pub fn sign(policy_bytes: &[u8], key: &SigningKey) -> Signature {
    key.sign(policy_bytes)
}

/// Verify policy bytes against a detached signature and a public key.
pub fn verify(
    policy_bytes: &[u8],
    sig: &Signature,
    key: &VerifyingKey,
) -> Result<(), SigningError> {
    key.verify_strict(policy_bytes, sig)
        .map_err(|_| SigningError::BadSignature)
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

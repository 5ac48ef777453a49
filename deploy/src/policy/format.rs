//! The policy file format's fixed names (format id, version, metadata key, tensor names)
//! and the canonical SHA-256 over its tensors.

use sha2::{Digest, Sha256};

/// Value of the `format` field.
pub const FORMAT: &str = "cpgrl-policy";
/// The format version this code reads and writes.
pub const FORMAT_VERSION: u32 = 1;
/// The safetensors `__metadata__` key holding the JSON metadata.
pub const METADATA_KEY: &str = "cpgrl";
/// Name of the normalizer mean tensor.
pub const OBS_MEAN: &str = "obs_norm.mean";
/// Name of the normalizer std tensor.
pub const OBS_STD: &str = "obs_norm.std";

/// Name of layer `i`'s weight tensor.
pub fn weight_name(i: usize) -> String {
    format!("actor.{i}.weight")
}

/// Name of layer `i`'s bias tensor.
pub fn bias_name(i: usize) -> String {
    format!("actor.{i}.bias")
}

/// SHA-256 (lower-case hex) of `(name, shape, data)` tensors in the given order, as
/// defined in the [`policy`](super) module doc.
pub fn sha256_of_tensors<'a>(
    tensors: impl IntoIterator<Item = (&'a str, &'a [usize], &'a [f32])>,
) -> String {
    let mut h = Sha256::new();
    let mut buf = Vec::new();
    for (name, shape, data) in tensors {
        h.update((name.len() as u64).to_le_bytes());
        h.update(name.as_bytes());
        h.update((shape.len() as u64).to_le_bytes());
        for d in shape {
            h.update((*d as u64).to_le_bytes());
        }
        buf.clear();
        buf.extend(data.iter().flat_map(|v| v.to_le_bytes()));
        h.update(&buf);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

//! The self-describing policy file (`shared/design/policy_format.md`) and its
//! allocation-free inference.
//!
//! A trained policy is one `*.safetensors` file:
//! - tensors (f32, little-endian, row-major): `actor.{i}.weight` `[out_i, in_i]`,
//!   `actor.{i}.bias` `[out_i]` for `i = 0..L`, `obs_norm.mean` and `obs_norm.std`
//!   `[obs_dim]`;
//! - safetensors `__metadata__` key [`METADATA_KEY`] (`"cpgrl"`) = the JSON of
//!   [`PolicyMeta`]: observation layout, action mapping, CPG and control parameters,
//!   joint order, nominal pose, version, and the SHA-256 of the tensors.
//!
//! Forward pass: `h_0 = clip((o − mean)/std, ±obs_clip)`, `h_{i+1} = W_i h_i + b_i`, ELU
//! (α = 1) after every layer except the last; the output is the action mean.
//!
//! ## `sha256_of_tensors`
//! Lower-case hex SHA-256 over the tensors in the canonical order
//! `actor.0.weight, actor.0.bias, actor.1.weight, …, actor.{L-1}.bias, obs_norm.mean,
//! obs_norm.std`; for each tensor the hash is fed, in this order:
//! 1. the name's length in bytes as u64 little-endian, then the name's UTF-8 bytes;
//! 2. the rank as u64 LE, then every dimension as u64 LE;
//! 3. the raw data, f32 little-endian, row-major.
//!
//! In Python (`safetensors.numpy`):
//! ```text
//! h = hashlib.sha256()
//! for name in order:
//!     t = tensors[name].astype("<f4"); n = name.encode()
//!     h.update(struct.pack("<Q", len(n))); h.update(n)
//!     h.update(struct.pack("<Q", t.ndim))
//!     for d in t.shape: h.update(struct.pack("<Q", d))
//!     h.update(t.tobytes(order="C"))
//! h.hexdigest()
//! ```
//!
//! Reading ([`PolicyFile::from_bytes`], [`PolicyFile::load`]) refuses, each with its own
//! [`PolicyError`] variant: missing metadata, unknown format or version, unknown keys,
//! invalid metadata values or observation layout, missing/unexpected tensors, non-f32
//! tensors, shapes inconsistent with each other, with the layout's dimension or with
//! the 12 actions, NaN/Inf, `obs_std ≤ 0`, and a SHA mismatch. Writing
//! ([`PolicyFile::to_bytes`], [`PolicyFile::write_atomic`]) runs the same checks, so an
//! invalid file is never written.
//!
//! [`Mlp`] runs the network with preallocated buffers and a hand-written dense
//! mat-vec (no allocation per call: the robot's real-time path must not allocate).

mod atomic;
mod dot;
mod elu;
mod error;
mod file;
mod format;
mod meta;
mod mlp;

pub use atomic::write_atomic_bytes;
pub use elu::elu;
pub use error::PolicyError;
pub use file::PolicyFile;
pub use format::{
    bias_name, sha256_of_tensors, weight_name, FORMAT, FORMAT_VERSION, METADATA_KEY, OBS_MEAN,
    OBS_STD,
};
pub use meta::{
    ActionMeta, ActionSpace, Activation, ControlMeta, CpgMeta, PolicyMeta, TrainedFor,
    TrainedRandomization,
};
pub use mlp::Mlp;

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

use crate::action::{CpgActionMap, JointPdActionMap, NUM_ACTIONS};
use crate::foot::FootParams;
use crate::model::{JOINT_NAMES, NOMINAL_JOINT_POS, TORQUE_LIMIT};
use crate::obs::{ObsError, ObsLayout, ObsTermSpec};
use crate::pd::PdGains;
use crate::NUM_JOINTS;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;
use thiserror::Error;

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

/// Action space of a policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionSpace {
    /// CPG-RL: `[μ×4, ω×4, ψ×4]`.
    Cpg,
    /// Joint-PD baseline: 12 joint offsets.
    JointPd,
}

/// Hidden-layer activation (only ELU with α = 1 is defined).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// ELU, α = 1.
    Elu,
}

/// Action mapping. `cpg` uses `mu`, `omega_hz`, `psi_hz`; `joint_pd` uses `scale`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionMeta {
    /// Network output clip (applied first).
    pub clip: f64,
    /// μ range (cpg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu: Option<[f64; 2]>,
    /// ω range in Hz (cpg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub omega_hz: Option<[f64; 2]>,
    /// ψ range in Hz (cpg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub psi_hz: Option<[f64; 2]>,
    /// Joint offset scale in rad per unit action (joint_pd).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
}

impl ActionMeta {
    /// The paper's CPG mapping.
    pub fn cpg_paper() -> Self {
        let m = CpgActionMap::PAPER;
        Self {
            clip: m.clip,
            mu: Some(m.mu),
            omega_hz: Some(m.omega_hz),
            psi_hz: Some(m.psi_hz),
            scale: None,
        }
    }

    /// legged_gym's Joint-PD mapping (scale 0.25).
    pub fn joint_pd_paper() -> Self {
        Self {
            clip: JointPdActionMap::PAPER.clip,
            mu: None,
            omega_hz: None,
            psi_hz: None,
            scale: Some(JointPdActionMap::PAPER.scale),
        }
    }
}

/// CPG and foot-mapping parameters (deploy defaults; `h`, `g_c` user-changeable).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CpgMeta {
    /// Amplitude convergence gain a.
    pub a: f64,
    /// Step-length scale d_step (m).
    pub d_step: f64,
    /// Body height h (m).
    pub h: f64,
    /// Swing ground clearance g_c (m).
    pub g_c: f64,
    /// Stance ground penetration g_p (m).
    pub g_p: f64,
}

impl Default for CpgMeta {
    fn default() -> Self {
        let f = FootParams::DEFAULT;
        Self {
            a: 150.0,
            d_step: f.d_step,
            h: f.h,
            g_c: f.g_c,
            g_p: f.g_p,
        }
    }
}

/// Control rates and PD gains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlMeta {
    /// Policy rate (Hz).
    pub policy_hz: u32,
    /// CPG / IK / PD rate (Hz).
    pub pd_hz: u32,
    /// Position gain.
    pub kp: f64,
    /// Velocity gain.
    pub kd: f64,
    /// Torque limit (N·m).
    pub torque_limit: f64,
}

impl Default for ControlMeta {
    fn default() -> Self {
        Self {
            policy_hz: 100,
            pd_hz: 1000,
            kp: PdGains::PAPER.kp,
            kd: PdGains::PAPER.kd,
            torque_limit: TORQUE_LIMIT,
        }
    }
}

/// The policy file's JSON metadata, exactly as in `policy_format.md`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyMeta {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Robot name (`"a1"`).
    pub robot: String,
    /// Action space.
    pub action_space: ActionSpace,
    /// Hidden activation.
    pub activation: Activation,
    /// Clip after normalization.
    pub obs_clip: f32,
    /// Observation layout, in order.
    pub observation: Vec<ObsTermSpec>,
    /// Action mapping.
    pub action: ActionMeta,
    /// CPG parameters.
    pub cpg: CpgMeta,
    /// Control parameters.
    pub control: ControlMeta,
    /// Joint names in SDK order.
    pub joint_order: Vec<String>,
    /// Nominal joint positions, SDK order.
    pub nominal_joint_pos: [f64; NUM_JOINTS],
    /// Monotone policy version assigned by the learner.
    pub policy_version: u64,
    /// SHA-256 of the tensors (module doc); filled in by [`PolicyFile::to_bytes`].
    pub sha256_of_tensors: String,
    /// Environment steps the policy was trained on.
    pub trained_env_steps: u64,
}

impl PolicyMeta {
    /// A1 metadata with the paper's defaults for `action_space` and `observation`;
    /// version, env steps and sha start at zero / empty.
    pub fn a1(action_space: ActionSpace, observation: Vec<ObsTermSpec>) -> Self {
        Self {
            format: FORMAT.to_string(),
            format_version: FORMAT_VERSION,
            robot: "a1".to_string(),
            action_space,
            activation: Activation::Elu,
            obs_clip: 100.0,
            observation,
            action: match action_space {
                ActionSpace::Cpg => ActionMeta::cpg_paper(),
                ActionSpace::JointPd => ActionMeta::joint_pd_paper(),
            },
            cpg: CpgMeta::default(),
            control: ControlMeta::default(),
            joint_order: JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
            nominal_joint_pos: NOMINAL_JOINT_POS,
            policy_version: 0,
            sha256_of_tensors: String::new(),
            trained_env_steps: 0,
        }
    }

    /// The validated observation layout.
    pub fn obs_layout(&self) -> Result<ObsLayout, ObsError> {
        ObsLayout::new(self.observation.clone())
    }

    /// The CPG action map (`None` for joint_pd or incomplete ranges).
    pub fn cpg_action_map(&self) -> Option<CpgActionMap> {
        match self.action_space {
            ActionSpace::Cpg => Some(CpgActionMap {
                clip: self.action.clip,
                mu: self.action.mu?,
                omega_hz: self.action.omega_hz?,
                psi_hz: self.action.psi_hz?,
            }),
            ActionSpace::JointPd => None,
        }
    }

    /// The Joint-PD action map (`None` for cpg or a missing scale).
    pub fn joint_pd_action_map(&self) -> Option<JointPdActionMap> {
        match self.action_space {
            ActionSpace::JointPd => Some(JointPdActionMap {
                clip: self.action.clip,
                scale: self.action.scale?,
                nominal: self.nominal_joint_pos,
            }),
            ActionSpace::Cpg => None,
        }
    }

    /// Foot-mapping parameters.
    pub fn foot_params(&self) -> FootParams {
        FootParams {
            d_step: self.cpg.d_step,
            h: self.cpg.h,
            g_c: self.cpg.g_c,
            g_p: self.cpg.g_p,
        }
    }

    /// PD gains.
    pub fn pd_gains(&self) -> PdGains {
        PdGains {
            kp: self.control.kp,
            kd: self.control.kd,
            torque_limit: self.control.torque_limit,
        }
    }

    /// Check every value (not the tensors). Returns the observation layout.
    pub fn validate(&self) -> Result<ObsLayout, PolicyError> {
        if self.format != FORMAT {
            return Err(PolicyError::UnknownFormat(self.format.clone()));
        }
        if self.format_version != FORMAT_VERSION {
            return Err(PolicyError::UnknownFormatVersion(
                self.format_version as u64,
            ));
        }
        if self.robot != "a1" {
            return Err(PolicyError::UnknownRobot(self.robot.clone()));
        }
        let bad = |field: &str, why: &str| PolicyError::InvalidValue {
            field: field.to_string(),
            reason: why.to_string(),
        };
        if !(self.obs_clip.is_finite() && self.obs_clip > 0.0) {
            return Err(bad("obs_clip", "must be finite and > 0"));
        }
        let layout = self.obs_layout()?;
        let a = &self.action;
        if !(a.clip.is_finite() && a.clip > 0.0) {
            return Err(bad("action.clip", "must be finite and > 0"));
        }
        let range_ok = |r: Option<[f64; 2]>| r.is_some_and(|r| r.iter().all(|v| v.is_finite()));
        match self.action_space {
            ActionSpace::Cpg => {
                for (name, r) in [("mu", a.mu), ("omega_hz", a.omega_hz), ("psi_hz", a.psi_hz)] {
                    if !range_ok(r) {
                        return Err(bad(
                            &format!("action.{name}"),
                            "required finite [lo, hi] for action_space cpg",
                        ));
                    }
                }
                if a.scale.is_some() {
                    return Err(bad("action.scale", "does not apply to action_space cpg"));
                }
            }
            ActionSpace::JointPd => {
                if !a.scale.is_some_and(|s| s.is_finite()) {
                    return Err(bad(
                        "action.scale",
                        "required finite number for action_space joint_pd",
                    ));
                }
                if a.mu.is_some() || a.omega_hz.is_some() || a.psi_hz.is_some() {
                    return Err(bad(
                        "action",
                        "mu / omega_hz / psi_hz do not apply to action_space joint_pd",
                    ));
                }
            }
        }
        let c = &self.cpg;
        if ![c.a, c.d_step, c.h, c.g_c, c.g_p]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
            || c.h <= 0.0
            || c.a <= 0.0
        {
            return Err(bad("cpg", "values must be finite, ≥ 0, a > 0 and h > 0"));
        }
        let k = &self.control;
        if k.policy_hz == 0 || k.pd_hz == 0 {
            return Err(bad("control", "rates must be > 0"));
        }
        if ![k.kp, k.kd, k.torque_limit]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
        {
            return Err(bad(
                "control",
                "gains and torque limit must be finite and ≥ 0",
            ));
        }
        if self.joint_order.len() != NUM_JOINTS
            || self
                .joint_order
                .iter()
                .zip(JOINT_NAMES)
                .any(|(a, b)| a != b)
        {
            return Err(PolicyError::JointOrder(self.joint_order.clone()));
        }
        if !self.nominal_joint_pos.iter().all(|v| v.is_finite()) {
            return Err(bad("nominal_joint_pos", "must be finite"));
        }
        Ok(layout)
    }
}

/// Why a policy file was refused.
#[derive(Debug, Error)]
pub enum PolicyError {
    /// Not a readable safetensors file.
    #[error("not a valid safetensors file: {0}")]
    Safetensors(#[from] safetensors::SafeTensorError),
    /// No `__metadata__` or no `cpgrl` key in it.
    #[error("policy file has no `__metadata__.{METADATA_KEY}` entry")]
    MissingMetadata,
    /// The metadata is not a JSON object.
    #[error("policy metadata is not a JSON object: {0}")]
    MetadataNotJson(String),
    /// `format` is missing or not `cpgrl-policy`.
    #[error("unknown policy format {0:?} (expected {FORMAT:?})")]
    UnknownFormat(String),
    /// `format_version` is missing or not supported.
    #[error("unknown policy format_version {0} (this reader supports {FORMAT_VERSION})")]
    UnknownFormatVersion(u64),
    /// A key the format does not define.
    #[error("unknown key in policy metadata: {0}")]
    UnknownKey(String),
    /// Metadata that does not deserialize (missing field, wrong type, unknown variant).
    #[error("invalid policy metadata: {0}")]
    InvalidMetadata(String),
    /// A metadata value out of range.
    #[error("invalid metadata value `{field}`: {reason}")]
    InvalidValue {
        /// Field.
        field: String,
        /// Why.
        reason: String,
    },
    /// The robot is not the A1.
    #[error("unknown robot {0:?} (expected \"a1\")")]
    UnknownRobot(String),
    /// `joint_order` is not the Unitree SDK order.
    #[error("joint_order {0:?} differs from the SDK order")]
    JointOrder(Vec<String>),
    /// The observation layout is invalid.
    #[error("invalid observation layout: {0}")]
    Layout(#[from] ObsError),
    /// The network has no layer.
    #[error("policy has no layers (no `actor.0.weight`)")]
    NoLayers,
    /// A required tensor is missing.
    #[error("missing tensor `{0}`")]
    MissingTensor(String),
    /// A tensor the format does not define.
    #[error("unexpected tensor `{0}`")]
    UnexpectedTensor(String),
    /// A tensor is not f32.
    #[error("tensor `{name}` has dtype {dtype}, expected F32")]
    WrongDtype {
        /// Tensor.
        name: String,
        /// Found dtype.
        dtype: String,
    },
    /// A tensor's shape is inconsistent with the others.
    #[error("tensor `{name}` has shape {shape:?}, expected {expected}")]
    Shape {
        /// Tensor.
        name: String,
        /// Found shape.
        shape: Vec<usize>,
        /// What was expected.
        expected: String,
    },
    /// The first layer's input differs from the observation layout's dimension.
    #[error(
        "first layer takes {first_layer_in} inputs but the observation layout has dim {obs_dim}"
    )]
    ObsDim {
        /// Layout dimension.
        obs_dim: usize,
        /// `actor.0.weight` columns.
        first_layer_in: usize,
    },
    /// The last layer's output is not the 12 actions.
    #[error("last layer has {0} outputs, the action space needs {NUM_ACTIONS}")]
    ActionDim(usize),
    /// NaN or Inf in a tensor.
    #[error("tensor `{name}` has a non-finite value at index {index}")]
    NonFinite {
        /// Tensor.
        name: String,
        /// Flat index.
        index: usize,
    },
    /// A normalizer std that is not > 0.
    #[error("obs_norm.std[{index}] = {value} is not > 0")]
    ObsStd {
        /// Index.
        index: usize,
        /// Value.
        value: f32,
    },
    /// The stored SHA-256 does not match the tensors.
    #[error("sha256_of_tensors mismatch: metadata says {stored}, tensors hash to {computed}")]
    ShaMismatch {
        /// From the metadata.
        stored: String,
        /// Recomputed.
        computed: String,
    },
    /// Reading or writing the file.
    #[error("policy file I/O: {0}")]
    Io(#[from] std::io::Error),
}

/// SHA-256 (lower-case hex) of `(name, shape, data)` tensors in the given order, as
/// defined in the module doc.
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

/// A policy in memory: metadata, layers and normalizer.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyFile {
    /// Metadata (`sha256_of_tensors` is recomputed on write and checked on read).
    pub meta: PolicyMeta,
    /// `(weight [out, in] row-major, bias [out])` per layer.
    pub layers: Vec<(Vec<f32>, Vec<f32>)>,
    /// Normalizer mean `[obs_dim]`.
    pub obs_mean: Vec<f32>,
    /// Normalizer std `[obs_dim]` (> 0).
    pub obs_std: Vec<f32>,
}

impl PolicyFile {
    /// `(in, out)` of every layer, checking the chain, the observation dimension and
    /// the 12 actions.
    pub fn layer_dims(&self) -> Result<Vec<(usize, usize)>, PolicyError> {
        let layout = self.meta.validate()?;
        self.check_tensors(layout.dim())
    }

    fn check_tensors(&self, obs_dim: usize) -> Result<Vec<(usize, usize)>, PolicyError> {
        if self.layers.is_empty() {
            return Err(PolicyError::NoLayers);
        }
        let mut dims = Vec::with_capacity(self.layers.len());
        let mut n_in = obs_dim;
        for (i, (w, b)) in self.layers.iter().enumerate() {
            let n_out = b.len();
            if n_out == 0 {
                return Err(PolicyError::Shape {
                    name: bias_name(i),
                    shape: vec![0],
                    expected: "a non-empty bias".into(),
                });
            }
            if w.len() != n_out * n_in {
                if i == 0 && w.len() % n_out == 0 {
                    return Err(PolicyError::ObsDim {
                        obs_dim,
                        first_layer_in: w.len() / n_out,
                    });
                }
                return Err(PolicyError::Shape {
                    name: weight_name(i),
                    shape: vec![w.len()],
                    expected: format!("{n_out}×{n_in} = {} values", n_out * n_in),
                });
            }
            check_finite(&weight_name(i), w)?;
            check_finite(&bias_name(i), b)?;
            dims.push((n_in, n_out));
            n_in = n_out;
        }
        if n_in != NUM_ACTIONS {
            return Err(PolicyError::ActionDim(n_in));
        }
        for (name, v) in [(OBS_MEAN, &self.obs_mean), (OBS_STD, &self.obs_std)] {
            if v.len() != obs_dim {
                return Err(PolicyError::Shape {
                    name: name.into(),
                    shape: vec![v.len()],
                    expected: format!("[{obs_dim}] (observation dim)"),
                });
            }
            check_finite(name, v)?;
        }
        if let Some((index, &value)) = self.obs_std.iter().enumerate().find(|(_, s)| **s <= 0.0) {
            return Err(PolicyError::ObsStd { index, value });
        }
        Ok(dims)
    }

    /// SHA-256 of the tensors (module doc). Requires consistent shapes.
    pub fn compute_sha256(&self) -> Result<String, PolicyError> {
        let dims = self.layer_dims()?;
        Ok(self.sha_with_dims(&dims))
    }

    fn sha_with_dims(&self, dims: &[(usize, usize)]) -> String {
        let names: Vec<(String, String)> = (0..self.layers.len())
            .map(|i| (weight_name(i), bias_name(i)))
            .collect();
        let shapes: Vec<([usize; 2], [usize; 1])> =
            dims.iter().map(|&(i, o)| ([o, i], [o])).collect();
        let obs_shape = [self.obs_mean.len()];
        let mut items: Vec<(&str, &[usize], &[f32])> = Vec::new();
        for (k, (w, b)) in self.layers.iter().enumerate() {
            items.push((&names[k].0, &shapes[k].0, w));
            items.push((&names[k].1, &shapes[k].1, b));
        }
        items.push((OBS_MEAN, &obs_shape, &self.obs_mean));
        items.push((OBS_STD, &obs_shape, &self.obs_std));
        sha256_of_tensors(items)
    }

    /// Validate and serialize; the written `sha256_of_tensors` is recomputed (the
    /// in-memory value is ignored).
    pub fn to_bytes(&self) -> Result<Vec<u8>, PolicyError> {
        let dims = self.layer_dims()?;
        let mut meta = self.meta.clone();
        meta.sha256_of_tensors = self.sha_with_dims(&dims);
        let json = serde_json::to_string(&meta)
            .map_err(|e| PolicyError::InvalidMetadata(e.to_string()))?;
        let mut owned: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        let le = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        for (i, ((w, b), &(n_in, n_out))) in self.layers.iter().zip(&dims).enumerate() {
            owned.push((weight_name(i), vec![n_out, n_in], le(w)));
            owned.push((bias_name(i), vec![n_out], le(b)));
        }
        owned.push((
            OBS_MEAN.into(),
            vec![self.obs_mean.len()],
            le(&self.obs_mean),
        ));
        owned.push((OBS_STD.into(), vec![self.obs_std.len()], le(&self.obs_std)));
        let views = owned
            .iter()
            .map(|(n, s, d)| Ok((n.as_str(), TensorView::new(Dtype::F32, s.clone(), d)?)))
            .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
        let info = HashMap::from([(METADATA_KEY.to_string(), json)]);
        Ok(safetensors::serialize(views, Some(info))?)
    }

    /// Write atomically: a temporary file in the same directory, fsync, rename, fsync
    /// of the directory. Readers see the old file or the new one, never a torn one.
    pub fn write_atomic(&self, path: impl AsRef<Path>) -> Result<(), PolicyError> {
        let bytes = self.to_bytes()?;
        write_atomic_bytes(path.as_ref(), &bytes)?;
        Ok(())
    }

    /// Read and verify a policy file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, PolicyError> {
        let bytes = std::fs::read(path.as_ref())?;
        Self::from_bytes(&bytes)
    }

    /// Parse and verify a policy file (every refusal listed in the module doc).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, PolicyError> {
        let st = SafeTensors::deserialize(bytes)?;
        let (_, header) = SafeTensors::read_metadata(bytes)?;
        let json = header
            .metadata()
            .as_ref()
            .and_then(|m| m.get(METADATA_KEY))
            .ok_or(PolicyError::MissingMetadata)?;
        let meta = parse_meta(json)?;
        let layout = meta.validate()?;
        let obs_dim = layout.dim();

        // Tensor names: actor.0.. consecutive, plus the normalizer; nothing else.
        let mut n_layers = 0;
        while st.names().contains(&weight_name(n_layers).as_str()) {
            n_layers += 1;
        }
        if n_layers == 0 {
            return Err(PolicyError::NoLayers);
        }
        let mut expected: Vec<String> = (0..n_layers)
            .flat_map(|i| [weight_name(i), bias_name(i)])
            .collect();
        expected.push(OBS_MEAN.into());
        expected.push(OBS_STD.into());
        for name in st.names() {
            if !expected.iter().any(|e| e == name) {
                return Err(PolicyError::UnexpectedTensor(name.to_string()));
            }
        }
        let get = |name: &str, rank: usize| -> Result<(Vec<usize>, Vec<f32>), PolicyError> {
            let t = st
                .tensor(name)
                .map_err(|_| PolicyError::MissingTensor(name.to_string()))?;
            if t.dtype() != Dtype::F32 {
                return Err(PolicyError::WrongDtype {
                    name: name.to_string(),
                    dtype: format!("{:?}", t.dtype()),
                });
            }
            if t.shape().len() != rank {
                return Err(PolicyError::Shape {
                    name: name.to_string(),
                    shape: t.shape().to_vec(),
                    expected: format!("rank {rank}"),
                });
            }
            let data: Vec<f32> = t
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            Ok((t.shape().to_vec(), data))
        };

        let mut layers = Vec::with_capacity(n_layers);
        let mut n_in = obs_dim;
        for i in 0..n_layers {
            let (ws, w) = get(&weight_name(i), 2)?;
            let (bs, b) = get(&bias_name(i), 1)?;
            let (n_out, w_in) = (ws[0], ws[1]);
            if bs[0] != n_out {
                return Err(PolicyError::Shape {
                    name: bias_name(i),
                    shape: bs,
                    expected: format!("[{n_out}] (rows of {})", weight_name(i)),
                });
            }
            if w_in != n_in {
                if i == 0 {
                    return Err(PolicyError::ObsDim {
                        obs_dim,
                        first_layer_in: w_in,
                    });
                }
                return Err(PolicyError::Shape {
                    name: weight_name(i),
                    shape: ws,
                    expected: format!("[_, {n_in}] (outputs of layer {})", i - 1),
                });
            }
            layers.push((w, b));
            n_in = n_out;
        }
        if n_in != NUM_ACTIONS {
            return Err(PolicyError::ActionDim(n_in));
        }
        let (ms, obs_mean) = get(OBS_MEAN, 1)?;
        let (ss, obs_std) = get(OBS_STD, 1)?;
        for (name, s) in [(OBS_MEAN, ms), (OBS_STD, ss)] {
            if s[0] != obs_dim {
                return Err(PolicyError::Shape {
                    name: name.into(),
                    shape: s,
                    expected: format!("[{obs_dim}] (observation dim)"),
                });
            }
        }
        let file = PolicyFile {
            meta,
            layers,
            obs_mean,
            obs_std,
        };
        let dims = file.check_tensors(obs_dim)?;
        let computed = file.sha_with_dims(&dims);
        if computed != file.meta.sha256_of_tensors {
            return Err(PolicyError::ShaMismatch {
                stored: file.meta.sha256_of_tensors.clone(),
                computed,
            });
        }
        Ok(file)
    }
}

fn check_finite(name: &str, v: &[f32]) -> Result<(), PolicyError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(PolicyError::NonFinite {
            name: name.to_string(),
            index,
        }),
        None => Ok(()),
    }
}

/// Parse the metadata JSON: format and version first (so a newer file is reported as
/// such rather than as having unknown keys), then the strict struct.
fn parse_meta(json: &str) -> Result<PolicyMeta, PolicyError> {
    let v: serde_json::Value =
        serde_json::from_str(json).map_err(|e| PolicyError::MetadataNotJson(e.to_string()))?;
    let obj = v
        .as_object()
        .ok_or_else(|| PolicyError::MetadataNotJson("top level is not an object".into()))?;
    match obj.get("format").and_then(|f| f.as_str()) {
        Some(FORMAT) => {}
        other => {
            return Err(PolicyError::UnknownFormat(
                other.map_or_else(|| "<missing>".to_string(), str::to_string),
            ))
        }
    }
    match obj.get("format_version").and_then(|f| f.as_u64()) {
        Some(v) if v == FORMAT_VERSION as u64 => {}
        other => return Err(PolicyError::UnknownFormatVersion(other.unwrap_or(0))),
    }
    serde_json::from_value::<PolicyMeta>(v).map_err(|e| {
        let msg = e.to_string();
        if msg.starts_with("unknown field") {
            PolicyError::UnknownKey(msg)
        } else {
            PolicyError::InvalidMetadata(msg)
        }
    })
}

/// Write `bytes` to `path` atomically (temporary file in the same directory, fsync,
/// rename, fsync of the directory).
pub fn write_atomic_bytes(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    };
    let file_name = path
        .file_name()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "no file name"))?;
    let tmp = dir.join(format!(
        ".{}.tmp.{}",
        file_name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        if let Ok(d) = std::fs::File::open(&dir) {
            // Persist the rename; some platforms cannot fsync a directory.
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// One dense layer, weights `[out, in]` row-major.
#[derive(Debug, Clone)]
struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    n_in: usize,
    n_out: usize,
}

/// Allocation-free inference of a [`PolicyFile`]'s network.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Dense>,
    mean: Vec<f32>,
    std: Vec<f32>,
    obs_clip: f32,
    x: Vec<f32>,
    y: Vec<f32>,
    /// `width` (the widest layer).
    width: usize,
    /// [`BLOCK`] × `width` activations of the batched path.
    xb: Vec<f32>,
    yb: Vec<f32>,
}

/// Observations evaluated together by [`Mlp::act_batch_rows`]: one pass over each weight
/// row serves all of them (the weights, 0.8 MB for [512, 256, 128], do not fit in L2).
const BLOCK: usize = 4;

impl Mlp {
    /// Build from a validated policy (validates again; buffers are allocated here).
    pub fn new(p: &PolicyFile) -> Result<Self, PolicyError> {
        let dims = p.layer_dims()?;
        let width = dims
            .iter()
            .map(|&(i, o)| i.max(o))
            .max()
            .unwrap_or(NUM_ACTIONS);
        let layers = p
            .layers
            .iter()
            .zip(&dims)
            .map(|((w, b), &(n_in, n_out))| Dense {
                w: w.clone(),
                b: b.clone(),
                n_in,
                n_out,
            })
            .collect();
        Ok(Self {
            layers,
            mean: p.obs_mean.clone(),
            std: p.obs_std.clone(),
            obs_clip: p.meta.obs_clip,
            x: vec![0.0; width],
            y: vec![0.0; width],
            width,
            xb: vec![0.0; BLOCK * width],
            yb: vec![0.0; BLOCK * width],
        })
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.mean.len()
    }

    /// Action mean for one observation. Panics if `obs.len() != obs_dim()`.
    pub fn act(&mut self, obs: &[f32], out: &mut [f32; NUM_ACTIONS]) {
        assert_eq!(obs.len(), self.obs_dim(), "observation length");
        self.act_impl(obs, out)
    }

    #[inline(always)]
    fn act_impl(&mut self, obs: &[f32], out: &mut [f32; NUM_ACTIONS]) {
        let c = self.obs_clip;
        for (((x, o), m), s) in self.x.iter_mut().zip(obs).zip(&self.mean).zip(&self.std) {
            *x = ((o - m) / s).clamp(-c, c);
        }
        let last = self.layers.len() - 1;
        for (k, l) in self.layers.iter().enumerate() {
            let x = &self.x[..l.n_in];
            let y = &mut self.y[..l.n_out];
            for ((yo, row), b) in y.iter_mut().zip(l.w.chunks_exact(l.n_in)).zip(&l.b) {
                let v = dot(row, x) + b;
                *yo = if k == last { v } else { elu(v) };
            }
            std::mem::swap(&mut self.x, &mut self.y);
        }
        out.copy_from_slice(&self.x[..NUM_ACTIONS]);
    }

    /// Action means for `n` observations stored row-major in `obs` (`n × obs_dim`) into
    /// `out` (`n × 12`). Panics on wrong lengths.
    pub fn act_batch(&mut self, obs: &[f32], n: usize, out: &mut [f32]) {
        self.act_batch_rows(obs, n, self.obs_dim(), out);
    }

    /// [`Self::act_batch`] for rows of `row ≥ obs_dim` values of which the policy reads
    /// the first `obs_dim` (an asymmetric actor-critic's rows carry the critic-only
    /// terms after the policy's). Panics on wrong lengths.
    ///
    /// The actors' hot path: observations go through the network [`BLOCK`] at a time,
    /// each weight row read once for the block, and on a CPU with AVX2 the loops run in a
    /// copy compiled for it (the workspace targets baseline x86-64). Every output is
    /// bit-identical to [`Self::act`] on its row — same operations in the same order, no
    /// contraction into FMA — so what an actor samples around is what the robot runs.
    pub fn act_batch_rows(&mut self, obs: &[f32], n: usize, row: usize, out: &mut [f32]) {
        let d = self.obs_dim();
        assert!(row >= d, "row width {row} < policy obs dim {d}");
        assert_eq!(obs.len(), n * row, "observation batch length");
        assert_eq!(out.len(), n * NUM_ACTIONS, "action batch length");
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked above).
            return unsafe { self.act_batch_rows_avx2(obs, row, out) };
        }
        self.act_batch_rows_impl(obs, row, out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn act_batch_rows_avx2(&mut self, obs: &[f32], row: usize, out: &mut [f32]) {
        self.act_batch_rows_impl(obs, row, out)
    }

    #[inline(always)]
    fn act_batch_rows_impl(&mut self, obs: &[f32], row: usize, out: &mut [f32]) {
        let d = self.obs_dim();
        let full = obs.len() / (row * BLOCK);
        let (ob, orest) = obs.split_at(full * row * BLOCK);
        let (db, drest) = out.split_at_mut(full * BLOCK * NUM_ACTIONS);
        for (o, dst) in ob
            .chunks_exact(row * BLOCK)
            .zip(db.chunks_exact_mut(BLOCK * NUM_ACTIONS))
        {
            self.act_block(o, row, dst);
        }
        let mut a = [0.0f32; NUM_ACTIONS];
        for (o, dst) in orest
            .chunks_exact(row)
            .zip(drest.chunks_exact_mut(NUM_ACTIONS))
        {
            self.act_impl(&o[..d], &mut a);
            dst.copy_from_slice(&a);
        }
    }

    /// [`BLOCK`] observations (rows of `row` values) → `out` (`BLOCK × 12`), each exactly
    /// as [`Self::act`] computes it.
    #[inline(always)]
    fn act_block(&mut self, obs: &[f32], row: usize, out: &mut [f32]) {
        let (d, w, c) = (self.obs_dim(), self.width, self.obs_clip);
        for (o, x) in obs.chunks_exact(row).zip(self.xb.chunks_exact_mut(w)) {
            for (((x, o), m), s) in x[..d]
                .iter_mut()
                .zip(&o[..d])
                .zip(&self.mean)
                .zip(&self.std)
            {
                *x = ((o - m) / s).clamp(-c, c);
            }
        }
        let last = self.layers.len() - 1;
        for (k, l) in self.layers.iter().enumerate() {
            let xs: [&[f32]; BLOCK] = std::array::from_fn(|b| &self.xb[b * w..b * w + l.n_in]);
            for (j, (wr, bias)) in l.w.chunks_exact(l.n_in).zip(&l.b).enumerate() {
                let v = dot_block(wr, &xs);
                for (b, v) in v.iter().enumerate() {
                    let v = v + bias;
                    self.yb[b * w + j] = if k == last { v } else { elu(v) };
                }
            }
            std::mem::swap(&mut self.xb, &mut self.yb);
        }
        for (b, dst) in out.chunks_exact_mut(NUM_ACTIONS).enumerate() {
            dst.copy_from_slice(&self.xb[b * w..b * w + NUM_ACTIONS]);
        }
    }
}

/// [`dot`] of one weight row with [`BLOCK`] vectors: per vector the same 16-accumulator
/// sums in the same order, so each result is bit-identical to `dot(a, x[b])`.
#[inline(always)]
fn dot_block(a: &[f32], x: &[&[f32]; BLOCK]) -> [f32; BLOCK] {
    const L: usize = 16;
    let m = a.len() - a.len() % L;
    let (ac, ar) = a.split_at(m);
    let [x0, x1, x2, x3] = *x;
    let (mut s0, mut s1, mut s2, mut s3) = ([0.0f32; L], [0.0f32; L], [0.0f32; L], [0.0f32; L]);
    for ((((av, v0), v1), v2), v3) in ac
        .chunks_exact(L)
        .zip(x0.chunks_exact(L))
        .zip(x1.chunks_exact(L))
        .zip(x2.chunks_exact(L))
        .zip(x3.chunks_exact(L))
    {
        for i in 0..L {
            s0[i] += av[i] * v0[i];
            s1[i] += av[i] * v1[i];
            s2[i] += av[i] * v2[i];
            s3[i] += av[i] * v3[i];
        }
    }
    let finish = |acc: [f32; L], x: &[f32]| {
        let mut s: f32 = acc.iter().sum();
        for (y, x) in ar.iter().zip(&x[m..]) {
            s += y * x;
        }
        s
    };
    [
        finish(s0, x0),
        finish(s1, x1),
        finish(s2, x2),
        finish(s3, x3),
    ]
}

/// Dot product with 16 independent accumulators so the compiler vectorizes it.
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    const L: usize = 16;
    let mut acc = [0.0f32; L];
    let (ac, ar) = a.split_at(a.len() - a.len() % L);
    let (bc, br) = b.split_at(ac.len());
    for (x, y) in ac.chunks_exact(L).zip(bc.chunks_exact(L)) {
        for i in 0..L {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ar.iter().zip(br) {
        s += x * y;
    }
    s
}

/// ELU with α = 1: `x` for x > 0, `eˣ − 1` otherwise. Branch-free and without libm calls
/// (Cephes `expf` polynomial, ≈ 1 ulp on eˣ, absolute error < 1.2e-7 on eˣ − 1), so loops
/// over it vectorize. The learner's training kernels use this same function, so training
/// and deployment compute the identical activation.
#[inline(always)]
pub fn elu(x: f32) -> f32 {
    let e = exp_neg(x.min(0.0)) - 1.0;
    // NaN propagates (x.min(0) would hide it).
    if x > 0.0 || x.is_nan() {
        x
    } else {
        e
    }
}

/// eˣ for x ≤ 0 (returns 0 below −87.3, where f32 eˣ is denormal).
#[inline(always)]
fn exp_neg(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    const ROUND: f32 = 12_582_912.0; // 1.5·2²³: adding and subtracting rounds to nearest
    let xc = x.max(-87.0);
    let n = (xc * LOG2E + ROUND) - ROUND;
    let r = xc - n * C1 - n * C2;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 0.166_666_65;
    p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    let scale = f32::from_bits(((n as i32 + 127) << 23) as u32);
    let v = e * scale;
    if x < -87.0 {
        0.0
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_elu_matches_libm() {
        let mut worst = 0.0f64;
        let mut x = -100.0f32;
        while x < 5.0 {
            let exact = if x > 0.0 {
                x as f64
            } else {
                (x as f64).exp_m1()
            };
            worst = worst.max((elu(x) as f64 - exact).abs());
            x += 0.000_37;
        }
        assert!(worst < 2e-7, "max abs error {worst}");
        assert_eq!(elu(0.0), 0.0);
        assert_eq!(elu(-200.0), -1.0);
        assert_eq!(elu(3.5), 3.5);
        assert!(elu(f32::NAN).is_nan());
    }
}

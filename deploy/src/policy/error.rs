//! [`PolicyError`]: every reason a policy file is refused on read or write.

use super::{FORMAT, FORMAT_VERSION, METADATA_KEY};
use crate::action::NUM_ACTIONS;
use crate::obs::ObsError;
use thiserror::Error;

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

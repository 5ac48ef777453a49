//! ONNX export of a policy file: the deterministic policy as an ONNX graph, for legged_gym,
//! Isaac Lab, unitree_rl_gym or any ONNX runtime.
//!
//! The graph (opset 17, batch dimension `batch` dynamic):
//!
//! ```text
//! obs [batch, obs_dim] ─ Sub obs_mean ─ Div obs_std ─ Clip ±obs_clip          (normalization)
//!   ─ Gemm W0,b0 ─ Elu ─ … ─ Gemm Wn,bn ─▶ action [batch, 12]                 (the MLP: the mean)
//!   ─ Clip ±action.clip ─ Mul scale ─ Add offset ─▶ cpg_setpoints [batch, 12]   (μ×4, ω×4 Hz, ψ×4 Hz)
//!                                                 ▶ joint_targets [batch, 12]  (joint_pd: rad, SDK order)
//! ```
//!
//! `action` is exactly `deploy::policy::Mlp::act`; the second output is the action mapping of
//! `deploy::action` (`CpgActionMap::map` / `JointPdActionMap::map`). The policy file's
//! metadata JSON is in `metadata_props` under `cpgrl_policy` (with `sha256_of_tensors`), the
//! observation term names under `observation`. The protobuf types are `candle-onnx`'s (prost,
//! generated from onnx.proto3).

use candle_onnx::onnx::{
    self, tensor_proto::DataType, tensor_shape_proto, type_proto, AttributeProto, GraphProto,
    ModelProto, NodeProto, OperatorSetIdProto, StringStringEntryProto, TensorProto,
    TensorShapeProto, TypeProto, ValueInfoProto,
};
use deploy::policy::{ActionSpace, PolicyError, PolicyFile};
use prost::Message;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The ONNX opset the graph uses (Clip with min/max inputs, Gemm, Elu).
pub const OPSET: i64 = 17;
/// ONNX IR version of the file.
pub const IR_VERSION: i64 = 8;
/// Input name.
pub const INPUT: &str = "obs";
/// First output: the network's action mean.
pub const OUTPUT_ACTION: &str = "action";

/// Export problems.
#[derive(Debug, Error)]
pub enum OnnxError {
    /// The policy file is not valid.
    #[error("policy: {0}")]
    Policy(#[from] PolicyError),
    /// The metadata could not be serialized.
    #[error("metadata JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The output file could not be written.
    #[error("writing {path}: {source}")]
    Write {
        /// Target.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// The name of the second output: `cpg_setpoints` (CPG-RL) or `joint_targets` (Joint PD).
pub fn mapped_output(space: ActionSpace) -> &'static str {
    match space {
        ActionSpace::Cpg => "cpg_setpoints",
        ActionSpace::JointPd => "joint_targets",
    }
}

fn tensor(name: &str, dims: &[usize], data: &[f32]) -> TensorProto {
    TensorProto {
        name: name.to_owned(),
        dims: dims.iter().map(|&d| d as i64).collect(),
        data_type: DataType::Float as i32,
        float_data: data.to_vec(),
        ..Default::default()
    }
}

fn node(
    op: &str,
    name: &str,
    inputs: &[&str],
    output: &str,
    attrs: Vec<AttributeProto>,
) -> NodeProto {
    NodeProto {
        op_type: op.to_owned(),
        name: name.to_owned(),
        input: inputs.iter().map(|s| s.to_string()).collect(),
        output: vec![output.to_owned()],
        attribute: attrs,
        ..Default::default()
    }
}

fn attr_f(name: &str, v: f32) -> AttributeProto {
    AttributeProto {
        name: name.to_owned(),
        r#type: onnx::attribute_proto::AttributeType::Float as i32,
        f: v,
        ..Default::default()
    }
}

fn attr_i(name: &str, v: i64) -> AttributeProto {
    AttributeProto {
        name: name.to_owned(),
        r#type: onnx::attribute_proto::AttributeType::Int as i32,
        i: v,
        ..Default::default()
    }
}

/// A float tensor value `[batch, width]`.
fn batch_value(name: &str, width: usize, doc: &str) -> ValueInfoProto {
    let dim = |v: tensor_shape_proto::dimension::Value| tensor_shape_proto::Dimension {
        value: Some(v),
        ..Default::default()
    };
    ValueInfoProto {
        name: name.to_owned(),
        doc_string: doc.to_owned(),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(type_proto::Tensor {
                elem_type: DataType::Float as i32,
                shape: Some(TensorShapeProto {
                    dim: vec![
                        dim(tensor_shape_proto::dimension::Value::DimParam(
                            "batch".into(),
                        )),
                        dim(tensor_shape_proto::dimension::Value::DimValue(width as i64)),
                    ],
                }),
            })),
            ..Default::default()
        }),
    }
}

/// `(scale, offset)` per action of the action mapping after the clip: the second output is
/// `clip(u) · scale + offset`.
fn mapping(p: &PolicyFile) -> ([f32; 12], [f32; 12]) {
    let a = &p.meta.action;
    let c = a.clip;
    let (mut scale, mut offset) = ([0f32; 12], [0f32; 12]);
    match p.meta.action_space {
        ActionSpace::Cpg => {
            let ranges = [a.mu, a.omega_hz, a.psi_hz];
            for (k, r) in ranges.iter().enumerate() {
                let [lo, hi] = r.unwrap_or([0.0, 0.0]);
                for leg in 0..4 {
                    // lo + 0.5 (u/c + 1)(hi − lo)
                    scale[4 * k + leg] = (0.5 * (hi - lo) / c) as f32;
                    offset[4 * k + leg] = (lo + 0.5 * (hi - lo)) as f32;
                }
            }
        }
        ActionSpace::JointPd => {
            let s = a.scale.unwrap_or(0.0);
            for j in 0..12 {
                scale[j] = s as f32;
                offset[j] = p.meta.nominal_joint_pos[j] as f32;
            }
        }
    }
    (scale, offset)
}

/// The ONNX model of `p` (see the module doc).
pub fn to_model(p: &PolicyFile) -> Result<ModelProto, OnnxError> {
    let dims = p.layer_dims()?;
    let obs_dim = p.obs_mean.len();
    let c_obs = p.meta.obs_clip;
    let c_act = p.meta.action.clip as f32;
    let mut init = vec![
        tensor("obs_mean", &[obs_dim], &p.obs_mean),
        tensor("obs_std", &[obs_dim], &p.obs_std),
        tensor("obs_clip_lo", &[], &[-c_obs]),
        tensor("obs_clip_hi", &[], &[c_obs]),
        tensor("action_clip_lo", &[], &[-c_act]),
        tensor("action_clip_hi", &[], &[c_act]),
    ];
    let mut nodes = vec![
        node(
            "Sub",
            "center",
            &[INPUT, "obs_mean"],
            "obs_centered",
            vec![],
        ),
        node(
            "Div",
            "scale",
            &["obs_centered", "obs_std"],
            "obs_scaled",
            vec![],
        ),
        node(
            "Clip",
            "obs_clip",
            &["obs_scaled", "obs_clip_lo", "obs_clip_hi"],
            "x0",
            vec![],
        ),
    ];
    let last = dims.len() - 1;
    let mut x = "x0".to_string();
    for (k, ((w, b), (n_in, n_out))) in p.layers.iter().zip(&dims).enumerate() {
        let (wn, bn) = (format!("w{k}"), format!("b{k}"));
        init.push(tensor(&wn, &[*n_out, *n_in], w));
        init.push(tensor(&bn, &[*n_out], b));
        let h = if k == last {
            OUTPUT_ACTION.to_string()
        } else {
            format!("h{k}")
        };
        nodes.push(node(
            "Gemm",
            &format!("layer{k}"),
            &[&x, &wn, &bn],
            &h,
            vec![attr_i("transB", 1)],
        ));
        if k != last {
            let y = format!("x{}", k + 1);
            nodes.push(node(
                "Elu",
                &format!("elu{k}"),
                &[&h],
                &y,
                vec![attr_f("alpha", 1.0)],
            ));
            x = y;
        }
    }
    let (scale, offset) = mapping(p);
    init.push(tensor("map_scale", &[12], &scale));
    init.push(tensor("map_offset", &[12], &offset));
    let mapped = mapped_output(p.meta.action_space);
    nodes.push(node(
        "Clip",
        "action_clip",
        &[OUTPUT_ACTION, "action_clip_lo", "action_clip_hi"],
        "action_clipped",
        vec![],
    ));
    nodes.push(node(
        "Mul",
        "map_scale",
        &["action_clipped", "map_scale"],
        "action_scaled",
        vec![],
    ));
    nodes.push(node(
        "Add",
        "map_offset",
        &["action_scaled", "map_offset"],
        mapped,
        vec![],
    ));
    let observation: Vec<String> = p
        .meta
        .observation
        .iter()
        .map(|t| {
            format!(
                "{}[{}]",
                serde_json::to_value(t.name)
                    .unwrap_or_default()
                    .as_str()
                    .unwrap_or("?"),
                t.dim
            )
        })
        .collect();
    let mapped_doc = match p.meta.action_space {
        ActionSpace::Cpg => {
            "CPG setpoints after the clip: mu x4, omega x4 (Hz), psi x4 (Hz); legs FR, FL, RR, RL"
        }
        ActionSpace::JointPd => "joint position targets (rad) after the clip, SDK joint order",
    };
    let graph = GraphProto {
        name: "cpgrl_policy".into(),
        node: nodes,
        initializer: init,
        input: vec![batch_value(
            INPUT,
            obs_dim,
            "raw observation (metadata_props: observation)",
        )],
        output: vec![
            batch_value(
                OUTPUT_ACTION,
                12,
                "network output (action mean), before the clip",
            ),
            batch_value(mapped, 12, mapped_doc),
        ],
        doc_string: "cpgrl deterministic policy: normalization, MLP, action mapping".into(),
        ..Default::default()
    };
    let meta = serde_json::to_string(&p.meta)?;
    Ok(ModelProto {
        ir_version: IR_VERSION,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        producer_name: "cpgrl".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        model_version: p.meta.policy_version as i64,
        doc_string: format!(
            "cpgrl policy v{} ({:?})",
            p.meta.policy_version, p.meta.action_space
        ),
        graph: Some(graph),
        metadata_props: vec![
            StringStringEntryProto {
                key: "cpgrl_policy".into(),
                value: meta,
            },
            StringStringEntryProto {
                key: "observation".into(),
                value: observation.join(" "),
            },
        ],
        ..Default::default()
    })
}

/// The encoded ONNX file of `p`.
pub fn to_bytes(p: &PolicyFile) -> Result<Vec<u8>, OnnxError> {
    Ok(to_model(p)?.encode_to_vec())
}

/// Export `p` to `out` (written atomically).
pub fn export(p: &PolicyFile, out: &Path) -> Result<(), OnnxError> {
    let bytes = to_bytes(p)?;
    deploy::policy::write_atomic_bytes(out, &bytes).map_err(|source| OnnxError::Write {
        path: out.to_owned(),
        source,
    })
}

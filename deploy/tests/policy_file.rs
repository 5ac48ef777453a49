//! Policy-file round trip and every refusal of `PolicyFile::from_bytes`.

use deploy::obs::ObsSpace;
use deploy::policy::{
    sha256_of_tensors, ActionSpace, PolicyError, PolicyFile, PolicyMeta, METADATA_KEY,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use safetensors::tensor::{Dtype, TensorView};
use serde_json::Value;
use sha2::{Digest, Sha256};
use std::collections::HashMap;

/// A minimal-layout policy (obs dim 24) with layers 24 → 16 → 8 → `n_out`.
fn policy(seed: u64, n_out: usize) -> PolicyFile {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let layout = ObsSpace::Minimal.layout();
    let mut meta = PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
    meta.policy_version = 7;
    meta.trained_env_steps = 123_456;
    let sizes = [layout.dim(), 16, 8, n_out];
    crate::common::random_policy(&mut rng, meta, &sizes, |_| (0.5, 0.1), 0.5..2.0)
}

/// Tensors of a policy as (name, dtype, shape, bytes) in canonical order.
type Raw = Vec<(String, Dtype, Vec<usize>, Vec<u8>)>;

fn le(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn raw(p: &PolicyFile) -> (Value, Raw) {
    let bytes = p.to_bytes().unwrap();
    let q = PolicyFile::from_bytes(&bytes).unwrap();
    let meta = serde_json::to_value(&q.meta).unwrap();
    let mut t: Raw = Vec::new();
    let mut n_in = q.obs_mean.len();
    for (i, (w, b)) in q.layers.iter().enumerate() {
        let n_out = b.len();
        t.push((
            format!("actor.{i}.weight"),
            Dtype::F32,
            vec![n_out, n_in],
            le(w),
        ));
        t.push((format!("actor.{i}.bias"), Dtype::F32, vec![n_out], le(b)));
        n_in = n_out;
    }
    let d = q.obs_mean.len();
    t.push(("obs_norm.mean".into(), Dtype::F32, vec![d], le(&q.obs_mean)));
    t.push(("obs_norm.std".into(), Dtype::F32, vec![d], le(&q.obs_std)));
    (meta, t)
}

fn assemble(meta: Option<&Value>, t: &Raw) -> Vec<u8> {
    let views: Vec<(String, TensorView<'_>)> = t
        .iter()
        .map(|(n, dt, s, d)| (n.clone(), TensorView::new(*dt, s.clone(), d).unwrap()))
        .collect();
    let info = meta.map(|m| HashMap::from([(METADATA_KEY.to_string(), m.to_string())]));
    safetensors::serialize(views, info).unwrap()
}

fn err_with(f: impl FnOnce(&mut Value, &mut Raw)) -> PolicyError {
    let (mut meta, mut t) = raw(&policy(1, 12));
    f(&mut meta, &mut t);
    PolicyFile::from_bytes(&assemble(Some(&meta), &t)).unwrap_err()
}

fn set_f32(t: &mut Raw, name: &str, index: usize, v: f32) {
    let e = t.iter_mut().find(|e| e.0 == name).unwrap();
    e.3[4 * index..4 * index + 4].copy_from_slice(&v.to_le_bytes());
}

#[test]
fn round_trip_is_exact() {
    let p = policy(3, 12);
    let bytes = p.to_bytes().unwrap();
    let q = PolicyFile::from_bytes(&bytes).unwrap();
    assert_eq!(q.layers, p.layers);
    assert_eq!(q.obs_mean, p.obs_mean);
    assert_eq!(q.obs_std, p.obs_std);
    let mut m = p.meta.clone();
    m.sha256_of_tensors = p.compute_sha256().unwrap();
    assert_eq!(q.meta, m);
    assert_eq!(q.meta.sha256_of_tensors.len(), 64);
    // Writing what was read gives the same bytes.
    assert_eq!(q.to_bytes().unwrap(), bytes);
}

#[test]
fn write_atomic_then_load() {
    let dir = std::env::temp_dir().join(format!("cpgrl-policy-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("p.safetensors");
    let p = policy(4, 12);
    p.write_atomic(&path).unwrap();
    let q = PolicyFile::load(&path).unwrap();
    assert_eq!(q.layers, p.layers);
    // No temporary file left behind.
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn sha_follows_the_documented_definition() {
    let p = policy(5, 12);
    let mut h = Sha256::new();
    let mut feed = |name: &str, shape: &[usize], data: &[f32]| {
        h.update((name.len() as u64).to_le_bytes());
        h.update(name.as_bytes());
        h.update((shape.len() as u64).to_le_bytes());
        for d in shape {
            h.update((*d as u64).to_le_bytes());
        }
        h.update(le(data));
    };
    let mut n_in = p.obs_mean.len();
    for (i, (w, b)) in p.layers.iter().enumerate() {
        feed(&format!("actor.{i}.weight"), &[b.len(), n_in], w);
        feed(&format!("actor.{i}.bias"), &[b.len()], b);
        n_in = b.len();
    }
    feed("obs_norm.mean", &[p.obs_mean.len()], &p.obs_mean);
    feed("obs_norm.std", &[p.obs_std.len()], &p.obs_std);
    let hex: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(p.compute_sha256().unwrap(), hex);
    assert_eq!(
        sha256_of_tensors([("x", &[1usize][..], &[1.0f32][..])]),
        sha256_of_tensors([("x", &[1usize][..], &[1.0f32][..])])
    );
    assert_ne!(
        sha256_of_tensors([("x", &[1usize][..], &[1.0f32][..])]),
        sha256_of_tensors([("x", &[1usize][..], &[-1.0f32][..])])
    );
}

#[test]
fn tampered_tensor_byte_is_a_sha_mismatch() {
    let p = policy(6, 12);
    let mut bytes = p.to_bytes().unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    // Least-significant byte of the first value of the first tensor: stays finite.
    bytes[8 + n] ^= 0x01;
    match PolicyFile::from_bytes(&bytes) {
        Err(PolicyError::ShaMismatch { stored, computed }) => assert_ne!(stored, computed),
        other => panic!("expected ShaMismatch, got {other:?}"),
    }
    // The untampered file is fine.
    bytes[8 + n] ^= 0x01;
    PolicyFile::from_bytes(&bytes).unwrap();
}

#[test]
fn refuses_garbage() {
    let e = PolicyFile::from_bytes(b"definitely not a safetensors file").unwrap_err();
    assert!(matches!(e, PolicyError::Safetensors(_)), "{e:?}");
}

#[test]
fn refuses_missing_metadata() {
    let (meta, t) = raw(&policy(1, 12));
    let e = PolicyFile::from_bytes(&assemble(None, &t)).unwrap_err();
    assert!(matches!(e, PolicyError::MissingMetadata), "{e:?}");
    // Metadata present but without the cpgrl key.
    let views: Vec<_> = t
        .iter()
        .map(|(n, dt, s, d)| (n.clone(), TensorView::new(*dt, s.clone(), d).unwrap()))
        .collect();
    let info = HashMap::from([("other".to_string(), meta.to_string())]);
    let bytes = safetensors::serialize(views, Some(info)).unwrap();
    let e = PolicyFile::from_bytes(&bytes).unwrap_err();
    assert!(matches!(e, PolicyError::MissingMetadata), "{e:?}");
}

#[test]
fn refuses_metadata_that_is_not_json() {
    let (_, t) = raw(&policy(1, 12));
    let views: Vec<_> = t
        .iter()
        .map(|(n, dt, s, d)| (n.clone(), TensorView::new(*dt, s.clone(), d).unwrap()))
        .collect();
    let info = HashMap::from([(METADATA_KEY.to_string(), "{not json".to_string())]);
    let e = PolicyFile::from_bytes(&safetensors::serialize(views, Some(info)).unwrap());
    assert!(matches!(e, Err(PolicyError::MetadataNotJson(_))), "{e:?}");
}

#[test]
fn refuses_unknown_format() {
    let e = err_with(|m, _| m["format"] = "onnx".into());
    assert!(
        matches!(&e, PolicyError::UnknownFormat(f) if f == "onnx"),
        "{e:?}"
    );
}

#[test]
fn refuses_unknown_format_version() {
    // A newer version is reported as a version problem even if it has new keys.
    let e = err_with(|m, _| {
        m["format_version"] = 2.into();
        m["new_field"] = 1.into();
    });
    assert!(matches!(e, PolicyError::UnknownFormatVersion(2)), "{e:?}");
}

#[test]
fn refuses_unknown_keys() {
    let e = err_with(|m, _| m["surprise"] = 1.into());
    assert!(
        matches!(&e, PolicyError::UnknownKey(k) if k.contains("surprise")),
        "{e:?}"
    );
    let e = err_with(|m, _| m["control"]["ki"] = 0.5.into());
    assert!(
        matches!(&e, PolicyError::UnknownKey(k) if k.contains("ki")),
        "{e:?}"
    );
    let e = err_with(|m, _| m["observation"][0]["noise"] = 0.1.into());
    assert!(
        matches!(&e, PolicyError::UnknownKey(k) if k.contains("noise")),
        "{e:?}"
    );
}

#[test]
fn refuses_missing_or_ill_typed_fields() {
    let e = err_with(|m, _| {
        m.as_object_mut().unwrap().remove("joint_order");
    });
    assert!(matches!(e, PolicyError::InvalidMetadata(_)), "{e:?}");
    let e = err_with(|m, _| m["action_space"] = "torque".into());
    assert!(matches!(e, PolicyError::InvalidMetadata(_)), "{e:?}");
    let e = err_with(|m, _| m["obs_clip"] = (-1.0).into());
    assert!(
        matches!(&e, PolicyError::InvalidValue { field, .. } if field == "obs_clip"),
        "{e:?}"
    );
    let e = err_with(|m, _| {
        m["action"].as_object_mut().unwrap().remove("psi_hz");
    });
    assert!(
        matches!(&e, PolicyError::InvalidValue { field, .. } if field == "action.psi_hz"),
        "{e:?}"
    );
    let e = err_with(|m, _| m["robot"] = "go1".into());
    assert!(matches!(e, PolicyError::UnknownRobot(_)), "{e:?}");
    let e = err_with(|m, _| m["joint_order"][0] = "FL_hip".into());
    assert!(matches!(e, PolicyError::JointOrder(_)), "{e:?}");
}

#[test]
fn refuses_invalid_layout() {
    let e = err_with(|m, _| m["observation"][0]["dim"] = 5.into());
    assert!(matches!(e, PolicyError::Layout(_)), "{e:?}");
    let e = err_with(|m, _| m["observation"] = Value::Array(vec![]));
    assert!(matches!(e, PolicyError::Layout(_)), "{e:?}");
}

#[test]
fn refuses_first_layer_not_matching_obs_dim() {
    // Drop the first term (foot_contact, 4): layout dim 20, network takes 24.
    let e = err_with(|m, _| {
        m["observation"].as_array_mut().unwrap().remove(0);
    });
    assert!(
        matches!(
            e,
            PolicyError::ObsDim {
                obs_dim: 20,
                first_layer_in: 24
            }
        ),
        "{e:?}"
    );
}

#[test]
fn refuses_wrong_action_dim() {
    let p = policy(2, 8);
    assert!(matches!(p.to_bytes(), Err(PolicyError::ActionDim(8))));
    // Hand-assembled file with an 8-output last layer.
    let (meta, _) = raw(&policy(1, 12));
    let mut t: Raw = Vec::new();
    let mut n_in = p.obs_mean.len();
    for (i, (w, b)) in p.layers.iter().enumerate() {
        t.push((
            format!("actor.{i}.weight"),
            Dtype::F32,
            vec![b.len(), n_in],
            le(w),
        ));
        t.push((format!("actor.{i}.bias"), Dtype::F32, vec![b.len()], le(b)));
        n_in = b.len();
    }
    let d = p.obs_mean.len();
    t.push(("obs_norm.mean".into(), Dtype::F32, vec![d], le(&p.obs_mean)));
    t.push(("obs_norm.std".into(), Dtype::F32, vec![d], le(&p.obs_std)));
    let e = PolicyFile::from_bytes(&assemble(Some(&meta), &t)).unwrap_err();
    assert!(matches!(e, PolicyError::ActionDim(8)), "{e:?}");
}

#[test]
fn refuses_inconsistent_shapes() {
    // Layer 1 takes 15 inputs but layer 0 gives 16.
    let e = err_with(|_, t| {
        let e = t.iter_mut().find(|e| e.0 == "actor.1.weight").unwrap();
        e.2 = vec![8, 15];
        e.3.truncate(8 * 15 * 4);
    });
    assert!(
        matches!(&e, PolicyError::Shape { name, .. } if name == "actor.1.weight"),
        "{e:?}"
    );
    // Bias length differs from the weight's rows.
    let e = err_with(|_, t| {
        let e = t.iter_mut().find(|e| e.0 == "actor.0.bias").unwrap();
        e.2 = vec![15];
        e.3.truncate(15 * 4);
    });
    assert!(
        matches!(&e, PolicyError::Shape { name, .. } if name == "actor.0.bias"),
        "{e:?}"
    );
    // Weight of rank 1.
    let e = err_with(|_, t| {
        let e = t.iter_mut().find(|e| e.0 == "actor.2.weight").unwrap();
        e.2 = vec![e.2[0] * e.2[1]];
    });
    assert!(
        matches!(&e, PolicyError::Shape { name, .. } if name == "actor.2.weight"),
        "{e:?}"
    );
    // Normalizer of the wrong length.
    let e = err_with(|_, t| {
        let e = t.iter_mut().find(|e| e.0 == "obs_norm.mean").unwrap();
        e.2 = vec![23];
        e.3.truncate(23 * 4);
    });
    assert!(
        matches!(&e, PolicyError::Shape { name, .. } if name == "obs_norm.mean"),
        "{e:?}"
    );
}

#[test]
fn refuses_missing_and_unexpected_tensors() {
    let e = err_with(|_, t| t.retain(|e| e.0 != "obs_norm.std"));
    assert!(
        matches!(&e, PolicyError::MissingTensor(n) if n == "obs_norm.std"),
        "{e:?}"
    );
    let e = err_with(|_, t| t.retain(|e| e.0 != "actor.1.bias"));
    assert!(
        matches!(&e, PolicyError::MissingTensor(n) if n == "actor.1.bias"),
        "{e:?}"
    );
    let e = err_with(|_, t| {
        t.push(("critic.0.bias".into(), Dtype::F32, vec![1], le(&[0.0])));
    });
    assert!(
        matches!(&e, PolicyError::UnexpectedTensor(n) if n == "critic.0.bias"),
        "{e:?}"
    );
    let e = err_with(|_, t| t.retain(|e| !e.0.starts_with("actor.")));
    assert!(matches!(e, PolicyError::NoLayers), "{e:?}");
}

#[test]
fn refuses_non_f32() {
    let e = err_with(|_, t| {
        let e = t.iter_mut().find(|e| e.0 == "actor.0.bias").unwrap();
        let v: Vec<u8> =
            e.3.chunks_exact(4)
                .flat_map(|c| (f32::from_le_bytes(c.try_into().unwrap()) as f64).to_le_bytes())
                .collect();
        e.1 = Dtype::F64;
        e.3 = v;
    });
    assert!(
        matches!(&e, PolicyError::WrongDtype { name, .. } if name == "actor.0.bias"),
        "{e:?}"
    );
}

#[test]
fn refuses_nan_and_inf() {
    let e = err_with(|_, t| set_f32(t, "actor.1.weight", 5, f32::NAN));
    assert!(
        matches!(&e, PolicyError::NonFinite { name, index: 5 } if name == "actor.1.weight"),
        "{e:?}"
    );
    let e = err_with(|_, t| set_f32(t, "obs_norm.mean", 2, f32::INFINITY));
    assert!(
        matches!(&e, PolicyError::NonFinite { name, .. } if name == "obs_norm.mean"),
        "{e:?}"
    );
    // The writer refuses too.
    let mut p = policy(1, 12);
    p.layers[0].1[0] = f32::NAN;
    assert!(matches!(p.to_bytes(), Err(PolicyError::NonFinite { .. })));
}

#[test]
fn refuses_non_positive_std() {
    let e = err_with(|_, t| set_f32(t, "obs_norm.std", 3, 0.0));
    assert!(matches!(e, PolicyError::ObsStd { index: 3, .. }), "{e:?}");
    let e = err_with(|_, t| set_f32(t, "obs_norm.std", 0, -1.0));
    assert!(matches!(e, PolicyError::ObsStd { index: 0, .. }), "{e:?}");
}

#[test]
fn refuses_sha_mismatch_in_metadata() {
    let e = err_with(|m, _| m["sha256_of_tensors"] = "00".repeat(32).into());
    assert!(matches!(e, PolicyError::ShaMismatch { .. }), "{e:?}");
}

#[test]
fn joint_pd_mapping_requires_scale_only() {
    let layout = ObsSpace::Full.layout();
    let meta = PolicyMeta::a1(ActionSpace::JointPd, layout.terms().to_vec());
    meta.validate().unwrap();
    assert_eq!(meta.joint_pd_action_map().unwrap().scale, 0.25);
    assert!(meta.cpg_action_map().is_none());
    let mut bad = meta.clone();
    bad.action.mu = Some([1.0, 2.0]);
    assert!(matches!(
        bad.validate(),
        Err(PolicyError::InvalidValue { .. })
    ));
    let mut bad = meta;
    bad.action.scale = None;
    assert!(matches!(
        bad.validate(),
        Err(PolicyError::InvalidValue { .. })
    ));
}

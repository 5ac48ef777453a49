//! The ONNX export checked by a runtime nobody here wrote: every shipped policy exported,
//! loaded by `tract-onnx`, and run on 1,000 random observations next to
//! `deploy::policy::Mlp` (the action mean, to 1e-5 of max(1, |a|)) and `deploy::action`
//! (the mapped output, to 1e-5).

use deploy::action::{CpgActionMap, JointPdActionMap};
use deploy::policy::{ActionSpace, Mlp, PolicyFile};
use learner::onnx;
use tract_onnx::prelude::*;

const N: usize = 1000;

/// Deterministic observations around the normalizer: mean ± 4 std (some past the clip).
fn observations(p: &PolicyFile, seed: u64) -> Vec<f32> {
    let d = p.obs_mean.len();
    let mut s = seed;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 40) as f64 / (1u64 << 24) as f64) as f32 * 2.0 - 1.0
    };
    (0..N * d)
        .map(|i| p.obs_mean[i % d] + 4.0 * p.obs_std[i % d] * next())
        .collect()
}

fn run_tract(bytes: &[u8], obs: Vec<f32>, d: usize) -> (Vec<f32>, Vec<f32>) {
    let model = tract_onnx::onnx()
        .model_for_read(&mut std::io::Cursor::new(bytes))
        .expect("tract reads the file")
        .with_input_fact(0, f32::fact([N, d]).into())
        .unwrap()
        .into_optimized()
        .unwrap()
        .into_runnable()
        .unwrap();
    let input = Tensor::from_shape(&[N, d], &obs).unwrap();
    let out = model.run(tvec!(input.into())).unwrap();
    assert_eq!(out.len(), 2);
    let v = |k: usize| {
        out[k]
            .to_plain_array_view::<f32>()
            .unwrap()
            .iter()
            .copied()
            .collect::<Vec<_>>()
    };
    (v(0), v(1))
}

fn check(path: &str) {
    let p = PolicyFile::load(cpgrl_path(path)).unwrap();
    let d = p.obs_mean.len();
    let bytes = onnx::to_bytes(&p).unwrap();
    let obs = observations(&p, 7);
    let (action, mapped) = run_tract(&bytes, obs.clone(), d);
    let mut mlp = Mlp::new(&p).unwrap();
    // action: |Δ| relative to max(1, |a|) (float32 sums in another order grow with the
    // raw output); the mapped output, what the robot runs, absolute.
    let (mut worst_a, mut worst_m, mut worst_abs, mut largest) = (0f32, 0f32, 0f32, 0f32);
    for i in 0..N {
        let mut a = [0f32; 12];
        mlp.act(&obs[i * d..(i + 1) * d], &mut a);
        let m: [f64; 12] = match p.meta.action_space {
            ActionSpace::Cpg => {
                let act = &p.meta.action;
                let map = CpgActionMap {
                    clip: act.clip,
                    mu: act.mu.unwrap(),
                    omega_hz: act.omega_hz.unwrap(),
                    psi_hz: act.psi_hz.unwrap(),
                };
                let (sp, _) = map.map(&a);
                let mut m = [0.0; 12];
                m[..4].copy_from_slice(&sp.mu);
                m[4..8].copy_from_slice(&sp.omega_hz);
                m[8..].copy_from_slice(&sp.psi_hz);
                m
            }
            ActionSpace::JointPd => {
                let map = JointPdActionMap {
                    scale: p.meta.action.scale.unwrap(),
                    clip: p.meta.action.clip,
                    nominal: p.meta.nominal_joint_pos,
                };
                map.map(&a).0
            }
        };
        for j in 0..12 {
            let d = (action[i * 12 + j] - a[j]).abs();
            worst_abs = worst_abs.max(d);
            largest = largest.max(a[j].abs());
            worst_a = worst_a.max(d / a[j].abs().max(1.0));
            worst_m = worst_m.max((mapped[i * 12 + j] - m[j] as f32).abs());
        }
    }
    eprintln!(
        "{path}: max |Δ action| {worst_abs:.2e} (relative {worst_a:.2e}, |action| ≤ {largest:.1}), \
         max |Δ mapped| {worst_m:.2e}"
    );
    assert!(
        worst_a <= 1e-5,
        "{path}: action differs by {worst_a} of max(1, |a|)"
    );
    assert!(
        worst_m <= 1e-5,
        "{path}: mapped output differs by {worst_m}"
    );
}

fn cpgrl_path(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(rel)
}

#[test]
fn every_shipped_policy_exports_and_tract_agrees_with_the_mlp() {
    let dir = cpgrl_path("configs/policies");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let path = e.unwrap().path();
        if path.extension().is_some_and(|x| x == "safetensors") {
            check(&format!(
                "configs/policies/{}",
                path.file_name().unwrap().to_string_lossy()
            ));
            n += 1;
        }
    }
    assert!(n >= 6, "{n} shipped policies");
}

#[test]
fn metadata_and_names_travel_with_the_graph() {
    use prost::Message;
    let p = PolicyFile::load(cpgrl_path("configs/policies/forward_full.safetensors")).unwrap();
    let m = candle_onnx::onnx::ModelProto::decode(onnx::to_bytes(&p).unwrap().as_slice()).unwrap();
    let meta = m
        .metadata_props
        .iter()
        .find(|e| e.key == "cpgrl_policy")
        .unwrap();
    let back: deploy::policy::PolicyMeta = serde_json::from_str(&meta.value).unwrap();
    assert_eq!(back, p.meta);
    let g = m.graph.unwrap();
    assert_eq!(g.input[0].name, "obs");
    let outs: Vec<&str> = g.output.iter().map(|o| o.name.as_str()).collect();
    assert_eq!(outs, ["action", "cpg_setpoints"]);
}

#[test]
fn an_unwritable_target_is_a_clear_error() {
    let p = PolicyFile::load(cpgrl_path("configs/policies/forward_full.safetensors")).unwrap();
    let e = onnx::export(&p, std::path::Path::new("/nonexistent-dir/p.onnx")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent-dir/p.onnx"), "{e}");
}

//! Initialisation options of the actor: per-action initial std and the output-layer
//! scale that starts a CPG-RL policy at the action-space centre.

use candle_core::{DType, Device};
use learner::model::{ActorCritic, ModelConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn model(cfg: &ModelConfig) -> candle_core::Result<ActorCritic> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    ActorCritic::new(80, 12, cfg, &mut rng, DType::F32, &Device::Cpu)
}

fn max_abs_mean(m: &ActorCritic) -> f32 {
    let obs: Vec<f32> = (0..64 * 80)
        .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
        .collect();
    let x = candle_core::Tensor::from_slice(&obs, (64, 80), &Device::Cpu).unwrap();
    let mu = m
        .action_mean(&x)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    mu.iter().fold(0.0f32, |a, v| a.max(v.abs()))
}

#[test]
fn per_action_std_and_output_scale() {
    let per: Vec<f64> = [0.3; 4].into_iter().chain([0.03; 8]).collect();
    let cfg = ModelConfig {
        init_noise_std_per_action: per.clone(),
        init_actor_output_scale: 0.01,
        ..ModelConfig::default()
    };
    let m = model(&cfg).unwrap();
    let std = m.std_vec().unwrap();
    for (a, b) in std.iter().zip(&per) {
        assert!((*a as f64 - b).abs() < 1e-7);
    }
    let default = model(&ModelConfig::default()).unwrap();
    let (small, big) = (max_abs_mean(&m), max_abs_mean(&default));
    assert!(
        small < 0.02 * big.max(1e-3) + 1e-6,
        "scaled {small} vs default {big}"
    );
    assert!(big > 0.05, "the default init is not near zero: {big}");
    let bad = ModelConfig {
        init_noise_std_per_action: vec![0.1; 5],
        ..ModelConfig::default()
    };
    assert!(model(&bad).is_err());
}

/// The fixed output scale: the mean is `s ⊙ net`, the std stays in action units (the
/// stored σ is divided by `s`), the log-prob is that of the action-unit Gaussian.
#[test]
fn action_scale_changes_units_not_the_policy() {
    let per: Vec<f64> = [0.3; 4]
        .into_iter()
        .chain([0.03; 4])
        .chain([0.01; 4])
        .collect();
    let s: Vec<f64> = [1.0; 4]
        .into_iter()
        .chain([0.1; 4])
        .chain([1.0 / 30.0; 4])
        .collect();
    let plain = model(&ModelConfig {
        init_noise_std_per_action: per.clone(),
        ..ModelConfig::default()
    })
    .unwrap();
    let scaled = model(&ModelConfig {
        init_noise_std_per_action: per.clone(),
        action_scale: s.clone(),
        ..ModelConfig::default()
    })
    .unwrap();
    let std = scaled.std_vec().unwrap();
    let raw = scaled.std.as_tensor().to_vec1::<f32>().unwrap();
    for i in 0..12 {
        assert!((std[i] as f64 - per[i]).abs() < 1e-7, "action-unit std {i}");
        assert!(
            (raw[i] as f64 - 0.3).abs() < 1e-6,
            "stored σ {i} = {}",
            raw[i]
        );
    }
    let obs: Vec<f32> = (0..8 * 80)
        .map(|i| ((i * 13 % 29) as f32 / 14.0) - 1.0)
        .collect();
    let x = candle_core::Tensor::from_slice(&obs, (8, 80), &Device::Cpu).unwrap();
    let mp = plain.action_mean(&x).unwrap();
    let ms = scaled.action_mean(&x).unwrap();
    let (vp, vs) = (
        mp.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        ms.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
    );
    for (k, (a, b)) in vp.iter().zip(&vs).enumerate() {
        let want = a * s[k % 12] as f32;
        assert!(
            (b - want).abs() < 1e-6 * (1.0 + want.abs()),
            "mean {k}: {b} vs {want}"
        );
    }
    // Same mean and std in action units → the same log-prob.
    let a = (&ms + 0.01).unwrap();
    let lp_s = scaled.log_prob(&ms, &a).unwrap().to_vec1::<f32>().unwrap();
    let lp_p = plain.log_prob(&ms, &a).unwrap().to_vec1::<f32>().unwrap();
    for (u, v) in lp_s.iter().zip(&lp_p) {
        assert!(
            (u - v).abs() < 1e-3 * (1.0 + v.abs()),
            "log-prob {u} vs {v}"
        );
    }
    assert!(model(&ModelConfig {
        action_scale: vec![1.0; 11],
        ..ModelConfig::default()
    })
    .is_err());
}

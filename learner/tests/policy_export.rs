//! The exported policy file, read back and run by `deploy::policy::Mlp`, agrees with the
//! candle actor to 1e-5 on random observations (with a non-trivial normalizer).

use candle_core::Device;
use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, Mlp, PolicyFile, PolicyMeta};
use learner::ppo::{Ppo, PpoConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn exported_policy_matches_candle_actor() {
    check_export(Vec::new());
}

/// With a fixed per-action output scale the file folds it into the last layer.
#[test]
fn exported_policy_folds_the_action_scale() {
    let s: Vec<f64> = [1.0; 4]
        .into_iter()
        .chain([0.1; 4])
        .chain([0.03; 4])
        .collect();
    check_export(s);
}

fn check_export(action_scale: Vec<f64>) {
    let layout = ObsSpace::Full.layout();
    let d = layout.dim();
    assert_eq!(d, 80);
    let cfg = PpoConfig {
        obs_normalization: true,
        obs_clip: 5.0,
        seed: 9,
        model: learner::model::ModelConfig {
            action_scale,
            ..Default::default()
        },
        ..PpoConfig::default()
    };
    let mut ppo = Ppo::new(d, 12, cfg, &Device::Cpu).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let data: Vec<f32> = (0..500 * d)
        .map(|i| rng.random_range(-1.0..1.0) * (1 + i % 7) as f32 + (i % 5) as f32)
        .collect();
    ppo.normalizer.as_mut().unwrap().update(&data);
    ppo.policy_version = 17;
    ppo.env_steps = 98_304;

    let meta = PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
    let file = ppo.export_policy(meta).unwrap();
    let bytes = file.to_bytes().unwrap();
    let back = PolicyFile::from_bytes(&bytes).unwrap();
    assert_eq!(back.meta.policy_version, 17);
    assert_eq!(back.meta.trained_env_steps, 98_304);
    assert_eq!(back.meta.obs_clip, 5.0);
    assert_eq!(back.layers.len(), 4);
    let mut mlp = Mlp::new(&back).unwrap();

    let n = 64;
    // Several entries far enough out to hit the ±5 clip after normalization.
    let obs: Vec<f32> = (0..n * d).map(|_| rng.random_range(-30.0..30.0)).collect();
    let candle = ppo.action_means(&obs).unwrap();
    let mut batch = vec![0.0f32; n * 12];
    mlp.act_batch(&obs, n, &mut batch);
    let mut worst = 0.0f32;
    for (a, b) in batch.iter().zip(&candle) {
        worst = worst.max((a - b).abs());
    }
    assert!(worst < 1e-5, "max |Mlp − candle| = {worst}");
    // Not trivially zero.
    assert!(candle.iter().any(|v| v.abs() > 1e-2));
}

//! `init_policy`: a fresh learner seeded with a policy file computes that file's policy
//! (through its own export and `deploy::policy::Mlp`) on the old task's observations,
//! ignores inputs the old task never varied, and refuses files that do not fit.

use candle_core::Device;
use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, Mlp, PolicyFile, PolicyMeta};
use learner::ppo::{Ppo, PpoConfig};
use learner::warm_start::{warm_start, WarmStartError, PRIOR_SAMPLES};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Observation dims 1 and 2 (the vy*, ωz* commands) constant 0 as in the forward task.
const CONSTANT: [usize; 2] = [1, 2];

fn cfg(seed: u64, action_scale: Vec<f64>, normalize: bool) -> PpoConfig {
    PpoConfig {
        obs_normalization: normalize,
        seed,
        model: learner::model::ModelConfig {
            action_scale,
            ..Default::default()
        },
        ..PpoConfig::default()
    }
}

fn old_task_obs(n: usize, d: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
    (0..n * d)
        .map(|i| {
            if CONSTANT.contains(&(i % d)) {
                0.0
            } else {
                rng.random_range(-1.0..1.0) * (1 + i % 7) as f32 + (i % 5) as f32
            }
        })
        .collect()
}

/// A trained-looking file: random actor, normalizer fitted on the old task's data.
fn old_policy(meta: &PolicyMeta) -> PolicyFile {
    let d = meta.observation.iter().map(|t| t.dim).sum();
    let mut ppo = Ppo::new(d, 12, cfg(3, Vec::new(), true), &Device::Cpu).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    ppo.normalizer
        .as_mut()
        .unwrap()
        .update(&old_task_obs(2000, d, &mut rng));
    ppo.policy_version = 400;
    ppo.env_steps = 3_000_000;
    ppo.export_policy(meta.clone()).unwrap()
}

fn full_meta() -> PolicyMeta {
    PolicyMeta::a1(ActionSpace::Cpg, ObsSpace::Full.layout().terms().to_vec())
}

#[test]
fn warm_started_learner_computes_the_file_policy() {
    let meta = full_meta();
    let file = old_policy(&meta);
    let d = file.obs_mean.len();
    // The new run has another seed and a per-action output scale: neither may show.
    let scale: Vec<f64> = [1.0; 4]
        .into_iter()
        .chain([0.1; 4])
        .chain([0.3; 4])
        .collect();
    let mut ppo = Ppo::new(d, 12, cfg(77, scale, true), &Device::Cpu).unwrap();
    let w = warm_start(&mut ppo, &file, &meta, PRIOR_SAMPLES).unwrap();
    assert_eq!(w.new_inputs, CONSTANT.to_vec());
    assert_eq!(w.from_version, 400);
    assert_eq!(w.from_env_steps, 3_000_000);

    let again = ppo.export_policy(meta.clone()).unwrap();
    let (mut old, mut new) = (Mlp::new(&file).unwrap(), Mlp::new(&again).unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let obs = old_task_obs(64, d, &mut rng);
    let (mut a, mut b) = ([0f32; 12], [0f32; 12]);
    let mut worst = 0f32;
    for row in obs.chunks_exact(d) {
        old.act(row, &mut a);
        new.act(row, &mut b);
        for (x, y) in a.iter().zip(&b) {
            worst = worst.max((x - y).abs());
        }
    }
    assert!(worst < 1e-4, "warm-started policy differs by {worst}");
    // Non-constant inputs keep the file's statistics exactly; a constant one starts at
    // variance 1 so that a new command enters at its own scale, not as 0.5 / eps.
    for j in 0..d {
        if CONSTANT.contains(&j) {
            assert!(
                (again.obs_std[j] - 1.0).abs() < 0.02,
                "{j}: {}",
                again.obs_std[j]
            );
        } else {
            let rel = (again.obs_std[j] - file.obs_std[j]).abs() / file.obs_std[j];
            assert!(
                rel < 1e-5,
                "{j}: {} vs {}",
                again.obs_std[j],
                file.obs_std[j]
            );
            assert!((again.obs_mean[j] - file.obs_mean[j]).abs() < 1e-5);
        }
    }
    // The new command inputs do not move the warm-started actor (their columns are 0)…
    let mut row = obs[..d].to_vec();
    new.act(&row, &mut a);
    row[1] = 0.5;
    row[2] = -0.6;
    new.act(&row, &mut b);
    assert_eq!(a, b);
    // …while the file's own (never trained) columns would have: 0.5 / eps = 50.
    old.act(&row, &mut b);
    let mut base = [0f32; 12];
    old.act(&obs[..d], &mut base);
    assert_ne!(base, b);
}

#[test]
fn files_that_do_not_fit_are_refused_and_change_nothing() {
    let meta = full_meta();
    let file = old_policy(&meta);
    let d = file.obs_mean.len();
    let mut ppo = Ppo::new(d, 12, cfg(77, Vec::new(), true), &Device::Cpu).unwrap();
    let before = ppo.export_policy(meta.clone()).unwrap();
    let mismatch = |r: Result<_, WarmStartError>| match r {
        Err(WarmStartError::Mismatch(m)) => m,
        other => panic!("expected a mismatch, got {other:?}"),
    };
    // Another observation layout.
    let medium = PolicyMeta::a1(ActionSpace::Cpg, ObsSpace::Medium.layout().terms().to_vec());
    let m = mismatch(warm_start(&mut ppo, &file, &medium, PRIOR_SAMPLES));
    assert!(m.contains("observation layouts differ"), "{m}");
    // Another action space.
    let jpd = PolicyMeta::a1(ActionSpace::JointPd, meta.observation.clone());
    let m = mismatch(warm_start(&mut ppo, &file, &jpd, PRIOR_SAMPLES));
    assert!(m.contains("action space"), "{m}");
    // Other layer sizes.
    let mut small = cfg(77, Vec::new(), true);
    small.model.actor_hidden_dims = vec![64, 64];
    let mut other = Ppo::new(d, 12, small, &Device::Cpu).unwrap();
    let m = mismatch(warm_start(&mut other, &file, &meta, PRIOR_SAMPLES));
    assert!(m.contains("actor layers"), "{m}");
    // Normalization off while the file normalizes.
    let mut plain = Ppo::new(d, 12, cfg(77, Vec::new(), false), &Device::Cpu).unwrap();
    let m = mismatch(warm_start(&mut plain, &file, &meta, PRIOR_SAMPLES));
    assert!(m.contains("obs_normalization"), "{m}");
    // Nothing was changed by the refusals.
    let after = ppo.export_policy(meta).unwrap();
    assert_eq!(before.layers, after.layers);
    assert_eq!(before.obs_std, after.obs_std);
}

/// A run that appends terms to the file's layout (`obs_extra`: sin φ, cos φ) starts from
/// the file's function: the appended inputs have zero columns and start at mean 0,
/// variance 1; a run that drops or reorders the file's terms is refused.
#[test]
fn appended_observation_terms_start_with_zero_weight() {
    use deploy::obs::{ObsTerm, ObsTermSpec};
    let meta = full_meta();
    let file = old_policy(&meta);
    let d = file.obs_mean.len();
    let mut terms = meta.observation.clone();
    terms.push(ObsTermSpec::new(ObsTerm::CpgPhiSin));
    terms.push(ObsTermSpec::new(ObsTerm::CpgPhiCos));
    let wide = PolicyMeta::a1(ActionSpace::Cpg, terms);
    let dw = d + 8;
    let mut ppo = Ppo::new(dw, 12, cfg(77, Vec::new(), true), &Device::Cpu).unwrap();
    let w = warm_start(&mut ppo, &file, &wide, PRIOR_SAMPLES).unwrap();
    let mut want = CONSTANT.to_vec();
    want.extend(d..dw);
    assert_eq!(w.new_inputs, want);
    let again = ppo.export_policy(wide.clone()).unwrap();
    assert_eq!(again.obs_mean.len(), dw);
    for j in d..dw {
        assert!(again.obs_mean[j].abs() < 1e-6 && (again.obs_std[j] - 1.0).abs() < 0.02);
    }
    let (mut old, mut new) = (Mlp::new(&file).unwrap(), Mlp::new(&again).unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let obs = old_task_obs(32, d, &mut rng);
    let (mut a, mut b) = ([0f32; 12], [0f32; 12]);
    for row in obs.chunks_exact(d) {
        old.act(row, &mut a);
        // whatever sin φ, cos φ are, the action is the file's
        let mut wide_row = row.to_vec();
        wide_row.extend((0..8).map(|k| if k < 4 { 0.7 } else { -0.7 }));
        new.act(&wide_row, &mut b);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-4, "{x} vs {y}");
        }
    }
    // the file's terms must come first, in order
    let mut swapped = wide.observation.clone();
    swapped.swap(0, 1);
    let bad = PolicyMeta::a1(ActionSpace::Cpg, swapped);
    let mut fresh = Ppo::new(dw, 12, cfg(77, Vec::new(), true), &Device::Cpu).unwrap();
    assert!(matches!(
        warm_start(&mut fresh, &file, &bad, PRIOR_SAMPLES),
        Err(WarmStartError::Mismatch(m)) if m.contains("observation layouts differ")
    ));
}

/// `init_policy_prior_samples`: the file's statistics count as that many samples, so a
/// batch from another distribution moves them by batch / (prior + batch) — far less with
/// the file's own trained count than with the default.
#[test]
fn prior_samples_set_how_fast_the_statistics_move() {
    let meta = full_meta();
    let file = old_policy(&meta);
    let d = file.obs_mean.len();
    let j = 10; // a varying input
    let shifted: Vec<f32> = {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut o = old_task_obs(12_288, d, &mut rng);
        for row in o.chunks_exact_mut(d) {
            row[j] += 5.0;
        }
        o
    };
    let moved = |prior: u64| {
        let mut ppo = Ppo::new(d, 12, cfg(77, Vec::new(), true), &Device::Cpu).unwrap();
        warm_start(&mut ppo, &file, &meta, prior).unwrap();
        let n = ppo.normalizer.as_mut().unwrap();
        let before = n.mean[j];
        n.update(&shifted);
        n.mean[j] - before
    };
    let (fast, slow) = (moved(PRIOR_SAMPLES), moved(file.meta.trained_env_steps));
    // closed form: 5 · batch / (prior + batch), up to the batch's own mean offset
    let want = |prior: f64| 5.0 * 12_288.0 / (prior + 12_288.0);
    assert!((fast - want(PRIOR_SAMPLES as f64)).abs() < 0.15, "{fast}");
    assert!((slow - want(3e6)).abs() < 0.01, "{slow}");
    assert!(fast > 40.0 * slow, "{fast} vs {slow}");
}

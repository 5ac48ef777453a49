//! The update's gradient-agreement diagnostic (`UpdateStats::grad_cosine`): the mean
//! pairwise cosine of the first epoch's minibatch policy gradients is ≈ 1 when every
//! sample pushes the policy the same way, ≈ 0 when the advantages are noise, and NaN
//! while only the critic learns.

use crate::toy;
use candle_core::Device;
use learner::ppo::{mean_pairwise_cosine, Ppo, PpoConfig, Schedule};
use learner::storage::RolloutStorage;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

#[test]
fn pairwise_cosine_closed_forms() {
    let a = vec![1.0f32, 2.0, -3.0];
    let b = vec![2.0f32, 4.0, -6.0];
    assert!((mean_pairwise_cosine(&[a.clone(), b.clone()]) - 1.0).abs() < 1e-12);
    let neg: Vec<f32> = a.iter().map(|x| -x).collect();
    assert!((mean_pairwise_cosine(&[a.clone(), neg]) + 1.0).abs() < 1e-12);
    // Orthogonal pairs: e1, e2, e3 → every cosine 0.
    let e = |i: usize| (0..3).map(|k| (k == i) as u8 as f32).collect::<Vec<f32>>();
    assert_eq!(mean_pairwise_cosine(&[e(0), e(1), e(2)]), 0.0);
    // Three vectors: pairs (a, b) = 1, (a, e0) and (b, e0) = 1/√14 each.
    let c = mean_pairwise_cosine(&[a.clone(), b, e(0)]);
    let want = (1.0 + 2.0 / 14f64.sqrt()) / 3.0;
    assert!((c - want).abs() < 1e-9, "{c} vs {want}");
    assert!(mean_pairwise_cosine(std::slice::from_ref(&a)).is_nan());
    assert!(mean_pairwise_cosine(&[]).is_nan());
    assert!(mean_pairwise_cosine(&[a, vec![0.0; 3]]).is_nan());
}

fn learner(warmup: u64) -> Ppo {
    let mut cfg = PpoConfig::default();
    cfg.model.actor_hidden_dims = vec![16, 16];
    cfg.model.critic_hidden_dims = vec![16, 16];
    cfg.entropy_coef = 0.0; // the entropy gradient is the same in every minibatch
    cfg.value_warmup_iterations = warmup;
    cfg.seed = 5;
    // Minibatch j's gradient is taken after the steps on 1..j−1; a small fixed rate keeps
    // those steps from correlating the gradients (a large step on noise biases the cosine
    // negative: the next minibatch's gradient partly undoes it).
    cfg.schedule = Schedule::Fixed;
    cfg.learning_rate = 1e-5;
    Ppo::new(toy::OBS_DIM, toy::NUM_ACTIONS, cfg, &Device::Cpu).unwrap()
}

/// Collect a batch, replace its advantages by `adv(action, mean, std)`, update; the
/// update's `grad_cosine`.
fn cosine_with(ppo: &mut Ppo, seed: u64, adv: &mut dyn FnMut(f32, f32, f32) -> f32) -> f64 {
    let mut env = toy::PointMass::new(256, seed);
    let mut st = RolloutStorage::new(16, 256, toy::OBS_DIM, toy::NUM_ACTIONS);
    toy::collect(ppo, &mut env, &mut st).unwrap();
    for i in 0..st.advantages.len() {
        st.advantages[i] = adv(st.actions[i], st.mu[i], st.sigma[i]);
    }
    ppo.update(&st).unwrap().grad_cosine
}

#[test]
fn agreeing_samples_give_cosine_near_one_and_noise_near_zero() {
    // A = (a − μ)/σ: every sample says "a larger mean is better", in every state.
    let mut ppo = learner(0);
    let c = cosine_with(&mut ppo, 1, &mut |a, mu, s| (a - mu) / s);
    assert!(c > 0.8, "consistent advantages: cosine {c}");

    // A ~ N(0, 1), independent of everything: no direction, so disjoint minibatches'
    // gradients are uncorrelated; the mean over updates is near 0.
    let mut ppo = learner(0);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut sum = 0.0;
    for k in 0..6 {
        let c = cosine_with(&mut ppo, 10 + k, &mut |_, _, _| {
            StandardNormal.sample(&mut rng)
        });
        assert!(c.is_finite() && c.abs() < 0.6, "noise: cosine {c}");
        sum += c;
    }
    assert!((sum / 6.0).abs() < 0.15, "noise: mean cosine {}", sum / 6.0);
}

#[test]
fn nan_during_the_value_warm_up_then_finite() {
    let mut ppo = learner(1);
    let c = cosine_with(&mut ppo, 1, &mut |a, mu, s| (a - mu) / s);
    assert!(c.is_nan(), "warm-up: {c}");
    let c = cosine_with(&mut ppo, 2, &mut |a, mu, s| (a - mu) / s);
    assert!(c.is_finite(), "after the warm-up: {c}");
}

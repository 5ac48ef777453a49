//! The PPO loss gradient (candle autograd, incl. the fused ELU backward) against central
//! finite differences, in f64, on a tiny actor-critic, with some ratios and some value
//! differences outside the clip range so both branches of every `max` are exercised.

use candle_core::{DType, Device, Tensor};
use learner::model::{ActorCritic, ModelConfig};
use learner::ppo::{ppo_loss, LossInputs, PpoConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn check(fused: bool) {
    learner::ops::set_fused(fused);
    let dev = Device::Cpu;
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let cfg = PpoConfig::default();
    let mcfg = ModelConfig {
        actor_hidden_dims: vec![6, 5],
        critic_hidden_dims: vec![7],
        init_noise_std: 0.7,
        ..ModelConfig::default()
    };
    let (d, a, m) = (4, 3, 32);
    let model = ActorCritic::new(d, a, &mcfg, &mut rng, DType::F64, &dev).unwrap();
    let mut rand_vec = |n: usize, lo: f64, hi: f64| -> Vec<f64> {
        (0..n).map(|_| rng.random_range(lo..hi)).collect()
    };
    let obs = Tensor::from_vec(rand_vec(m * d, -2.0, 2.0), (m, d), &dev).unwrap();
    let actions = Tensor::from_vec(rand_vec(m * a, -1.5, 1.5), (m, a), &dev).unwrap();
    // Old log-probs / values near the current ones, spread beyond the clip range.
    let mu = model.action_mean(&obs).unwrap();
    let lp = model
        .log_prob(&mu, &actions)
        .unwrap()
        .to_vec1::<f64>()
        .unwrap();
    let v = model.evaluate(&obs).unwrap().to_vec1::<f64>().unwrap();
    let off = rand_vec(m, -0.5, 0.5);
    let old_lp: Vec<f64> = lp.iter().zip(&off).map(|(l, o)| l + o).collect();
    let voff = rand_vec(m, -0.5, 0.5);
    let target: Vec<f64> = v.iter().zip(&voff).map(|(v, o)| v + o).collect();
    let inputs = LossInputs {
        obs,
        actions,
        old_log_probs: Tensor::from_vec(old_lp, m, &dev).unwrap(),
        target_values: Tensor::from_vec(target, m, &dev).unwrap(),
        returns: Tensor::from_vec(rand_vec(m, -1.0, 1.0), m, &dev).unwrap(),
        advantages: Tensor::from_vec(rand_vec(m, -1.0, 1.0), m, &dev).unwrap(),
    };
    let clipped = off.iter().filter(|o| o.abs() > 0.25).count();
    assert!(clipped > 3 && clipped < m - 3, "{clipped}");

    let loss = |_: ()| -> f64 {
        ppo_loss(&model, &inputs, &cfg)
            .unwrap()
            .total
            .to_scalar::<f64>()
            .unwrap()
    };
    let grads = ppo_loss(&model, &inputs, &cfg)
        .unwrap()
        .total
        .backward()
        .unwrap();
    let h = 1e-6;
    let mut checked = 0;
    for (name, var) in model.named_vars() {
        let g = grads
            .get(&var)
            .unwrap_or_else(|| panic!("no grad for {name}"))
            .flatten_all()
            .unwrap()
            .to_vec1::<f64>()
            .unwrap();
        let shape = var.dims().to_vec();
        let base = var.flatten_all().unwrap().to_vec1::<f64>().unwrap();
        for i in 0..base.len() {
            let mut p = base.clone();
            p[i] += h;
            var.set(&Tensor::from_vec(p.clone(), shape.as_slice(), &dev).unwrap())
                .unwrap();
            let lp = loss(());
            p[i] -= 2.0 * h;
            var.set(&Tensor::from_vec(p, shape.as_slice(), &dev).unwrap())
                .unwrap();
            let lm = loss(());
            var.set(&Tensor::from_vec(base.clone(), shape.as_slice(), &dev).unwrap())
                .unwrap();
            let fd = (lp - lm) / (2.0 * h);
            assert!(
                (fd - g[i]).abs() <= 1e-6 * (1.0 + g[i].abs()),
                "{name}[{i}]: autograd {} vs finite difference {fd}",
                g[i]
            );
            checked += 1;
        }
    }
    assert!(checked > 100);
    learner::ops::set_fused(true);
}

#[test]
fn loss_gradient_matches_finite_differences() {
    // Fused ELU first, then candle's own ELU (same test process, run sequentially).
    check(true);
    check(false);
}

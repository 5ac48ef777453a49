//! The KL-adaptive learning rate follows rsl_rl's rule, on a script and inside updates.

use crate::toy;
use candle_core::Device;
use learner::ppo::{adapt_learning_rate, Ppo, PpoConfig};
use learner::storage::RolloutStorage;

#[test]
fn scripted_kl_sequence() {
    let cfg = PpoConfig::default();
    let mut lr = 1e-3;
    let mut step = |kl: f64| {
        lr = adapt_learning_rate(lr, kl, &cfg);
        lr
    };
    let eq = |a: f64, b: f64| assert!((a - b).abs() <= 1e-15 * b.abs().max(1e-300), "{a} vs {b}");
    eq(step(0.03), 1e-3 / 1.5); // > 2·0.01: decrease
    eq(step(0.001), 1e-3); // < 0.005: increase
    eq(step(0.01), 1e-3); // in band
    eq(step(0.02), 1e-3); // exactly 2·desired: not greater
    eq(step(0.005), 1e-3); // exactly desired/2: not smaller
    eq(step(0.0), 1e-3); // KL = 0 never increases (rsl_rl's `kl_mean > 0`)
    eq(step(f64::NAN), 1e-3); // NaN changes nothing
                              // Floor: 1e-3 / 1.5^k reaches 1e-5 after 12 steps and stays.
    let mut last = 0.0;
    for _ in 0..30 {
        last = step(1.0);
    }
    assert_eq!(last, 1e-5);
    eq(step(0.004), 1.5e-5);
    // Cap.
    for _ in 0..40 {
        last = step(1e-4);
    }
    assert_eq!(last, 1e-2);
    eq(step(0.5), 1e-2 / 1.5);
}

/// Inside real updates the optimizer's lr is the rule replayed over the minibatch KLs.
#[test]
fn update_applies_the_rule_per_minibatch() {
    let mut cfg = PpoConfig::default();
    cfg.model.actor_hidden_dims = vec![16, 16];
    cfg.model.critic_hidden_dims = vec![16, 16];
    cfg.seed = 3;
    let dev = Device::Cpu;
    let mut ppo = Ppo::new(toy::OBS_DIM, toy::NUM_ACTIONS, cfg.clone(), &dev).unwrap();
    let mut env = toy::PointMass::new(16, 3);
    let mut st = RolloutStorage::new(8, 16, toy::OBS_DIM, toy::NUM_ACTIONS);
    let mut lr = cfg.learning_rate;
    for _ in 0..4 {
        let it = toy::iteration(&mut ppo, &mut env, &mut st).unwrap();
        assert_eq!(it.update.kls.len(), 20);
        for kl in &it.update.kls {
            lr = adapt_learning_rate(lr, *kl, &cfg);
        }
        assert_eq!(ppo.optimizer.lr, lr);
        assert_eq!(it.update.learning_rate, lr);
    }
}

/// The values of every variable whose name starts with `prefix`, in order.
fn snapshot(p: &Ppo, prefix: &str) -> Vec<f32> {
    p.model.flat_values(prefix).unwrap()
}

/// During the value warm-up only the critic moves; the lr is not adapted; afterwards the
/// actor learns as usual.
#[test]
fn value_warmup_trains_only_the_critic() {
    let mut cfg = PpoConfig::default();
    cfg.model.actor_hidden_dims = vec![16, 16];
    cfg.model.critic_hidden_dims = vec![16, 16];
    cfg.value_warmup_iterations = 2;
    cfg.seed = 5;
    let dev = Device::Cpu;
    let mut ppo = Ppo::new(toy::OBS_DIM, toy::NUM_ACTIONS, cfg.clone(), &dev).unwrap();
    let mut env = toy::PointMass::new(16, 5);
    let mut st = RolloutStorage::new(8, 16, toy::OBS_DIM, toy::NUM_ACTIONS);
    let (actor0, std0, critic0) = (
        snapshot(&ppo, "actor"),
        snapshot(&ppo, "std"),
        snapshot(&ppo, "critic"),
    );
    for _ in 0..2 {
        let it = toy::iteration(&mut ppo, &mut env, &mut st).unwrap();
        assert!(it.update.kls.is_empty(), "no KL adaptation during warm-up");
        assert_eq!(ppo.optimizer.lr, cfg.learning_rate);
    }
    assert_eq!(snapshot(&ppo, "actor"), actor0);
    assert_eq!(snapshot(&ppo, "std"), std0);
    assert_ne!(snapshot(&ppo, "critic"), critic0);
    // Each variable counts its own Adam steps: the actor's bias correction starts with
    // its first step, not at the critic's 40th.
    let steps = |ppo: &Ppo, prefix: &str| -> Vec<u64> {
        ppo.optimizer
            .params
            .iter()
            .filter(|p| p.name.starts_with(prefix))
            .map(|p| p.step)
            .collect()
    };
    assert!(steps(&ppo, "actor").iter().all(|&s| s == 0));
    assert!(steps(&ppo, "std").iter().all(|&s| s == 0));
    assert!(steps(&ppo, "critic").iter().all(|&s| s == 40));
    let it = toy::iteration(&mut ppo, &mut env, &mut st).unwrap();
    assert_eq!(it.update.kls.len(), 20);
    assert_ne!(snapshot(&ppo, "actor"), actor0);
    assert!(steps(&ppo, "actor").iter().all(|&s| s == 20));
    assert!(steps(&ppo, "critic").iter().all(|&s| s == 60));
    assert_eq!(ppo.optimizer.step_t, 60);
}

/// With `critic_learning_rate` the critic steps at its own fixed rate: an actor rate of
/// 1e-9 leaves the actor (almost) still while the critic moves as at 1e-3.
#[test]
fn critic_learning_rate_is_independent_of_the_actor_rate() {
    let mut cfg = PpoConfig::default();
    cfg.model.actor_hidden_dims = vec![16, 16];
    cfg.model.critic_hidden_dims = vec![16, 16];
    cfg.schedule = learner::ppo::Schedule::Fixed;
    cfg.learning_rate = 1e-9;
    cfg.critic_learning_rate = Some(1e-3);
    cfg.seed = 9;
    let dev = Device::Cpu;
    let mut ppo = Ppo::new(toy::OBS_DIM, toy::NUM_ACTIONS, cfg.clone(), &dev).unwrap();
    let mut env = toy::PointMass::new(16, 9);
    let mut st = RolloutStorage::new(8, 16, toy::OBS_DIM, toy::NUM_ACTIONS);
    let max_delta = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
    };
    let (actor0, critic0) = (snapshot(&ppo, "actor"), snapshot(&ppo, "critic"));
    toy::iteration(&mut ppo, &mut env, &mut st).unwrap();
    let da = max_delta(&snapshot(&ppo, "actor"), &actor0);
    let dc = max_delta(&snapshot(&ppo, "critic"), &critic0);
    assert!(da < 1e-6, "actor moved {da}");
    assert!(dc > 1e-3, "critic moved only {dc}");
    let bad = "[ppo]\ncritic_learning_rate = -1.0\n";
    assert!(learner::runner::TrainConfig::from_toml_str(bad).is_err());
}

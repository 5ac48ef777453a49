//! Decoupled PPO (`proximal_policy = "current"`): on data of the current policy it is
//! rsl_rl's update; on data one version old its ratio and KL start from the policy the
//! update begins at (KL 0 before the first step), and its importance weights
//! `π_prox / π_behav` average to ≈ 1 over the behaviour policy's samples.

use crate::toy;
use candle_core::Device;
use learner::ppo::{Ppo, PpoConfig, ProximalPolicy};
use learner::storage::RolloutStorage;

fn learner(p: ProximalPolicy) -> Ppo {
    let mut cfg = PpoConfig::default();
    cfg.model.actor_hidden_dims = vec![32, 32];
    cfg.model.critic_hidden_dims = vec![32, 32];
    cfg.proximal_policy = p;
    cfg.seed = 11;
    Ppo::new(toy::OBS_DIM, toy::NUM_ACTIONS, cfg, &Device::Cpu).unwrap()
}

fn batch(ppo: &mut Ppo, seed: u64) -> RolloutStorage {
    let mut env = toy::PointMass::new(128, seed);
    let mut st = RolloutStorage::new(16, 128, toy::OBS_DIM, toy::NUM_ACTIONS);
    toy::collect(ppo, &mut env, &mut st).unwrap();
    st
}

fn params(p: &Ppo) -> Vec<f32> {
    p.model.flat_values("").unwrap()
}

#[test]
fn same_update_on_data_of_the_current_policy() {
    let mut b = learner(ProximalPolicy::Behaviour);
    let mut c = learner(ProximalPolicy::Current);
    for k in 0..3 {
        let (sb, sc) = (batch(&mut b, k), batch(&mut c, k));
        let ub = b.update(&sb).unwrap();
        let uc = c.update(&sc).unwrap();
        assert!(
            (uc.proximal_weight - 1.0).abs() < 1e-5,
            "{}",
            uc.proximal_weight
        );
        assert_eq!(ub.proximal_weight, 1.0);
        for (x, y) in ub.kls.iter().zip(&uc.kls) {
            assert!((x - y).abs() <= 1e-6 + 1e-3 * x.abs(), "kl {x} vs {y}");
        }
        let (pb, pc) = (params(&b), params(&c));
        let max = pb
            .iter()
            .zip(&pc)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(max < 1e-4, "update {k}: parameters differ by {max}");
    }
}

#[test]
fn lagged_data_is_measured_from_the_update_start() {
    let mut b = learner(ProximalPolicy::Behaviour);
    let mut c = learner(ProximalPolicy::Current);
    // Batches of version 0, then one update on a fresh batch: the old batch is one
    // version behind.
    let (old_b, old_c) = (batch(&mut b, 1), batch(&mut c, 1));
    let (new_b, new_c) = (batch(&mut b, 2), batch(&mut c, 2));
    b.update(&new_b).unwrap();
    c.update(&new_c).unwrap();
    let ub = b.update(&old_b).unwrap();
    let uc = c.update(&old_c).unwrap();
    // Behaviour-referenced: the first minibatch's KL is the lag's own, KL(π_0 ‖ π_1).
    assert!(ub.kls[0] > 1e-5, "behaviour kl {}", ub.kls[0]);
    // Decoupled: the first minibatch's KL is taken before any step from the proximal
    // policy, which is the current one (rsl_rl's KL formula has a 1e-5 floor).
    assert!(
        uc.kls[0] < 2e-5 && uc.kls[0] < 0.01 * ub.kls[0],
        "decoupled kl {} vs {}",
        uc.kls[0],
        ub.kls[0]
    );
    // E_behav[π_prox / π_behav] = 1 (truncation at 2 only lowers it).
    assert!(
        (uc.proximal_weight - 1.0).abs() < 0.05 && uc.proximal_weight != 1.0,
        "weights {}",
        uc.proximal_weight
    );
}

//! PPO solves the point-mass task (`learner::toy`) from three seeds: the deterministic
//! evaluation return (64 seeded episodes of 100 steps; ≈ 88 is the best reachable,
//! the untrained policy scores 12–21) reaches ≥ 80 within 60 iterations of
//! 64 envs × 24 steps, with [64, 64] networks and the paper's PPO settings.

use crate::toy;
use candle_core::Device;
use learner::ppo::{Ppo, PpoConfig};
use learner::storage::RolloutStorage;

const TARGET: f32 = 80.0;
const MAX_ITERS: usize = 60;

/// Iterations needed to reach the target (checked every 5), the untrained and the
/// final evaluation return.
fn run(seed: u64) -> (Option<usize>, f32, f32) {
    let mut cfg = PpoConfig::default();
    cfg.model.actor_hidden_dims = vec![64, 64];
    cfg.model.critic_hidden_dims = vec![64, 64];
    cfg.seed = seed;
    let mut ppo = Ppo::new(toy::OBS_DIM, toy::NUM_ACTIONS, cfg, &Device::Cpu).unwrap();
    let (n, t) = (64, 24);
    let mut env = toy::PointMass::new(n, 1000 + seed);
    let mut st = RolloutStorage::new(t, n, toy::OBS_DIM, toy::NUM_ACTIONS);
    let initial = toy::evaluate(&ppo, 64, 99).unwrap();
    let mut last = initial;
    for it in 1..=MAX_ITERS {
        toy::iteration(&mut ppo, &mut env, &mut st).unwrap();
        if it % 5 == 0 {
            last = toy::evaluate(&ppo, 64, 99).unwrap();
            if last >= TARGET {
                return (Some(it), initial, last);
            }
        }
    }
    (None, initial, last)
}

#[test]
fn ppo_solves_point_mass_from_three_seeds() {
    for seed in 0..3 {
        let (iters, initial, last) = run(seed);
        eprintln!("seed {seed}: untrained {initial:.1} → {last:.1} after {iters:?} iterations");
        assert!(initial < 40.0, "untrained policy already good? {initial}");
        assert!(
            iters.is_some(),
            "seed {seed}: eval return {last:.1} < {TARGET} after {MAX_ITERS} iterations"
        );
    }
}

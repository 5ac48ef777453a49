//! 6 iterations straight vs 3 + checkpoint (file) + load + 3 give bit-identical learners.

use candle_core::Device;
use learner::checkpoint;
use learner::ppo::{Ppo, PpoConfig};
use learner::storage::RolloutStorage;
use learner::toy::{self, PointMass, PointMassState};

const N: usize = 32;
const T: usize = 16;

fn cfg() -> PpoConfig {
    let mut c = PpoConfig {
        obs_normalization: true,
        seed: 21,
        ..PpoConfig::default()
    };
    c.model.actor_hidden_dims = vec![32, 32];
    c.model.critic_hidden_dims = vec![32, 32];
    c
}

fn iterate(ppo: &mut Ppo, env: &mut PointMass, k: usize) -> Vec<f64> {
    let mut st = RolloutStorage::new(T, N, toy::OBS_DIM, toy::NUM_ACTIONS);
    (0..k)
        .map(|_| toy::iteration(ppo, env, &mut st).unwrap().update.value_loss)
        .collect()
}

/// Everything that must match, as raw bits.
fn fingerprint(ppo: &Ppo) -> Vec<u64> {
    let mut v = Vec::new();
    for p in &ppo.optimizer.params {
        v.push(p.step);
        for t in [p.var.as_tensor(), &p.m, &p.v] {
            let x = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            v.extend(x.iter().map(|f| f.to_bits() as u64));
        }
    }
    v.push(ppo.optimizer.lr.to_bits());
    v.push(ppo.optimizer.step_t);
    v.extend([ppo.iteration, ppo.env_steps, ppo.policy_version]);
    let n = ppo.normalizer.as_ref().unwrap();
    v.extend(n.mean.iter().chain(&n.m2).map(|f| f.to_bits()));
    v.push(n.count);
    v
}

#[test]
fn resume_is_bit_identical() {
    let dev = Device::Cpu;
    // Straight.
    let mut a = Ppo::new(toy::OBS_DIM, toy::NUM_ACTIONS, cfg(), &dev).unwrap();
    let mut env_a = PointMass::new(N, 5);
    let losses_a = iterate(&mut a, &mut env_a, 6);

    // Interrupted.
    let mut b = Ppo::new(toy::OBS_DIM, toy::NUM_ACTIONS, cfg(), &dev).unwrap();
    let mut env_b = PointMass::new(N, 5);
    let mut losses_b = iterate(&mut b, &mut env_b, 3);
    let dir = std::env::temp_dir().join(format!("cpgrl-ckpt-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("learner.ckpt.safetensors");
    checkpoint::save(&path, &b, serde_json::to_value(env_b.state()).unwrap()).unwrap();
    let before = fingerprint(&b);
    drop(b);
    drop(env_b);
    let (mut c, extra) = checkpoint::load(&path, &dev).unwrap();
    assert_eq!(
        fingerprint(&c),
        before,
        "load restores the saved state exactly"
    );
    let st: PointMassState = serde_json::from_value(extra).unwrap();
    let mut env_c = PointMass::from_state(&st);
    losses_b.extend(iterate(&mut c, &mut env_c, 3));
    std::fs::remove_dir_all(&dir).unwrap();

    assert_eq!(losses_a, losses_b);
    assert_eq!(fingerprint(&a), fingerprint(&c));
    assert_eq!(env_a.state(), env_c.state());
    assert_eq!(a.iteration, 6);
    // The RNG continues from the same position.
    assert_eq!(
        checkpoint::RngState::of(&a.rng),
        checkpoint::RngState::of(&c.rng)
    );
}

#[test]
fn refuses_garbage() {
    assert!(checkpoint::from_bytes(b"nope", &Device::Cpu).is_err());
}

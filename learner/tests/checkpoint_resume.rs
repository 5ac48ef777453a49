//! 6 iterations straight vs 3 + checkpoint (file) + load + 3 give bit-identical learners.

use crate::toy::{self, PointMass, PointMassState};
use candle_core::Device;
use learner::checkpoint;
use learner::ppo::{Ppo, PpoConfig};
use learner::storage::RolloutStorage;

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

/// `bytes` with the checkpoint's JSON metadata passed through `edit` (the safetensors
/// header re-encoded; tensor offsets are relative to its end, so they stay valid).
fn edit_meta(bytes: &[u8], edit: impl Fn(&mut serde_json::Value)) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let meta = &mut header["__metadata__"][checkpoint::METADATA_KEY];
    let mut m: serde_json::Value = serde_json::from_str(meta.as_str().unwrap()).unwrap();
    edit(&mut m);
    *meta = serde_json::Value::String(m.to_string());
    let mut h = serde_json::to_vec(&header).unwrap();
    while !h.len().is_multiple_of(8) {
        h.push(b' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend(&bytes[8 + n..]);
    out
}

/// Per-variable Adam counts: a checkpoint written before them (no `adam_param_steps`)
/// loads with the shared count for every variable; a list of the wrong length is refused.
#[test]
fn adam_counts_of_older_and_bad_checkpoints() {
    let dev = Device::Cpu;
    let mut cfg = cfg();
    cfg.value_warmup_iterations = 1;
    let mut p = Ppo::new(toy::OBS_DIM, toy::NUM_ACTIONS, cfg, &dev).unwrap();
    let mut env = PointMass::new(N, 5);
    iterate(&mut p, &mut env, 2);
    let counts: Vec<u64> = p.optimizer.params.iter().map(|q| q.step).collect();
    assert!(counts.contains(&20) && counts.contains(&40), "{counts:?}");
    let bytes = checkpoint::to_bytes(&p, serde_json::Value::Null).unwrap();
    let (same, _) = checkpoint::from_bytes(&bytes, &dev).unwrap();
    let restored: Vec<u64> = same.optimizer.params.iter().map(|q| q.step).collect();
    assert_eq!(restored, counts);

    let old = edit_meta(&bytes, |m| {
        m.as_object_mut().unwrap().remove("adam_param_steps");
    });
    let (o, _) = checkpoint::from_bytes(&old, &dev).unwrap();
    assert!(o.optimizer.params.iter().all(|q| q.step == 40));

    let bad = edit_meta(&bytes, |m| {
        m["adam_param_steps"] = serde_json::json!([1, 2])
    });
    let err = checkpoint::from_bytes(&bad, &dev)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("adam_param_steps"), "{err}");
}

//! GAE and returns against hand-computed episodes with a time-out and a termination.

use learner::storage::{RolloutStorage, Transition};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Fill a 1-action, 1-obs storage of T steps × N envs from per-(t, e) closures.
fn storage(
    t_steps: usize,
    n: usize,
    value: impl Fn(usize, usize) -> f32,
    reward: impl Fn(usize, usize) -> f32,
    term: impl Fn(usize, usize) -> bool,
    trunc: impl Fn(usize, usize) -> bool,
) -> RolloutStorage {
    let mut s = RolloutStorage::new(t_steps, n, 1, 1);
    for t in 0..t_steps {
        let v: Vec<f32> = (0..n).map(|e| value(t, e)).collect();
        let r: Vec<f32> = (0..n).map(|e| reward(t, e)).collect();
        let te: Vec<bool> = (0..n).map(|e| term(t, e)).collect();
        let tr: Vec<bool> = (0..n).map(|e| trunc(t, e)).collect();
        let obs: Vec<f32> = (0..n).map(|e| (t * n + e) as f32).collect();
        let z = vec![0.0f32; n];
        s.add(&Transition {
            obs: &obs,
            actions: &z,
            log_probs: &z,
            values: &v,
            mu: &z,
            sigma: &z,
            rewards: &r,
            terminated: &te,
            truncated: &tr,
            timeout_obs: &obs,
        })
        .unwrap();
    }
    s
}

fn close(a: &[f32], b: &[f32]) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() < 1e-5, "{a:?} vs {b:?}");
    }
}

/// γ = λ = 0.5. Env 0: V = [1..6], r = 1, time-out at t = 1 with V(s_timeout) = 10,
/// termination at t = 3, V(last obs) = 8. Env 1: V = 0, r = 1, terminated *and* truncated
/// at t = 2 (termination wins: no bootstrap), V(last) = 0.
///
/// Env 0 by hand (γλ = 0.25), from the end:
///   t5: δ = 1 + 0.5·8 − 6 = −1                      A = −1
///   t4: δ = 1 + 0.5·6 − 5 = −1                      A = −1 + 0.25·(−1) = −1.25
///   t3: terminated, δ = 1 − 4 = −3                  A = −3
///   t2: δ = 1 + 0.5·4 − 3 = 0                       A = 0 + 0.25·(−3) = −0.75
///   t1: time-out, r' = 1 + 0.5·10 = 6, δ = 6 − 2 = 4  A = 4
///   t0: δ = 1 + 0.5·2 − 1 = 1                       A = 1 + 0.25·4 = 2
/// returns = A + V = [3, 6, 2.25, 1, 3.75, 5].
/// Env 1: A5 = 1, A4 = 1.25, A3 = 1.3125, A2 = 1 (done), A1 = 1.25, A0 = 1.3125; returns = A.
#[test]
fn hand_computed_episode() {
    let mut s = storage(
        6,
        2,
        |t, e| if e == 0 { (t + 1) as f32 } else { 0.0 },
        |_, _| 1.0,
        |t, e| (e == 0 && t == 3) || (e == 1 && t == 2),
        |t, e| (e == 0 && t == 1) || (e == 1 && t == 2),
    );
    // Only env 0's time-out needs a bootstrap value (index t·N + e = 2).
    assert_eq!(s.timeout_indices(), vec![2]);
    s.compute_returns(&[8.0, 0.0], &[10.0], 0.5, 0.5).unwrap();
    let col = |v: &[f32], e: usize| -> Vec<f32> { (0..6).map(|t| v[t * 2 + e]).collect() };
    close(
        &col(&s.advantages, 0),
        &[2.0, 4.0, -0.75, -3.0, -1.25, -1.0],
    );
    close(&col(&s.returns, 0), &[3.0, 6.0, 2.25, 1.0, 3.75, 5.0]);
    close(
        &col(&s.advantages, 1),
        &[1.3125, 1.25, 1.0, 1.3125, 1.25, 1.0],
    );
    close(&col(&s.returns, 1), &[1.3125, 1.25, 1.0, 1.3125, 1.25, 1.0]);

    // Normalization over the whole batch (12 samples), unbiased std.
    let raw: Vec<f64> = s.advantages.iter().map(|a| *a as f64).collect();
    let mean = raw.iter().sum::<f64>() / 12.0;
    let std = (raw.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / 11.0).sqrt();
    s.normalize_advantages();
    let expect: Vec<f32> = raw.iter().map(|a| ((a - mean) / std) as f32).collect();
    close(&s.advantages, &expect);
    // Returns are not normalized.
    close(&col(&s.returns, 0), &[3.0, 6.0, 2.25, 1.0, 3.75, 5.0]);
}

/// Defaults γ = 0.99, λ = 0.95, r = 1, V = 0, no episode end: closed form
/// A_t = (1 − (γλ)^(T−t)) / (1 − γλ) + γ(γλ)^(T−1−t)·V_last.
#[test]
fn closed_form_without_dones() {
    let (g, l, t_steps) = (0.99f64, 0.95f64, 24usize);
    let v_last = 3.0f64;
    let mut s = storage(
        t_steps,
        1,
        |_, _| 0.0,
        |_, _| 1.0,
        |_, _| false,
        |_, _| false,
    );
    s.compute_returns(&[v_last as f32], &[], g as f32, l as f32)
        .unwrap();
    for t in 0..t_steps {
        let gl = g * l;
        let k = (t_steps - t) as i32;
        let expect = (1.0 - gl.powi(k)) / (1.0 - gl) + g * gl.powi(k - 1) * v_last;
        assert!((s.advantages[t] as f64 - expect).abs() < 1e-4, "t={t}");
        assert_eq!(s.returns[t], s.advantages[t]);
    }
}

#[test]
fn refuses_partial_storage_and_wrong_lengths() {
    let mut s = RolloutStorage::new(3, 2, 1, 1);
    assert!(s.compute_returns(&[0.0, 0.0], &[], 0.99, 0.95).is_err());
    let mut s = storage(2, 2, |_, _| 0.0, |_, _| 0.0, |_, _| false, |t, _| t == 0);
    assert!(s.compute_returns(&[0.0], &[], 0.99, 0.95).is_err());
    // Two time-outs need two bootstrap values.
    assert!(s.compute_returns(&[0.0, 0.0], &[1.0], 0.99, 0.95).is_err());
    s.compute_returns(&[0.0, 0.0], &[1.0, 2.0], 0.99, 0.95)
        .unwrap();
}

#[test]
fn minibatches_partition_the_batch_deterministically() {
    let s = storage(24, 16, |_, _| 0.0, |_, _| 0.0, |_, _| false, |_, _| false);
    let mb1 = s.minibatch_indices(4, &mut ChaCha8Rng::seed_from_u64(5));
    let mb2 = s.minibatch_indices(4, &mut ChaCha8Rng::seed_from_u64(5));
    let mb3 = s.minibatch_indices(4, &mut ChaCha8Rng::seed_from_u64(6));
    assert_eq!(mb1, mb2);
    assert_ne!(mb1, mb3);
    assert_eq!(mb1.len(), 4);
    assert!(mb1.iter().all(|m| m.len() == 96));
    let mut all: Vec<usize> = mb1.concat();
    all.sort_unstable();
    assert_eq!(all, (0..384).collect::<Vec<_>>());
    // Shuffled, not in order.
    assert_ne!(mb1[0], (0..96).collect::<Vec<_>>());
    // Gather copies the rows of the chosen samples.
    let mut mb = learner::storage::Minibatch::default();
    s.gather(&mb1[1], &mut mb);
    for (k, &i) in mb1[1].iter().enumerate() {
        assert_eq!(mb.obs[k], i as f32);
    }
}

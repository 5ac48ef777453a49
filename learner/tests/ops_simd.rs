//! The element-wise loops of the fused dense layer (`learner::ops`) give bit-identical
//! forward values and gradients with and without the AVX2 dispatch, and match candle's
//! composite ops; `learner::alloc::keep_freed_memory` is accepted by glibc.

use candle_core::{Device, Tensor, Var};

/// Forward output and the gradients of (x, W, b) of `sum(linear(x, W, b) ⊙ r)`.
fn run(x: &Var, w: &Var, b: &Var, r: &Tensor, elu: bool) -> Vec<Vec<f32>> {
    let y = learner::ops::linear(x, w, b, elu).unwrap();
    let grads = (&y * r).unwrap().sum_all().unwrap().backward().unwrap();
    let flat = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    vec![
        flat(&y),
        flat(grads.get(x).unwrap()),
        flat(grads.get(w).unwrap()),
        flat(grads.get(b).unwrap()),
    ]
}

#[test]
fn simd_dispatch_is_bit_identical_and_matches_candle() {
    let dev = Device::Cpu;
    // Odd sizes: remainders of every vector width; 2 100 rows span several row blocks.
    let (m, k, n) = (2_100, 77, 131);
    let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (m, k), &dev).unwrap()).unwrap();
    let w = Var::from_tensor(&Tensor::randn(0f32, 0.2, (n, k), &dev).unwrap()).unwrap();
    let b = Var::from_tensor(&Tensor::randn(0f32, 0.5, n, &dev).unwrap()).unwrap();
    let r = Tensor::randn(0f32, 1.0, (m, n), &dev).unwrap();
    for elu in [true, false] {
        learner::ops::set_simd(false);
        assert!(!learner::ops::simd_in_use());
        let plain = run(&x, &w, &b, &r, elu);
        learner::ops::set_simd(true);
        let simd = run(&x, &w, &b, &r, elu);
        for (a, s) in plain.iter().zip(&simd) {
            assert_eq!(a.len(), s.len());
            assert!(
                a.iter().zip(s).all(|(a, s)| a.to_bits() == s.to_bits()),
                "AVX2 and baseline loops differ (elu {elu})"
            );
        }
        learner::ops::set_fused(false);
        let candle = run(&x, &w, &b, &r, elu);
        learner::ops::set_fused(true);
        for (name, (a, c)) in ["y", "dx", "dW", "db"].iter().zip(simd.iter().zip(&candle)) {
            let scale = c.iter().fold(1.0f32, |s, v| s.max(v.abs()));
            let err = a
                .iter()
                .zip(c)
                .fold(0.0f32, |e, (a, c)| e.max((a - c).abs()));
            assert!(
                err <= 1e-5 * scale,
                "{name} (elu {elu}): {err} vs scale {scale}"
            );
        }
        // The ELU branch is exercised on both sides of 0.
        if elu {
            assert!(simd[0].iter().any(|v| *v < -0.1) && simd[0].iter().any(|v| *v > 0.1));
        }
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        assert!(
            learner::ops::simd_in_use(),
            "AVX2 + FMA present but not used"
        );
    }
}

#[test]
fn freed_memory_is_kept_on_glibc() {
    let kept = learner::alloc::keep_freed_memory();
    assert_eq!(kept, cfg!(all(target_os = "linux", target_env = "gnu")));
    // Large allocations still work and are zeroed after the change.
    let v = vec![0u8; learner::alloc::MMAP_THRESHOLD + 1];
    assert!(v.iter().all(|b| *b == 0));
}

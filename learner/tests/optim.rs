//! Adam's bias correction counts each variable's own steps (torch's per-parameter
//! `state['step']`): a variable that starts getting gradients late — the actor after the
//! critic-only value warm-up — moves exactly as under a fresh Adam.

use candle_core::{Device, Tensor, Var};
use learner::optim::Adam;

const LR: f64 = 1e-3;

fn var(v: &[f32]) -> Var {
    Var::from_tensor(&Tensor::from_slice(v, v.len(), &Device::Cpu).unwrap()).unwrap()
}

fn values(v: &Var) -> Vec<f32> {
    v.as_tensor().to_vec1::<f32>().unwrap()
}

/// Gradients of Σ cᵢ·xᵢ over the given (variable, c) pairs: exactly c for each.
fn step(adam: &mut Adam, terms: &[(&Var, &[f32])]) {
    let mut loss: Option<Tensor> = None;
    for (v, c) in terms {
        let c = Tensor::from_slice(c, c.len(), &Device::Cpu).unwrap();
        let l = (v.as_tensor() * c).unwrap().sum_all().unwrap();
        loss = Some(match loss {
            None => l,
            Some(s) => (s + l).unwrap(),
        });
    }
    let grads = loss.unwrap().backward().unwrap();
    adam.step(&grads, 1.0).unwrap();
}

#[test]
fn a_variable_that_starts_late_steps_as_under_a_fresh_adam() {
    let (ga, gb): (&[f32], &[f32]) = (&[0.3, -2.0], &[0.5, -0.02, 4.0]);
    // `b` gets no gradient for the first 300 steps (the warm-up), then both do.
    let (a, b) = (var(&[1.0, 2.0]), var(&[0.0, 1.0, -1.0]));
    let mut late = Adam::new(
        vec![("a".into(), a.clone()), ("b".into(), b.clone())],
        LR,
        0.9,
        0.999,
        1e-8,
    )
    .unwrap();
    for _ in 0..300 {
        step(&mut late, &[(&a, ga)]);
    }
    assert_eq!(values(&b), [0.0, 1.0, -1.0], "no gradient, no move");
    assert_eq!(late.params[1].step, 0);
    // The same variable under an Adam of its own.
    let fresh_b = var(&[0.0, 1.0, -1.0]);
    let mut fresh = Adam::new(vec![("b".into(), fresh_b.clone())], LR, 0.9, 0.999, 1e-8).unwrap();
    for k in 1..=50 {
        step(&mut late, &[(&a, ga), (&b, gb)]);
        step(&mut fresh, &[(&fresh_b, gb)]);
        assert_eq!(values(&b), values(&fresh_b), "step {k}");
    }
    assert_eq!((late.params[0].step, late.params[1].step), (350, 50));
    assert_eq!(late.step_t, 350);
    // A constant gradient: every bias-corrected step is lr·sign(g) (up to ε), so 50 steps
    // move each coordinate by 50·lr. With one shared count the late variable's first
    // steps are scaled by √(1 − β₂³⁰⁰⁺ᵏ)/√(1 − β₂ᵏ) and it would move ≈ 2.9× as far.
    for ((x, x0), g) in values(&b).iter().zip([0.0f32, 1.0, -1.0]).zip(gb) {
        let moved = f64::from(x0 - x);
        let want = 50.0 * LR * f64::from(g.signum());
        assert!((moved - want).abs() < 1e-5, "moved {moved}, want {want}");
    }
}

//! The fused MLP pass (`learner::fused_mlp`, the PPO update's networks outside candle's
//! graph) gives the same numbers as candle's graph with one fused node per layer: the
//! forward output and every parameter gradient bit for bit, on 1 and 2 threads, and
//! whole PPO updates (value warm-up, asymmetric actor, output scale, decoupled PPO) end
//! at bit-identical parameters and statistics with the networks side by side, one after
//! the other, or in the graph. Bad shapes are errors, not panics.

use candle_core::{Device, Tensor, Var};
use learner::fused_mlp::{LayerParams, MlpWorkspace};
use learner::ppo::{NetworkPass, Ppo, PpoConfig, ProximalPolicy, SyntheticRollout, UpdateStats};
use learner::storage::RolloutStorage;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn flat(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

#[test]
fn one_network_matches_the_graph_bit_for_bit() {
    let dev = Device::Cpu;
    // Odd widths (vector remainders) and 1 500 rows (several row blocks of the
    // element-wise passes at width 70).
    let sizes = [23usize, 70, 41, 5];
    let rows = 1_500;
    let mut vars = Vec::new();
    for w in sizes.windows(2) {
        let wt = Tensor::randn(0f32, 0.3, (w[1], w[0]), &dev).unwrap();
        let b = Tensor::randn(0f32, 0.3, w[1], &dev).unwrap();
        vars.push((
            Var::from_tensor(&wt).unwrap(),
            Var::from_tensor(&b).unwrap(),
        ));
    }
    let x = Tensor::randn(0f32, 1.0, (rows, sizes[0]), &dev).unwrap();
    let r = Tensor::randn(0f32, 1.0, (rows, sizes[3]), &dev).unwrap();

    // The graph: one fused node per layer, loss Σ y ⊙ r (so ∂L/∂y = r).
    let mut h = x.clone();
    for (i, (w, b)) in vars.iter().enumerate() {
        h = learner::ops::linear(&h, w, b, i + 1 < vars.len()).unwrap();
    }
    let grads = (&h * &r).unwrap().sum_all().unwrap().backward().unwrap();
    let graph_y = flat(&h);
    let graph_g: Vec<(Vec<f32>, Vec<f32>)> = vars
        .iter()
        .map(|(w, b)| (flat(grads.get(w).unwrap()), flat(grads.get(b).unwrap())))
        .collect();

    let params: Vec<(Vec<f32>, Vec<f32>)> = vars.iter().map(|(w, b)| (flat(w), flat(b))).collect();
    let layers: Vec<LayerParams> = params
        .iter()
        .zip(sizes.windows(2))
        .map(|((w, b), s)| LayerParams {
            weight: w,
            bias: b,
            n_in: s[0],
            n_out: s[1],
        })
        .collect();
    let (xv, rv) = (flat(&x), flat(&r));
    let mut ws = MlpWorkspace::default();
    for threads in [1, 2, 1] {
        let y = ws.forward(&layers, &xv, rows, threads).unwrap().to_vec();
        assert_eq!(bits(&y), bits(&graph_y), "output, {threads} threads");
        let g = ws.backward(&layers, &xv, &rv, threads).unwrap();
        assert_eq!(g.len(), layers.len());
        for (i, (g, (gw, gb))) in g.iter().zip(&graph_g).enumerate() {
            assert_eq!(bits(&g.weight), bits(gw), "layer {i} dW, {threads} threads");
            assert_eq!(bits(&g.bias), bits(gb), "layer {i} db, {threads} threads");
        }
    }
    // The ELU branch is exercised on both sides of 0 in the hidden layers.
    assert!(graph_g[0].0.iter().any(|v| *v != 0.0));

    // Shapes that do not fit are errors.
    assert!(ws.forward(&layers, &xv[1..], rows, 1).is_err());
    assert!(ws.backward(&layers, &xv, &rv[1..], 1).is_err());
    let mut bad = layers.clone();
    bad[1].n_in += 1;
    assert!(ws.forward(&bad, &xv, rows, 1).is_err());
}

const OBS: usize = 21;
const ACTIONS: usize = 4;

fn config(proximal: ProximalPolicy, scale: bool) -> PpoConfig {
    let mut cfg = PpoConfig::default();
    cfg.model.actor_hidden_dims = vec![48, 24, 16];
    cfg.model.critic_hidden_dims = vec![40, 24];
    cfg.value_warmup_iterations = 1;
    cfg.critic_learning_rate = Some(1e-3);
    cfg.obs_normalization = true;
    cfg.proximal_policy = proximal;
    cfg.seed = 5;
    if scale {
        cfg.model.action_scale = vec![1.0, 0.5, 0.25, 2.0];
    }
    cfg
}

/// A synthetic rollout (random observations and rewards, actions from the policy), from
/// `seed`.
fn rollout(ppo: &mut Ppo, seed: u64) -> RolloutStorage {
    SyntheticRollout {
        steps: 12,
        envs: 200,
        obs_dim: OBS,
        obs: -2.0..2.0,
        reward: -0.1..0.1,
        p_terminated: 0.02,
        p_truncated: None,
    }
    .collect(ppo, &mut ChaCha8Rng::seed_from_u64(seed))
    .unwrap()
}

fn same_stats(a: &UpdateStats, b: &UpdateStats, what: &str) {
    let f = |s: &UpdateStats| {
        vec![
            s.value_loss,
            s.surrogate_loss,
            s.entropy,
            s.kl,
            s.grad_norm,
            s.learning_rate,
            s.proximal_weight,
        ]
    };
    assert_eq!(
        f(a).iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        f(b).iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        "{what}: {a:?} vs {b:?}"
    );
}

#[test]
fn ppo_updates_are_bit_identical_with_and_without_the_fused_pass() {
    let dev = Device::Cpu;
    for (proximal, actor_obs, scale) in [
        (ProximalPolicy::Behaviour, OBS, false),
        (ProximalPolicy::Current, OBS - 5, true),
    ] {
        let make = |pass: NetworkPass| {
            let mut cfg = config(proximal, scale);
            cfg.network_pass = pass;
            Ppo::new_asymmetric(OBS, actor_obs, ACTIONS, cfg, &dev).unwrap()
        };
        let mut graph = make(NetworkPass::Graph);
        assert!(!graph.fused_pass_usable());
        for pass in [NetworkPass::SideBySide, NetworkPass::Sequential] {
            let mut f = make(pass);
            let mut g = make(NetworkPass::Graph);
            assert!(f.fused_pass_usable());
            let what = format!("{pass:?}, {proximal:?}, actor obs {actor_obs}, scale {scale}");
            // Update 0 is the critic-only warm-up; the batch of update 2 is one version
            // old (the decoupled case weights it).
            let old = (rollout(&mut f, 9), rollout(&mut g, 9));
            for k in 0..3u64 {
                let fresh;
                let (sf, sg) = if k == 2 {
                    (&old.0, &old.1)
                } else {
                    fresh = (rollout(&mut f, k), rollout(&mut g, k));
                    (&fresh.0, &fresh.1)
                };
                let (uf, ug) = (f.update(sf).unwrap(), g.update(sg).unwrap());
                same_stats(&uf, &ug, &format!("{what}, update {k}"));
                assert_eq!(
                    bits(&f.model.flat_values("").unwrap()),
                    bits(&g.model.flat_values("").unwrap()),
                    "{what}: parameters after update {k}"
                );
            }
            graph = g;
        }
        let what = format!("{proximal:?}, actor obs {actor_obs}, scale {scale}");
        let f = graph;
        // The actor moved (it is not the warm-up's frozen actor being compared).
        let fresh = make(NetworkPass::Graph);
        assert_ne!(
            bits(&fresh.model.flat_values("actor.").unwrap()),
            bits(&f.model.flat_values("actor.").unwrap()),
            "{what}"
        );
    }
}

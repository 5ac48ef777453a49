//! Benchmark of policy inference ([512, 256, 128] ELU, obs_full, 12 actions) as the actors
//! run it: `Mlp::act_batch` over a batch of observations (blocks of 4, AVX2 where the CPU
//! has it) against the in-process baseline, `Mlp::act` called once per observation (the
//! robot's path, baseline x86-64 build). Prints ONE JSON line: µs per observation (medians
//! of 9 repetitions) and the ratio; the two paths' outputs are checked bit-identical first.

use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, Mlp, PolicyFile, PolicyMeta};
use std::hint::black_box;
use std::time::Instant;

/// A small deterministic generator for weights and observations (no RNG crate in deploy).
struct Lcg(u64);

impl Lcg {
    fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        lo + (hi - lo) * ((self.0 >> 40) as f32 / (1u64 << 24) as f32)
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> anyhow::Result<()> {
    let layout = ObsSpace::Full.layout();
    let d = layout.dim();
    let meta = PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
    let mut rng = Lcg(7);
    let sizes = [d, 512, 256, 128, 12];
    let layers = sizes
        .windows(2)
        .map(|w| {
            let s = 1.0 / (w[0] as f32).sqrt();
            let wt = (0..w[0] * w[1]).map(|_| rng.uniform(-s, s)).collect();
            let b = (0..w[1]).map(|_| rng.uniform(-s, s)).collect();
            (wt, b)
        })
        .collect();
    let p = PolicyFile {
        meta,
        layers,
        obs_mean: vec![0.0; d],
        obs_std: vec![1.0; d],
    };
    let mut mlp = Mlp::new(&p)?;
    // One rapier world's robots per actor thread (the VecEnv's batch).
    let n = 256;
    let obs: Vec<f32> = (0..n * d).map(|_| rng.uniform(-2.0, 2.0)).collect();
    let mut single = vec![0.0f32; n * 12];
    let mut batch = vec![0.0f32; n * 12];
    let mut a = [0.0f32; 12];
    let mut run_single = |mlp: &mut Mlp, out: &mut [f32]| {
        for (o, dst) in obs.chunks_exact(d).zip(out.chunks_exact_mut(12)) {
            mlp.act(black_box(o), &mut a);
            dst.copy_from_slice(&a);
        }
    };
    run_single(&mut mlp, &mut single);
    mlp.act_batch(&obs, n, &mut batch);
    anyhow::ensure!(
        single
            .iter()
            .zip(&batch)
            .all(|(a, b)| a.to_bits() == b.to_bits()),
        "act_batch differs from act"
    );
    let (mut t_single, mut t_batch) = (Vec::new(), Vec::new());
    for _ in 0..9 {
        let t = Instant::now();
        run_single(&mut mlp, &mut single);
        t_single.push(t.elapsed().as_secs_f64() * 1e6 / n as f64);
        let t = Instant::now();
        mlp.act_batch(black_box(&obs), n, &mut batch);
        t_batch.push(t.elapsed().as_secs_f64() * 1e6 / n as f64);
        black_box((&single, &batch));
    }
    let (s, b) = (median(t_single), median(t_batch));
    let macs = sizes.windows(2).map(|w| w[0] * w[1]).sum::<usize>() as f64;
    println!(
        "{}",
        serde_json::json!({
            "bench": "policy_inference",
            "hidden": [512, 256, 128],
            "obs_dim": d,
            "batch": n,
            "avx2": cfg!(target_arch = "x86_64") && {
                #[cfg(target_arch = "x86_64")]
                { std::arch::is_x86_feature_detected!("avx2") }
                #[cfg(not(target_arch = "x86_64"))]
                { false }
            },
            "act_us_per_obs": s,
            "act_batch_us_per_obs": b,
            "ratio_batch_vs_act": b / s,
            "act_batch_gflops": 2.0 * macs / b / 1e3,
            "bit_identical": true,
        })
    );
    Ok(())
}

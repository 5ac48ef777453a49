//! Benchmark of one PPO update at the paper's size: 98 304 samples (4096 envs × 24
//! steps), 5 epochs × 4 minibatches of 24 576, obs dim 80 (obs_full), 12 actions,
//! [512, 256, 128] actor and critic (`--samples 12288`: the CPU recipe's update, 4 × 3 072).
//! Prints ONE JSON line: per-rep times, the median, the ratio against PyTorch's 7.9 s on
//! 2 threads, and the phase breakdown of the median rep. In the same process it first
//! times the baselines — the element-wise loops without AVX2 (`ops::set_simd(false)`),
//! then with it, both on glibc's default malloc (the networks in candle's graph, one
//! fused node per layer) — then with freed memory kept (`learner::alloc`, what the
//! learner binaries run) still in the graph (`graph_path_s`), and last the update as the
//! learner runs it outside the graph (`learner::fused_mlp`): one network after the other
//! on all threads (`sequential_pass_s`), and last the default `network_pass`, both
//! networks side by side; and reports the ratios.
//! `--plain` uses candle's own ELU instead of the fused kernel.
//!
//! Also in the same run: the f32 FMA throughput of this box on the update's threads
//! (`learner::flops::fma_probe`, a register-only loop, median of 5), the update's FLOPs in
//! closed form (`learner::flops::mlp_update_flops`), and the fraction of the probe's peak
//! the median update reaches (`fraction_of_fma_peak`).

use anyhow::Result;
use candle_core::Device;
use clap::Parser;
use deploy::obs::ObsSpace;
use learner::ppo::{NetworkPass, Ppo, PpoConfig, SyntheticRollout, UpdateStats};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// PyTorch 2.15, 2 threads, same update (measured on this machine).
const PYTORCH_S: f64 = 7.9;

#[derive(Parser, Debug)]
#[command(about = "Time one PPO update (candle, CPU)")]
struct Args {
    /// Repetitions (median reported).
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// Samples per update (multiple of 24 × minibatches).
    #[arg(long, default_value_t = 98_304)]
    samples: usize,
    /// Epochs.
    #[arg(long, default_value_t = 5)]
    epochs: usize,
    /// Minibatches per epoch.
    #[arg(long, default_value_t = 4)]
    minibatches: usize,
    /// Use candle's built-in ELU (unfused backward).
    #[arg(long)]
    plain: bool,
    /// Instead of the update, time the individual ops of one minibatch (one JSON line).
    #[arg(long)]
    ops: bool,
}

/// The FMA probe on `threads` threads, about 0.5 s per run, median of 5 runs.
fn fma_peak(threads: usize) -> learner::flops::FmaProbe {
    let trial = learner::flops::fma_probe(threads, 1_000_000);
    let steps = ((0.5 / trial.seconds.max(1e-6)) * 1e6) as u64;
    let mut runs: Vec<_> = (0..5)
        .map(|_| learner::flops::fma_probe(threads, steps.max(1_000_000)))
        .collect();
    runs.sort_by(|a, b| a.gflops().total_cmp(&b.gflops()));
    runs[2]
}

/// Median wall time of `f` over 5 runs (after one warm-up), in ms.
fn time_ms<T>(mut f: impl FnMut() -> Result<T>) -> Result<f64> {
    drop(f()?);
    let mut t = Vec::new();
    for _ in 0..5 {
        let s = std::time::Instant::now();
        drop(f()?);
        t.push(s.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(f64::total_cmp);
    Ok(t[2])
}

/// Per-op timings at minibatch size (the shapes of the [512, 256, 128] MLP).
fn op_timings(m: usize, obs_dim: usize) -> Result<serde_json::Value> {
    use candle_core::{DType, Tensor};
    let dev = Device::Cpu;
    let mut out = serde_json::Map::new();
    let dims = [obs_dim, 512, 256, 128, 12];
    for w in dims.windows(2) {
        let (k, n) = (w[0], w[1]);
        let x = Tensor::randn(0f32, 1.0, (m, k), &dev)?;
        let wt = Tensor::randn(0f32, 1.0, (n, k), &dev)?;
        let g = Tensor::randn(0f32, 1.0, (m, n), &dev)?;
        let flops = 2.0 * (m * n * k) as f64;
        let fwd = time_ms(|| Ok(x.matmul(&wt.t()?)?))?;
        let dx = time_ms(|| Ok(g.matmul(&wt)?))?;
        let dw = time_ms(|| Ok(x.t()?.matmul(&g)?))?;
        let dw_t = time_ms(|| Ok(g.t()?.matmul(&x)?))?;
        out.insert(
            format!("matmul_{m}x{k}x{n}"),
            serde_json::json!({
                "fwd_x_wT_ms": fwd, "bwd_dx_g_w_ms": dx, "bwd_dw_xT_g_ms": dw, "bwd_dw_gT_x_ms": dw_t,
                "gflops_fwd": flops / fwd / 1e6, "gflops_dx": flops / dx / 1e6,
                "gflops_dw": flops / dw / 1e6,
            }),
        );
    }
    let x = Tensor::randn(0f32, 1.0, (m, 256), &dev)?;
    let xv = candle_core::Var::from_tensor(&x)?;
    let wv = candle_core::Var::from_tensor(&Tensor::randn(0f32, 0.05, (512, 256), &dev)?)?;
    let bv = candle_core::Var::from_tensor(&Tensor::randn(0f32, 0.05, 512, &dev)?)?;
    let z = Tensor::randn(0f32, 1.0, (m, 512), &dev)?;
    let mut e = serde_json::Map::new();
    for fused in [true, false] {
        learner::ops::set_fused(fused);
        let tag = if fused { "fused" } else { "candle" };
        e.insert(
            format!("{tag}_linear_elu_fwd"),
            time_ms(|| Ok(learner::ops::linear(&xv, &wv, &bv, true)?))?.into(),
        );
        e.insert(
            format!("{tag}_linear_elu_fwd_bwd"),
            time_ms(|| {
                let y = learner::ops::linear(&xv, &wv, &bv, true)?;
                Ok(y.sum_all()?.backward()?)
            })?
            .into(),
        );
    }
    learner::ops::set_fused(true);
    e.insert("candle_add".into(), time_ms(|| Ok((&z + &z)?))?.into());
    e.insert("candle_sum_dim0".into(), time_ms(|| Ok(z.sum(0)?))?.into());
    e.insert("candle_elu".into(), time_ms(|| Ok(z.elu(1.0)?))?.into());
    out.insert(
        format!("layer_{m}x256_to_512_ms"),
        serde_json::Value::Object(e),
    );
    out.insert("dtype".into(), format!("{:?}", DType::F32).into());
    Ok(serde_json::Value::Object(out))
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    learner::ops::set_fused(!args.plain);
    let obs_dim = ObsSpace::Full.layout().dim();
    let steps = 24;
    let envs = args.samples / steps;
    let cfg = PpoConfig {
        num_learning_epochs: args.epochs,
        num_mini_batches: args.minibatches,
        seed: 1,
        ..PpoConfig::default()
    };
    let dev = Device::Cpu;
    if args.ops {
        let mut v = op_timings(args.samples / args.minibatches, obs_dim)?;
        v["bench"] = "ppo_ops".into();
        v["rayon_threads"] = rayon::current_num_threads().into();
        println!("{v}");
        return Ok(());
    }
    let mut ppo = Ppo::new(obs_dim, 12, cfg, &dev)?;

    // A synthetic rollout: random observations, actions sampled by the policy.
    let st = SyntheticRollout {
        steps,
        envs,
        obs_dim,
        obs: -1.0..1.0,
        reward: 0.0..0.1,
        p_terminated: 0.002,
        p_truncated: Some(0.002),
    }
    .collect(&mut ppo, &mut ChaCha8Rng::seed_from_u64(2))?;

    // Baselines first (glibc's default malloc cannot be restored once changed).
    let time_variant = |ppo: &mut Ppo| -> Result<(Vec<UpdateStats>, UpdateStats)> {
        let mut runs: Vec<UpdateStats> = Vec::new();
        for _ in 0..args.reps {
            runs.push(ppo.update(&st)?);
        }
        let mut order: Vec<usize> = (0..runs.len()).collect();
        order.sort_by(|a, b| runs[*a].timing.total_s.total_cmp(&runs[*b].timing.total_s));
        let med = runs[order[order.len() / 2]].clone();
        Ok((runs, med))
    };
    ppo.cfg.network_pass = NetworkPass::Graph;
    learner::ops::set_simd(false);
    let (_, base) = time_variant(&mut ppo)?;
    learner::ops::set_simd(true);
    let simd = learner::ops::simd_in_use();
    let (_, simd_only) = time_variant(&mut ppo)?;
    let kept = learner::alloc::keep_freed_memory();
    let (_, graph) = time_variant(&mut ppo)?;
    ppo.cfg.network_pass = NetworkPass::Sequential;
    let (_, sequential) = time_variant(&mut ppo)?;
    ppo.cfg.network_pass = NetworkPass::default();
    let fused_pass = ppo.fused_pass_usable();
    let (runs, med) = time_variant(&mut ppo)?;
    let t = med.timing;
    let n_mb = (args.epochs * args.minibatches) as f64;
    let threads = candle_core::utils::get_num_threads();
    let flops = |count: fn(usize, usize, &[usize], usize, usize, usize) -> f64| {
        count(
            obs_dim,
            obs_dim,
            &[512, 256, 128],
            12,
            args.samples,
            args.epochs,
        )
    };
    let update_flops = flops(learner::flops::mlp_update_flops);
    let update_flops_computed = flops(learner::flops::mlp_update_flops_computed);
    let probe = fma_peak(threads);
    let line = serde_json::json!({
        "bench": "ppo_update",
        "samples": args.samples,
        "minibatch": args.samples / args.minibatches,
        "epochs": args.epochs,
        "minibatches": args.minibatches,
        "obs_dim": obs_dim,
        "actions": 12,
        "hidden": [512, 256, 128],
        "fused_elu": !args.plain,
        "rayon_threads": rayon::current_num_threads(),
        "candle_threads": candle_core::utils::get_num_threads(),
        "reps": args.reps,
        "times_s": runs.iter().map(|r| r.timing.total_s).collect::<Vec<_>>(),
        "median_s": t.total_s,
        "ratio_vs_pytorch_7.9s": t.total_s / PYTORCH_S,
        "baseline_no_simd_default_malloc_s": base.timing.total_s,
        "simd_default_malloc_s": simd_only.timing.total_s,
        "simd_avx2": simd,
        "freed_memory_kept": kept,
        "ratio_vs_baseline": t.total_s / base.timing.total_s,
        "ratio_simd_only_vs_baseline": simd_only.timing.total_s / base.timing.total_s,
        "graph_path_s": graph.timing.total_s,
        "sequential_pass_s": sequential.timing.total_s,
        "network_pass": format!("{:?}", NetworkPass::default()),
        "fused_pass": fused_pass,
        "ratio_vs_graph_path": t.total_s / graph.timing.total_s,
        "update_flops": update_flops,
        "update_gflops": update_flops / t.total_s / 1e9,
        "fma_probe": {
            "kind": probe.kind.name(),
            "threads": probe.threads,
            "gflops": probe.gflops(),
            "exact": probe.exact,
        },
        "fraction_of_fma_peak": update_flops / t.total_s / 1e9 / probe.gflops(),
        "update_flops_computed": update_flops_computed,
        "fraction_of_fma_peak_computed": update_flops_computed / t.total_s / 1e9 / probe.gflops(),
        "median_breakdown_s": {
            "gather": t.gather_s,
            "forward": t.forward_s,
            "backward": t.backward_s,
            "optimizer": t.optimizer_s,
        },
        "per_minibatch_ms": {
            "forward": 1e3 * t.forward_s / n_mb,
            "backward": 1e3 * t.backward_s / n_mb,
            "optimizer": 1e3 * t.optimizer_s / n_mb,
            "total": 1e3 * t.total_s / n_mb,
        },
    });
    println!("{line}");
    Ok(())
}

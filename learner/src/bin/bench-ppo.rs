//! Benchmark of one PPO update at the paper's size: 98 304 samples (4096 envs × 24
//! steps), 5 epochs × 4 minibatches of 24 576, obs dim 80 (obs_full), 12 actions,
//! [512, 256, 128] actor and critic. Prints ONE JSON line: per-rep times, the median,
//! the ratio against PyTorch's 7.9 s on 2 threads, and the phase breakdown of the
//! median rep. `--plain` uses candle's own ELU instead of the fused kernel.

use anyhow::Result;
use candle_core::Device;
use clap::Parser;
use deploy::obs::ObsSpace;
use learner::ppo::{Ppo, PpoConfig, UpdateStats};
use learner::storage::{RolloutStorage, Transition};
use rand::{Rng, SeedableRng};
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
    let mut ppo = Ppo::new(obs_dim, 12, cfg, &dev)?;

    // A synthetic rollout: random observations, actions sampled by the policy.
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut st = RolloutStorage::new(steps, envs, obs_dim, 12);
    let mut obs = vec![0.0f32; envs * obs_dim];
    let mut rewards = vec![0.0f32; envs];
    let mut terminated = vec![false; envs];
    let mut truncated = vec![false; envs];
    for _ in 0..steps {
        obs.iter_mut().for_each(|o| *o = rng.random_range(-1.0..1.0));
        rewards.iter_mut().for_each(|r| *r = rng.random_range(0.0..0.1));
        terminated.iter_mut().for_each(|t| *t = rng.random_bool(0.002));
        truncated.iter_mut().for_each(|t| *t = rng.random_bool(0.002));
        let out = ppo.act(&obs)?;
        st.add(&Transition {
            obs: &obs,
            actions: &out.actions,
            log_probs: &out.log_probs,
            values: &out.values,
            mu: &out.mu,
            sigma: &out.sigma,
            rewards: &rewards,
            terminated: &terminated,
            truncated: &truncated,
            timeout_obs: &obs,
        })?;
    }
    ppo.compute_returns(&mut st, &obs)?;

    let mut runs: Vec<UpdateStats> = Vec::new();
    for _ in 0..args.reps {
        runs.push(ppo.update(&st)?);
    }
    let mut order: Vec<usize> = (0..runs.len()).collect();
    order.sort_by(|a, b| runs[*a].timing.total_s.total_cmp(&runs[*b].timing.total_s));
    let med = &runs[order[order.len() / 2]];
    let t = med.timing;
    let n_mb = (args.epochs * args.minibatches) as f64;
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

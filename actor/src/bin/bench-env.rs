//! `bench-env`: environment throughput as ONE JSON line.
//!
//! A VecEnv of `--envs` A1s with the full controller (CPG → foot → IK → PD at 1 kHz,
//! policy at 100 Hz), obs_full and the paper reward, driven by uniformly random actions.
//! Reports policy steps/s and physics (robot-)steps/s with 1 and 2 threads, the scaling
//! from 1 to 2 threads, and the cost per env step relative to bare physics of the same
//! robots (`Sim` only, same process) — i.e. what the controller, reward and observation add.
//! Medians of `--reps` repetitions. `cargo run --release -p actor --bin bench-env`.

use actor::config::EnvConfig;
use actor::measure::median;
use actor::robot::RobotModel;
use actor::sim::Sim;
use actor::vec_env::VecEnv;
use clap::Parser;
use rand::{Rng, SeedableRng};
use std::sync::Arc;
use std::time::Instant;

#[derive(Parser, Debug)]
struct Args {
    /// Environments.
    #[arg(long, default_value_t = 64)]
    envs: usize,
    /// Policy steps per repetition.
    #[arg(long, default_value_t = 100)]
    steps: usize,
    /// Repetitions.
    #[arg(long, default_value_t = 3)]
    reps: usize,
}

/// The one output line (a struct, so the keys keep this order).
#[derive(serde::Serialize)]
struct BenchLine {
    bench: &'static str,
    envs: usize,
    decimation: usize,
    obs: &'static str,
    physics_only_robot_steps_per_s_1t: f64,
    policy_steps_per_s_1t: f64,
    physics_steps_per_s_1t: f64,
    policy_steps_per_s_2t: f64,
    scaling_1_to_2: f64,
    env_cost_vs_physics_only: f64,
    reps: usize,
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

fn env_rate(
    model: &Arc<RobotModel>,
    n: usize,
    threads: usize,
    steps: usize,
    reps: usize,
) -> anyhow::Result<f64> {
    let mut v = VecEnv::new(EnvConfig::default(), model.clone(), n, threads, 1)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut actions = vec![0.0f32; n * 12];
    let mut rates = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        for _ in 0..steps {
            for a in actions.iter_mut() {
                *a = rng.random_range(-1.0..1.0);
            }
            v.step(&actions);
        }
        rates.push((n * steps) as f64 / t.elapsed().as_secs_f64());
    }
    Ok(median(&rates))
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let reps = a.reps.max(3);
    let model = Arc::new(RobotModel::a1()?);
    let decimation = EnvConfig::default().decimation;
    // Bare physics of the same number of robots in one world, one thread.
    let mut sim = Sim::new(model.clone(), EnvConfig::default().sim, a.envs);
    let mut phys = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        for _ in 0..a.steps * decimation {
            sim.step();
        }
        phys.push((a.envs * a.steps * decimation) as f64 / t.elapsed().as_secs_f64());
    }
    let phys = median(&phys);
    let one = env_rate(&model, a.envs, 1, a.steps, reps)?;
    let two = env_rate(&model, a.envs, 2, a.steps, reps)?;
    let physics_1t = one * decimation as f64;
    let line = BenchLine {
        bench: "env",
        envs: a.envs,
        decimation,
        obs: "full",
        physics_only_robot_steps_per_s_1t: phys.round(),
        policy_steps_per_s_1t: one.round(),
        physics_steps_per_s_1t: physics_1t.round(),
        policy_steps_per_s_2t: two.round(),
        scaling_1_to_2: round3(two / one),
        env_cost_vs_physics_only: round3(phys / physics_1t),
        reps,
    };
    println!("{}", serde_json::to_string(&line)?);
    Ok(())
}

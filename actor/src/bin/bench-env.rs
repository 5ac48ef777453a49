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
    println!(
        "{{\"bench\":\"env\",\"envs\":{},\"decimation\":{decimation},\"obs\":\"full\",\"physics_only_robot_steps_per_s_1t\":{phys:.0},\"policy_steps_per_s_1t\":{one:.0},\"physics_steps_per_s_1t\":{:.0},\"policy_steps_per_s_2t\":{two:.0},\"scaling_1_to_2\":{:.3},\"env_cost_vs_physics_only\":{:.3},\"reps\":{reps}}}",
        a.envs,
        one * decimation as f64,
        two / one,
        phys / (one * decimation as f64)
    );
    Ok(())
}

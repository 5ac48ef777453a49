//! `bench-sim`: cost of the default simulation per robot-step, as ONE JSON line.
//!
//! Standing A1 robots under joint PD (Kp 100, Kd 2), default [`SimConfig`] (impulse joints),
//! 64 robots in one world and 1 robot alone, against the multibody formulation (1 robot,
//! same process) as the baseline. Medians of `--reps` (≥ 3) repetitions; wall-clock time on
//! one thread. `cargo run -p actor --release --bin bench-sim`.

use std::sync::Arc;

use actor::measure::{median_timing, time_per_robot_step};
use actor::robot::{JointModel, RobotModel};
use actor::sim::SimConfig;
use clap::Parser;

#[derive(Parser, Debug)]
struct Args {
    /// Robots per world for the main figure.
    #[arg(long, default_value_t = 64)]
    robots: usize,
    /// Repetitions (medians are reported).
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// Robot-steps per repetition.
    #[arg(long, default_value_t = 64_000)]
    robot_steps: usize,
    /// Robot-steps per repetition for the multibody baseline.
    #[arg(long, default_value_t = 5_000)]
    baseline_robot_steps: usize,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let reps = a.reps.max(3);
    let model = Arc::new(RobotModel::a1()?);
    let cfg = SimConfig::default();
    let many = median_timing(&time_per_robot_step(
        model.clone(),
        cfg.clone(),
        a.robots,
        false,
        (a.robot_steps / a.robots).max(100),
        reps,
    ));
    let one = median_timing(&time_per_robot_step(
        model.clone(),
        cfg.clone(),
        1,
        false,
        a.robot_steps / 2,
        reps,
    ));
    let mb_cfg = SimConfig {
        joint_model: JointModel::Multibody,
        ..cfg.clone()
    };
    let mb = median_timing(&time_per_robot_step(
        model,
        mb_cfg,
        1,
        false,
        a.baseline_robot_steps,
        reps,
    ));
    let joints = match cfg.joint_model {
        JointModel::Impulse => "impulse",
        JointModel::Multibody => "multibody",
    };
    let line = serde_json::json!({
        "bench": "sim",
        "joints": joints,
        "solver_iters": cfg.solver_iterations,
        "dt": cfg.dt,
        "robots_per_world": a.robots,
        "us_per_robot_step": many.wall_us,
        "steps_per_s_per_core": 1e6 / many.wall_us,
        "us_per_robot_step_1robot": one.wall_us,
        "baseline_multibody_us": mb.wall_us,
        "ratio_vs_multibody": mb.wall_us / many.wall_us,
        "cpu_us_per_robot_step": many.cpu_us,
        "reps": reps,
    });
    use std::io::Write;
    writeln!(std::io::stdout(), "{line}")?;
    Ok(())
}

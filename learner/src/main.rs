//! `learner`: trains CPG-RL policies. `learner train --config configs/train/forward.toml`
//! runs the single-node mode (environments on this machine's cores, progress bar, metrics,
//! checkpoints, the final policy file).

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use learner::runner::{Runner, TrainConfig};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "learner",
    about = "cpgrl learner: PPO training of CPG-RL policies"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Train on this machine.
    Train {
        /// Run config (TOML).
        #[arg(long, default_value = "configs/train/forward.toml")]
        config: PathBuf,
        /// Resume from the run directory's checkpoint.
        #[arg(long)]
        resume: bool,
        /// Override the iteration count.
        #[arg(long)]
        iterations: Option<u64>,
        /// Override the wall-clock limit (minutes).
        #[arg(long)]
        minutes: Option<f64>,
        /// Override the number of environments.
        #[arg(long)]
        envs: Option<usize>,
        /// Override the output directory.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Override the run seed (environments and PPO).
        #[arg(long)]
        seed: Option<u64>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().cmd {
        Cmd::Train {
            config,
            resume,
            iterations,
            minutes,
            envs,
            out,
            seed,
            quiet,
        } => {
            let path = actor::resolve_path(&config);
            let mut cfg = TrainConfig::from_file(&path)
                .with_context(|| format!("loading {}", path.display()))?;
            if let Some(i) = iterations {
                cfg.max_iterations = i;
            }
            if let Some(m) = minutes {
                cfg.max_minutes = m;
            }
            if let Some(n) = envs {
                cfg.num_envs = n;
            }
            if let Some(o) = out {
                cfg.out_dir = Some(o);
            }
            if let Some(s) = seed {
                cfg.seed = s;
                cfg.ppo.seed = s;
            }
            cfg.validate()?;
            let mut runner = Runner::new(cfg, resume)?;
            eprintln!(
                "training {} envs × {} steps on {} threads → {}",
                runner.cfg.num_envs,
                runner.cfg.num_steps_per_env,
                runner.cfg.threads,
                runner.out_dir().display()
            );
            let outcome = runner.train(!quiet)?;
            let last = outcome.history.last();
            println!(
                "{{\"policy\":\"{}\",\"iterations\":{},\"env_steps\":{},\"wall_s\":{:.1},\"mean_return\":{},\"vx_error\":{}}}",
                outcome.policy_path.display(),
                runner.ppo.iteration,
                runner.ppo.env_steps,
                outcome.wall_s,
                last.map_or(f64::NAN, |m| m.mean_return),
                last.map_or(f64::NAN, |m| m.vx_error)
            );
        }
    }
    Ok(())
}

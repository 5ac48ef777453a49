//! `sweep`: the README's single-node training once per seed, then the evaluation of each
//! policy, a table and a PNG of vx per seed (`learner::sweep`).
//!
//! ```text
//! target/release/sweep --seeds 1-5 [--config configs/train/forward_cpu.toml] [--actors 2]
//!     [--vx 0.5] [--out runs/sweep/<config name>] [-- <more learner local flags>]
//! ```
//! Per seed: `learner local --config C --actors A --max-policy-lag 2 --seed S --out
//! OUT/seed-S --quiet …`, then `eval OUT/seed-S/policy.safetensors --vx V --out
//! OUT/seed-S/eval`, both next to this binary. Writes `OUT/sweep.md` (the table, the machine
//! and the wall time), `OUT/sweep.json` and `OUT/vx_per_seed.png`, rewritten after every seed,
//! and prints one summary line per seed. A seed whose policy already has an evaluation in
//! `OUT/seed-S/eval.json` is not run again (delete it to redo the seed).

use anyhow::{bail, Context, Result};
use clap::Parser;
use learner::sweep::{self, SeedResult};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "sweep",
    about = "Train and evaluate the README recipe over seeds"
)]
struct Cli {
    /// Seeds: `1-5`, or a list `1,4,9`.
    #[arg(long, default_value = "1-5")]
    seeds: String,
    /// Run config.
    #[arg(long, default_value = "configs/train/forward_cpu.toml")]
    config: PathBuf,
    /// Actor processes.
    #[arg(long, default_value_t = 2)]
    actors: u32,
    /// `--max-policy-lag` of the learner (the README's command: 2).
    #[arg(long, default_value_t = 2)]
    max_policy_lag: u64,
    /// Forward command of the evaluation (m/s).
    #[arg(long, default_value_t = 0.5)]
    vx: f64,
    /// Output directory (default: runs/sweep/<config file stem>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// More flags for `learner local` (after `--`).
    #[arg(last = true)]
    learner_args: Vec<String>,
}

fn parse_seeds(s: &str) -> Result<Vec<u64>> {
    if let Some((a, b)) = s.split_once('-') {
        let (a, b): (u64, u64) = (a.trim().parse()?, b.trim().parse()?);
        anyhow::ensure!(a <= b, "--seeds {s}: empty range");
        return Ok((a..=b).collect());
    }
    s.split(',')
        .map(|x| x.trim().parse().with_context(|| format!("--seeds {s}")))
        .collect()
}

fn run(program: &Path, args: &[String], log: &Path) -> Result<String> {
    let out = Command::new(program)
        .args(args)
        .output()
        .with_context(|| format!("running {}", program.display()))?;
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let all = text.clone() + &String::from_utf8_lossy(&out.stderr);
    std::fs::write(log, &all).with_context(|| format!("writing {}", log.display()))?;
    if !out.status.success() {
        bail!(
            "{} {args:?}: {} (log: {})",
            program.display(),
            out.status,
            log.display()
        );
    }
    Ok(text)
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines().find_map(|l| {
                l.strip_prefix("model name")
                    .map(|m| m.trim_start_matches([' ', '\t', ':']).to_string())
            })
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpu}, {cores} cores")
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let seeds = parse_seeds(&cli.seeds)?;
    let stem = cli
        .config
        .file_stem()
        .map_or("run".into(), |s| s.to_string_lossy().to_string());
    let out = cli
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs/sweep").join(&stem));
    std::fs::create_dir_all(&out)?;
    let dir = std::env::current_exe()?
        .parent()
        .map(Path::to_path_buf)
        .context("binary directory")?;
    let (learner, eval) = (dir.join("learner"), dir.join("eval"));
    let started = Instant::now();
    let mut results: Vec<SeedResult> = Vec::new();
    for (k, &seed) in seeds.iter().enumerate() {
        let seed_dir = out.join(format!("seed-{seed}"));
        let policy = seed_dir.join("policy.safetensors");
        let train_log = seed_dir.join("train.log");
        let eval_json = seed_dir.join("eval.json");
        std::fs::create_dir_all(&seed_dir)?;
        let t0 = Instant::now();
        let train = if eval_json.exists() && train_log.exists() {
            sweep::parse_train(&std::fs::read_to_string(&train_log)?)?
        } else {
            let mut a: Vec<String> = vec![
                "local".into(),
                "--config".into(),
                cli.config.display().to_string(),
                "--actors".into(),
                cli.actors.to_string(),
                "--max-policy-lag".into(),
                cli.max_policy_lag.to_string(),
                "--seed".into(),
                seed.to_string(),
                "--out".into(),
                seed_dir.display().to_string(),
                "--quiet".into(),
            ];
            a.extend(cli.learner_args.iter().cloned());
            sweep::parse_train(&run(&learner, &a, &train_log)?)?
        };
        let eval_text = if eval_json.exists() {
            std::fs::read_to_string(&eval_json)?
        } else {
            let a = vec![
                policy.display().to_string(),
                "--vx".into(),
                cli.vx.to_string(),
                "--out".into(),
                seed_dir.join("eval").display().to_string(),
            ];
            let text = run(&eval, &a, &seed_dir.join("eval.log"))?;
            std::fs::write(&eval_json, &text)?;
            text
        };
        let r = SeedResult {
            seed,
            train,
            eval: sweep::parse_eval(&eval_text)?,
        };
        eprintln!(
            "seed {seed} ({}/{}): {} iterations in {:.1} min, vx {:.3} ± {:.3}, falls {}/{} → {} ({:.0} s)",
            k + 1,
            seeds.len(),
            r.train.iterations,
            r.train.wall_s / 60.0,
            r.eval.vx,
            r.eval.vx_std,
            r.eval.falls,
            r.eval.seeds,
            if r.walks() { "walks" } else { "does not walk" },
            t0.elapsed().as_secs_f64()
        );
        results.push(r);
        let md = format!(
            "# Seed sweep: {}\n\n{} seeds × `learner local --actors {} --max-policy-lag {}{}`; eval at vx* {} \
             (10 seeds × 20 s). Machine: {}. Sweep wall time so far: {:.1} min.\n\n{}",
            cli.config.display(),
            seeds.len(),
            cli.actors,
            cli.max_policy_lag,
            cli.learner_args
                .iter()
                .map(|x| format!(" {x}"))
                .collect::<String>(),
            cli.vx,
            machine(),
            started.elapsed().as_secs_f64() / 60.0,
            sweep::table(&results)
        );
        deploy::policy::write_atomic_bytes(&out.join("sweep.md"), md.as_bytes())?;
        deploy::policy::write_atomic_bytes(
            &out.join("sweep.json"),
            serde_json::to_string_pretty(&results)?.as_bytes(),
        )?;
        sweep::plot(&results, cli.vx, &out.join("vx_per_seed.png"))?;
    }
    print!("{}", sweep::table(&results));
    eprintln!(
        "wrote {}/sweep.md, sweep.json, vx_per_seed.png",
        out.display()
    );
    Ok(())
}

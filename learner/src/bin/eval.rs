//! `eval <policy.safetensors>`: run a policy in the rapier A1 for given commands, loads,
//! h and g_c, seeds and durations; print a table and one JSON line per evaluation, and
//! write `eval.json`, an MCAP episode (Foxglove), and the paper-style plots (Fig. 4 CPG
//! states, Fig. 5 foot trajectories, Fig. 6 load sweep, the training curve).
//!
//! ```text
//! cargo run --release -p learner --bin eval -- configs/policies/forward_full.safetensors \
//!     --vx 0.5 --seeds 10 --duration 20 --loads 0:30:3 --out runs/eval/forward_full
//! ```

use anyhow::{bail, Context, Result};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use learner::eval::{self, Change, EvalResult, EvalSpec, Param};
use learner::runner::TrainConfig;
use rayon::prelude::*;
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "eval", about = "Evaluate a cpgrl policy in the rapier A1")]
struct Cli {
    /// Policy file (safetensors).
    #[arg(required_unless_present_any = ["zero_policy", "open_loop"])]
    policy: Option<PathBuf>,
    /// Evaluate the zero-output CPG-RL network instead (mid-range setpoints μ 1.5,
    /// ω 2.25 Hz, ψ 0: the open-loop baseline), with obs_full.
    #[arg(long, conflicts_with = "policy")]
    zero_policy: bool,
    /// Evaluate an open-loop CPG gait instead: every leg holds `mu,omega,psi` (ω, ψ in
    /// Hz), with obs_full.
    #[arg(long, conflicts_with_all = ["policy", "zero_policy"], value_name = "MU,OMEGA,PSI")]
    open_loop: Option<String>,
    /// Start every leg's orientation φ at this angle (rad; default: the config's
    /// `init_phi` spread around 0): the open-loop gait's stepping direction.
    #[arg(long, allow_hyphen_values = true)]
    phi: Option<f64>,
    /// Training config whose `env` section to use (default: the built-in paper env).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Forward velocity command (m/s).
    #[arg(long, default_value_t = 0.5)]
    vx: f64,
    /// Lateral velocity command (m/s).
    #[arg(long, default_value_t = 0.0)]
    vy: f64,
    /// Yaw-rate command (rad/s).
    #[arg(long, default_value_t = 0.0)]
    wz: f64,
    /// Several commands `vx,vy,wz;vx,vy,wz;…` (overrides --vx/--vy/--wz).
    #[arg(long)]
    commands: Option<String>,
    /// Added trunk load (kg).
    #[arg(long, default_value_t = 0.0)]
    load: f64,
    /// Load sweep `from:to:step` (kg), e.g. `0:30:3` (overrides --load).
    #[arg(long)]
    loads: Option<String>,
    /// Body height h (m).
    #[arg(long, default_value_t = 0.30)]
    h: f64,
    /// Swing clearance g_c (m).
    #[arg(long = "g-c", default_value_t = 0.07)]
    g_c: f64,
    /// Sample h and g_c per robot from the environment's training ranges instead of
    /// `--h` / `--g-c` (the defaults h U[0.22, 0.32], g_c U[0.07, 0.12], or a run's
    /// with `--config`): the conditions the policy was trained for, which it does not
    /// observe.
    #[arg(long = "training-h-gc", conflicts_with_all = ["h", "g_c"])]
    training_h_gc: bool,
    /// Change a parameter while walking: `t:h:value` or `t:g_c:value` (repeatable).
    #[arg(long = "change")]
    changes: Vec<String>,
    /// Seeds (one robot each).
    #[arg(long, default_value_t = 10)]
    seeds: usize,
    /// Base seed.
    #[arg(long, default_value_t = 1000)]
    seed: u64,
    /// Episode duration (s).
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// Start of the measurement window (s).
    #[arg(long = "measure-from", default_value_t = 5.0)]
    measure_from: f64,
    /// Gaussian noise on the network output (exploration as in training; default none):
    /// one std for every action, or 12 comma-separated (μ ×4, ω ×4, ψ ×4), e.g. a
    /// training config's `init_noise_std_per_action`.
    #[arg(long = "action-std", value_delimiter = ',', num_args = 1..)]
    action_std: Vec<f64>,
    /// Score the reward's tracking terms against this command instead (VX,VY,WZ; the
    /// policy still gets its own command): what the training reward pays for the gait
    /// a different command produces, e.g. `--vx 0.6 --reward-command 0.5,0,0`.
    #[arg(
        long = "reward-command",
        allow_hyphen_values = true,
        value_name = "VX,VY,WZ"
    )]
    reward_command: Option<String>,
    /// Close an outer integral loop on the velocity command (`deploy::feedback`, not in
    /// the paper): the policy sees command + trim with ḃ = k (command − measured),
    /// |b| ≤ B_MAX (default 0.3); the figures and the reward stay against the command.
    /// `K_VX,K_VY,K_YAW[,B_MAX]` in 1/s, e.g. `0,0,1` (yaw rate only) or `1,1,1`.
    #[arg(long = "command-feedback", value_name = "K_VX,K_VY,K_YAW[,B_MAX]")]
    command_feedback: Option<String>,
    /// Keep the training randomization on.
    #[arg(long)]
    randomize: bool,
    /// Output directory (default `runs/eval/<policy stem>`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Training metrics CSV for the training-curve plot (default: `metrics.csv` next to
    /// the policy, if any).
    #[arg(long)]
    metrics: Option<PathBuf>,
    /// Skip MCAP and plots.
    #[arg(long)]
    no_plots: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
}

fn parse_commands(s: &str) -> Result<Vec<[f64; 3]>> {
    s.split(';')
        .filter(|c| !c.trim().is_empty())
        .map(|c| {
            let v: Vec<f64> = c
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .with_context(|| format!("command `{c}`"))?;
            if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
                bail!("command `{c}` must be three finite numbers vx,vy,wz");
            }
            Ok([v[0], v[1], v[2]])
        })
        .collect()
}

fn parse_loads(s: &str) -> Result<Vec<f64>> {
    let v: Vec<f64> = s
        .split(':')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("loads `{s}`"))?;
    if v.len() != 3 || v[2].is_nan() || v[2] <= 0.0 || v[1] < v[0] || v[0] < 0.0 {
        bail!("loads must be from:to:step with 0 ≤ from ≤ to and step > 0");
    }
    let n = ((v[1] - v[0]) / v[2] + 1e-9).floor() as usize;
    Ok((0..=n).map(|k| v[0] + k as f64 * v[2]).collect())
}

fn parse_change(s: &str) -> Result<Change> {
    let p: Vec<&str> = s.split(':').collect();
    if p.len() != 3 {
        bail!("change `{s}` must be t:h:value or t:g_c:value");
    }
    let param = match p[1] {
        "h" => Param::H,
        "g_c" | "gc" => Param::GC,
        o => bail!("change `{s}`: unknown parameter `{o}` (h or g_c)"),
    };
    Ok(Change {
        t_s: p[0]
            .parse()
            .with_context(|| format!("change `{s}`: time"))?,
        param,
        value: p[2]
            .parse()
            .with_context(|| format!("change `{s}`: value"))?,
    })
}

fn main() -> Result<()> {
    // PPO updates reuse MB-sized buffers: keep them mapped (learner::alloc).
    learner::alloc::keep_freed_memory();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    if let Some(t) = cli.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .context("thread pool")?;
    }
    let policy_path = cli.policy.clone().unwrap_or_else(|| {
        PathBuf::from(if cli.open_loop.is_some() {
            "open_loop"
        } else {
            "zero_policy"
        })
    });
    let policy = if cli.zero_policy || cli.open_loop.is_some() {
        let layout = actor::env::obs_layout(
            deploy::obs::ObsSpace::Full,
            actor::config::ActionSpaceKind::Cpg,
        );
        let meta = deploy::policy::PolicyMeta::a1(
            deploy::policy::ActionSpace::Cpg,
            layout.terms().to_vec(),
        );
        match &cli.open_loop {
            Some(s) => {
                let v: Vec<f64> = s
                    .split(',')
                    .map(|x| x.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .with_context(|| format!("--open-loop {s:?}: want mu,omega,psi"))?;
                let [mu, omega, psi] = v[..] else {
                    anyhow::bail!("--open-loop {s:?}: want three numbers mu,omega,psi");
                };
                let sp = deploy::cpg::CpgSetpoints {
                    mu: [mu; 4],
                    omega_hz: [omega; 4],
                    psi_hz: [psi; 4],
                };
                let map = deploy::action::CpgActionMap::PAPER;
                anyhow::ensure!(
                    (map.mu[0]..=map.mu[1]).contains(&mu)
                        && (map.omega_hz[0]..=map.omega_hz[1]).contains(&omega)
                        && (map.psi_hz[0]..=map.psi_hz[1]).contains(&psi),
                    "--open-loop {s:?}: outside the action ranges μ {:?}, ω {:?}, ψ {:?}",
                    map.mu,
                    map.omega_hz,
                    map.psi_hz
                );
                eval::constant_policy(meta, layout.dim(), map.unmap(&sp))
            }
            None => eval::zero_policy(meta, layout.dim()),
        }
    } else {
        deploy::policy::PolicyFile::load(&policy_path)
            .with_context(|| format!("loading {}", policy_path.display()))?
    };
    if !policy.meta.is_final() {
        tracing::warn!(
            policy = %policy_path.display(),
            "written by an interrupted training run (\"final\": false); `learner … --resume` finishes it"
        );
    }
    let mut base = match &cli.config {
        Some(p) => TrainConfig::from_file(p)?.env,
        None => actor::config::EnvConfig::default(),
    };
    if let Some(phi) = cli.phi {
        // checked with the rest of the environment config (`cpg.init_phi` ⊂ [−π, π])
        base.cpg.init_phi = [phi, phi];
    }
    let commands = match &cli.commands {
        Some(s) => parse_commands(s)?,
        None => vec![[cli.vx, cli.vy, cli.wz]],
    };
    let loads = match &cli.loads {
        Some(s) => parse_loads(s)?,
        None => vec![cli.load],
    };
    let schedule = cli
        .changes
        .iter()
        .map(|c| parse_change(c))
        .collect::<Result<Vec<_>>>()?;
    let reward_command = match &cli.reward_command {
        Some(s) => match parse_commands(s)?.as_slice() {
            [c] => Some(*c),
            _ => bail!("--reward-command takes one command VX,VY,WZ, got {s:?}"),
        },
        None => None,
    };
    let feedback = cli
        .command_feedback
        .as_deref()
        .map(deploy::feedback::FeedbackConfig::parse)
        .transpose()?;
    let mut specs = Vec::new();
    for c in &commands {
        for &l in &loads {
            specs.push(EvalSpec {
                command: *c,
                load_kg: l,
                h: (!cli.training_h_gc).then_some(cli.h),
                g_c: (!cli.training_h_gc).then_some(cli.g_c),
                seeds: cli.seeds,
                seed: cli.seed,
                duration_s: cli.duration,
                measure_from_s: cli.measure_from,
                schedule: schedule.clone(),
                randomize: cli.randomize,
                action_std: cli.action_std.clone(),
                reward_command,
                feedback,
                record: specs.is_empty() && !cli.no_plots,
            });
        }
    }
    // Fail fast on a policy/config mismatch before spinning up the workers.
    eval::env_config_for(&policy, &base, &specs[0])?;
    let out = cli.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs/eval").join(
            policy_path
                .file_stem()
                .map_or("policy".into(), |s| s.to_string_lossy().to_string()),
        )
    });
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let bar = ProgressBar::new(specs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{spinner} eval [{bar:30}] {pos}/{len} {elapsed} {msg}")
            .expect("template"),
    );
    let results: Vec<(EvalResult, eval::Recording)> = specs
        .par_iter()
        .map(|s| {
            let r = eval::evaluate(&policy, &base, s);
            bar.inc(1);
            r
        })
        .collect::<Result<_, _>>()?;
    bar.finish_and_clear();
    println!("{}", eval::table_header());
    for (r, _) in &results {
        println!("{}", eval::table_row(r));
    }
    for (r, _) in &results {
        let mut v = serde_json::to_value(r)?;
        if let Some(o) = v.as_object_mut() {
            o.remove("per_seed");
            o.insert("bench".into(), "eval".into());
        }
        println!("{v}");
    }
    let all: Vec<&EvalResult> = results.iter().map(|(r, _)| r).collect();
    deploy::policy::write_atomic_bytes(
        &out.join("eval.json"),
        serde_json::to_string_pretty(&all)?.as_bytes(),
    )?;
    if !cli.no_plots {
        let rec = &results[0].1;
        eval::write_mcap(rec, &out.join("eval.mcap"))?;
        let t_mid = (cli.measure_from + 5.0).min(cli.duration - 1.0).max(0.0);
        let last = rec.frames.last().map_or(0.0, |f| f.t);
        if last >= t_mid + 1.0 {
            eval::plot_cpg(rec, t_mid, &out.join("fig4_cpg.png"))?;
            eval::plot_foot_xz(rec, t_mid, 2.0, &out.join("fig5_foot_xz.png"))?;
        } else {
            eprintln!("robot 0 fell at {last:.2} s: no Fig. 4/5 plots");
        }
        if loads.len() > 1 {
            for c in &commands {
                let pts: Vec<(f64, f64, usize)> = all
                    .iter()
                    .filter(|r| r.spec.command == *c)
                    .map(|r| (r.spec.load_kg, r.vx, r.falls))
                    .collect();
                let name = format!("vx* {:.2}", c[0]);
                eval::plot_load_sweep(&[(name, pts)], c[0], &out.join("fig6_load.png"))?;
            }
        }
        let metrics = cli.metrics.clone().or_else(|| {
            let p = cli.policy.as_ref()?.parent()?.join("metrics.csv");
            p.exists().then_some(p)
        });
        if let Some(m) = metrics {
            let h = learner::metrics::read_csv(&m)?;
            learner::metrics::plot_training_curve(&h, &out.join("training_curve.png"))?;
        }
    }
    eprintln!("wrote {}", out.display());
    Ok(())
}

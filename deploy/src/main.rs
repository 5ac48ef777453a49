//! `deploy`: the robot process. Today it offers the offline tools of the controller; the
//! 100 Hz / 1 kHz loop on the A1 over UDP builds on the same library.
//!
//! `deploy gait --gait trot --seconds 2 --csv out.csv` runs the open-loop coupled CPG
//! network through the foot mapping and IK, writes the joint targets at 1 kHz as CSV and
//! prints a JSON summary (ranges per joint, clamping counters) — a check of the robot model
//! before any learning.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use deploy::controller::{Controller, ControllerConfig};
use deploy::coupled::{CoupledCpg, CoupledParams, Gait};
use deploy::JOINT_NAMES;
use std::io::Write;

#[derive(Parser)]
#[command(name = "deploy", about = "cpgrl robot process and controller tools")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum GaitArg {
    Trot,
    Walk,
    Pace,
    Bound,
}

#[derive(Subcommand)]
enum Cmd {
    /// Load a policy file (all checks), print its metadata summary and the action for one
    /// observation (zeros unless `--obs` gives a JSON list).
    Inspect {
        /// Policy file.
        policy: std::path::PathBuf,
        /// Observation as a JSON list of obs_dim numbers.
        #[arg(long)]
        obs: Option<String>,
    },
    /// Run an open-loop coupled-CPG gait through foot mapping and IK.
    Gait {
        #[arg(long, value_enum, default_value = "trot")]
        gait: GaitArg,
        /// Target amplitude μ.
        #[arg(long, default_value_t = 1.5)]
        mu: f64,
        /// Coupling weight.
        #[arg(long, default_value_t = 5.0)]
        coupling: f64,
        /// Body height h (m).
        #[arg(long, default_value_t = 0.30)]
        h: f64,
        /// Swing ground clearance g_c (m).
        #[arg(long, default_value_t = 0.07)]
        g_c: f64,
        /// Duration (s).
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// CSV output of the joint targets.
        #[arg(long)]
        csv: Option<std::path::PathBuf>,
    },
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .init();
    match Cli::parse().cmd {
        Cmd::Inspect { policy, obs } => {
            let p = deploy::policy::PolicyFile::load(&policy).with_context(|| format!("loading {}", policy.display()))?;
            let mut mlp = deploy::policy::Mlp::new(&p)?;
            let d = mlp.obs_dim();
            let o: Vec<f32> = match obs {
                Some(j) => serde_json::from_str(&j).context("--obs must be a JSON list of numbers")?,
                None => vec![0.0; d],
            };
            anyhow::ensure!(o.len() == d, "--obs has {} values, the policy expects {d}", o.len());
            let mut a = [0.0f32; 12];
            mlp.act(&o, &mut a);
            let terms: Vec<String> = p.meta.observation.iter().map(|t| format!("{:?}", t.name)).collect();
            println!(
                "{{\"policy_version\":{},\"action_space\":\"{:?}\",\"obs_dim\":{d},\"layers\":{},\"trained_env_steps\":{},\"sha256\":\"{}\",\"observation\":\"{}\",\"action\":{:?}}}",
                p.meta.policy_version,
                p.meta.action_space,
                p.layers.len(),
                p.meta.trained_env_steps,
                p.meta.sha256_of_tensors,
                terms.join(" "),
                a
            );
        }
        Cmd::Gait {
            gait,
            mu,
            coupling,
            h,
            g_c,
            seconds,
            csv,
        } => {
            anyhow::ensure!(
                seconds.is_finite() && seconds > 0.0,
                "--seconds must be positive"
            );
            anyhow::ensure!((1.0..=2.0).contains(&mu), "--mu must be in [1, 2]");
            let gait = match gait {
                GaitArg::Trot => Gait::Trot,
                GaitArg::Walk => Gait::Walk,
                GaitArg::Pace => Gait::Pace,
                GaitArg::Bound => Gait::Bound,
            };
            let net = CoupledCpg::new(
                CoupledParams::gait(gait, mu, coupling),
                gait.phase_offsets(),
            );
            let mut c = Controller::open_loop(ControllerConfig::default(), net);
            c.set_height(h);
            c.set_clearance(g_c);
            let mut out = match &csv {
                Some(p) => Some(std::io::BufWriter::new(
                    std::fs::File::create(p)
                        .with_context(|| format!("creating {}", p.display()))?,
                )),
                None => None,
            };
            if let Some(w) = out.as_mut() {
                writeln!(w, "t,{}", JOINT_NAMES.join(","))?;
            }
            let dt = 1e-3;
            let n = (seconds / dt).round() as usize;
            let mut lo = [f64::MAX; 12];
            let mut hi = [f64::MIN; 12];
            for k in 0..n {
                let q = *c.tick(dt);
                for j in 0..12 {
                    lo[j] = lo[j].min(q[j]);
                    hi[j] = hi[j].max(q[j]);
                }
                if let Some(w) = out.as_mut() {
                    let row: Vec<String> = q.iter().map(|v| format!("{v:.6}")).collect();
                    writeln!(w, "{:.3},{}", k as f64 * dt, row.join(","))?;
                }
            }
            let ranges: Vec<String> = (0..12)
                .map(|j| format!("\"{}\":[{:.4},{:.4}]", JOINT_NAMES[j], lo[j], hi[j]))
                .collect();
            println!(
                "{{\"gait\":\"{gait:?}\",\"ticks\":{n},\"ik_clamped\":{},\"joint_clamped\":{},\"ranges\":{{{}}}}}",
                c.stats.ik_clamped,
                c.stats.joint_clamped,
                ranges.join(",")
            );
        }
    }
    Ok(())
}

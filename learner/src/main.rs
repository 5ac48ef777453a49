//! `learner`: trains CPG-RL policies.
//!
//! - `learner local [--config configs/train/forward_cpu.toml] [--actors 2] [--connect <router>]`:
//!   the single-node test mode — router in-process (or the `broker` at `--connect`, which
//!   keeps the final policy for robots started later), actor processes over zenoh, progress
//!   bar, metrics, checkpoints, the final policy file;
//! - `learner serve --config <file> [--listen <ep> | --connect <router>] [--resume]`: the
//!   distributed learner (actors on other machines);
//! - `learner train --config <file>`: everything in this process, no zenoh (the fallback);
//! - `learner actor …`: an actor process (the `actor` binary's code), used when no `actor`
//!   binary sits next to this one;
//! - `learner config --print <file>`: a run config as it resolves, beside the defaults;
//! - `learner acl --cluster <cluster.toml>`: the secured router's config with the access
//!   control for every actor and robot of the cluster file;
//! - `learner pubkey --key <file>`: the public key of a policy-signing key;
//! - `learner export --onnx <policy.safetensors> --out <policy.onnx>`: the deterministic
//!   policy as an ONNX graph (`learner::onnx`);
//! - `learner annotate --config <run.toml> <policy.safetensors>`: write what the run config
//!   trained the policy for (`trained_for`: command box, h and g_c ranges, randomization)
//!   into a file that lacks it; the tensors are unchanged.

/// SIGINT / SIGTERM → finish the current iteration, checkpoint, write the final policy.
#[path = "../../actor/src/stop.rs"]
mod stop;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use learner::cluster::ServeOptions;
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
    /// Train on this machine (SIGINT / SIGTERM: finish the iteration, checkpoint, write the
    /// policy, exit 0).
    #[command(mut_arg("envs", |a| a.help("Override the number of environments")))]
    Train {
        /// Run config (TOML).
        #[arg(long, default_value = DEFAULT_CONFIG)]
        config: PathBuf,
        /// Resume from the run directory's checkpoint.
        #[arg(long)]
        resume: bool,
        #[command(flatten)]
        overrides: Overrides,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Single-node test mode: router in-process (or --connect) + actor processes over zenoh.
    Local {
        #[command(flatten)]
        common: Common,
        /// Actor processes.
        #[arg(long, default_value_t = 2)]
        actors: u32,
        /// Use the router at this endpoint (e.g. a `broker --store …`, so a robot started
        /// after training still gets the final policy) instead of one in-process.
        #[arg(long)]
        connect: Vec<String>,
    },
    /// Distributed learner: publish the spec and policies, consume remote trajectories.
    Serve {
        #[command(flatten)]
        common: Common,
        /// Host the router in-process, listening on this endpoint (default
        /// tcp/127.0.0.1:7447 unless --connect is given).
        #[arg(long, conflicts_with = "connect")]
        listen: Vec<String>,
        /// Connect to this router instead (repeatable).
        #[arg(long)]
        connect: Vec<String>,
        /// Default environments per actor announced in the run spec.
        #[arg(long)]
        envs_per_actor: Option<usize>,
        /// Default threads per actor announced in the run spec.
        #[arg(long)]
        actor_threads: Option<usize>,
    },
    /// An actor process (same as the `actor` binary).
    #[command(hide = true)]
    Actor {
        /// Router endpoint(s).
        #[arg(long, required_unless_present = "zenoh_config")]
        connect: Vec<String>,
        /// zenoh JSON5 client config file.
        #[arg(long)]
        zenoh_config: Option<PathBuf>,
        #[command(flatten)]
        tls: broker::cli::TlsArgs,
        /// Run id.
        #[arg(long)]
        run: String,
        /// Actor id.
        #[arg(long)]
        id: u32,
        /// Environments.
        #[arg(long)]
        envs: Option<usize>,
        /// Threads.
        #[arg(long)]
        threads: Option<usize>,
        /// Stop when this process is no longer the parent.
        #[arg(long)]
        parent_pid: Option<u32>,
    },
    /// Interpolate two policy files of one training lineage: (1 − alpha)·A + alpha·B,
    /// normalizers folded into the first layer (`learner::blend`).
    Blend {
        /// Policy A (alpha = 0).
        a: PathBuf,
        /// Policy B (alpha = 1).
        b: PathBuf,
        /// Interpolation weight of B, in [0, 1].
        #[arg(long)]
        alpha: f64,
        /// Output policy file (written atomically).
        #[arg(long)]
        out: PathBuf,
    },
    /// The uniform weight average of policy files of one run (stochastic weight
    /// averaging, e.g. of its `snapshots/`; `learner::blend::average`; what
    /// `average_snapshots` exports at the end of training).
    Average {
        /// Policy files (at least two).
        #[arg(required = true, num_args = 2..)]
        files: Vec<PathBuf>,
        /// Output policy file (written atomically).
        #[arg(long)]
        out: PathBuf,
    },
    /// Show a run config as it resolves (`extends` followed): every key, its value and,
    /// where it differs, the code default.
    Config {
        /// The run config (TOML) to resolve and print.
        #[arg(long)]
        print: PathBuf,
    },
    /// Write the secured router's zenoh config: the base TLS router config with the access
    /// control for the learner, every actor of the cluster file, its robots and the operator.
    Acl {
        /// Cluster file (actors from `[[actors]]`, robots from `[deploy]`).
        #[arg(long)]
        cluster: PathBuf,
        /// Base router config (TLS listener, transport), without access control.
        #[arg(long, default_value = "configs/zenoh/router-tls.json5")]
        base: PathBuf,
        /// Output file (written atomically); default: standard output.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Export a policy file as ONNX: normalization, MLP, action mapping; the metadata JSON in
    /// metadata_props (docs/policy_file.md).
    Export {
        /// The policy file to export.
        #[arg(long)]
        onnx: PathBuf,
        /// Output file (written atomically).
        #[arg(long)]
        out: PathBuf,
    },
    /// Write `trained_for` (command box, h/g_c ranges, randomization) from the run config
    /// that trained the policy into its file; tensors and their sha256 are unchanged.
    Annotate {
        /// The run config the policy was trained with.
        #[arg(long)]
        config: PathBuf,
        /// The policy file.
        policy: PathBuf,
        /// Output file (written atomically); default: the policy file itself.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Print the public key (hex) of a policy-signing key file.
    Pubkey {
        /// Key file (64 hex digits).
        #[arg(long)]
        key: PathBuf,
    },
}

/// The run config `train`, `local` and `serve` use without `--config` (and without a cluster
/// file naming one): the README's walking recipe.
const DEFAULT_CONFIG: &str = "configs/train/forward_cpu.toml";

/// The command-line overrides of a run config (`train`, `local`, `serve`).
#[derive(clap::Args)]
struct Overrides {
    /// Override the iteration count.
    #[arg(long)]
    iterations: Option<u64>,
    /// Override the wall-clock limit (minutes).
    #[arg(long)]
    minutes: Option<f64>,
    /// Override the batch width (environments per iteration).
    #[arg(long)]
    envs: Option<usize>,
    /// Override the output directory.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override the run seed (environments and PPO).
    #[arg(long)]
    seed: Option<u64>,
}

impl Overrides {
    /// Set what was given on `cfg` (the seed for the environments and for PPO).
    fn apply(&self, cfg: &mut TrainConfig) {
        if let Some(i) = self.iterations {
            cfg.max_iterations = i;
        }
        if let Some(m) = self.minutes {
            cfg.max_minutes = m;
        }
        if let Some(n) = self.envs {
            cfg.num_envs = n;
        }
        if let Some(o) = &self.out {
            cfg.out_dir = Some(o.clone());
        }
        if let Some(s) = self.seed {
            cfg.seed = s;
            cfg.ppo.seed = s;
        }
    }
}

/// Options shared by `local` and `serve`.
#[derive(clap::Args)]
struct Common {
    /// Run config (TOML) [default: the cluster file's learner.train_config, else
    /// configs/train/forward_cpu.toml]
    #[arg(long)]
    config: Option<PathBuf>,
    /// Cluster file (configs/cluster/cluster.toml): run id, lag, credits, lease, signing key,
    /// TLS, checkpoint dir; flags below override it.
    #[arg(long)]
    cluster: Option<PathBuf>,
    /// zenoh JSON5 config file for this process's session (client with --connect, else the
    /// in-process router), e.g. configs/zenoh/client-tls.json5; `learner local` passes it on
    /// to its actors.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// TLS CA certificate; with --tls-dir, connect over mTLS as `<dir>/learner.{pem,key}`
    /// (actors started by `local`: `<dir>/actor-<id>.{pem,key}`).
    #[arg(long, requires = "tls_dir")]
    tls_ca: Option<PathBuf>,
    /// Directory of the role certificates (`<role>.pem`, `<role>.key`).
    #[arg(long, requires = "tls_ca")]
    tls_dir: Option<PathBuf>,
    /// Resume from the run directory's checkpoint (policy versions stay monotonic).
    #[arg(long)]
    resume: bool,
    /// Run id (key namespace; default: the cluster file's, else the config's name).
    #[arg(long)]
    run: Option<String>,
    #[command(flatten)]
    overrides: Overrides,
    /// Drop chunks older than this many policy versions.
    #[arg(long)]
    max_policy_lag: Option<u64>,
    /// Chunks each actor may have outstanding (overlap schedule).
    #[arg(long)]
    credit_window: Option<u64>,
    /// `overlap` (default): actors keep collecting while the learner updates; `sync`:
    /// actors collect only after the learner published the version they collect with,
    /// one batch per version (no stale chunks).
    #[arg(long)]
    schedule: Option<learner::cluster::Schedule>,
    /// zenoh link lease (ms).
    #[arg(long)]
    lease_ms: Option<u64>,
    /// Sign policies with this Ed25519 key file (64 hex digits).
    #[arg(long)]
    sign_key: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

impl Common {
    fn options(&self) -> Result<ServeOptions> {
        let cluster = match &self.cluster {
            Some(p) => Some(
                learner::cluster_config::ClusterConfig::from_file(&actor::resolve_path(p))
                    .with_context(|| format!("loading {}", p.display()))?,
            ),
            None => None,
        };
        let config = match (&self.config, &cluster) {
            (Some(c), _) => c.clone(),
            (None, Some(c)) => c.learner.train_config.clone(),
            (None, None) => PathBuf::from(DEFAULT_CONFIG),
        };
        let path = actor::resolve_path(&config);
        let mut cfg =
            TrainConfig::from_file(&path).with_context(|| format!("loading {}", path.display()))?;
        // The cluster file's checkpoint dir, unless --out overrides it.
        if let Some(c) = &cluster {
            cfg.out_dir = Some(c.checkpoint.dir.clone());
            cfg.save_interval = c.checkpoint.interval;
        }
        self.overrides.apply(&mut cfg);
        cfg.validate()?;
        let mut o = ServeOptions::new(cfg);
        if let Some(c) = &cluster {
            c.apply(&mut o);
        }
        if let Some(r) = &self.run {
            o.run_id = r.clone();
        }
        if let Some(v) = self.max_policy_lag {
            o.max_policy_lag = v;
        }
        if let Some(v) = self.credit_window {
            o.credit_window = v;
        }
        if let Some(v) = self.lease_ms {
            o.lease_ms = v;
        }
        if let Some(k) = &self.sign_key {
            o.signing_key = Some(k.clone());
        }
        if let Some(f) = &self.zenoh_config {
            o.zenoh_config = Some(f.clone());
        }
        if let (Some(ca), Some(dir)) = (&self.tls_ca, &self.tls_dir) {
            o.tls_layout = Some(broker::TlsLayout {
                ca: ca.clone(),
                dir: dir.clone(),
            });
        }
        if let Some(t) = &o.tls_layout {
            o.tls = Some(t.files("learner"));
        }
        o.resume = self.resume;
        o.progress = !self.quiet;
        o.stop = stop::stop_on_signals()?;
        Ok(o)
    }
}

/// `learner train`'s output line (a struct, so the keys keep this order; NaN → null).
#[derive(serde::Serialize)]
struct TrainLine {
    policy: String,
    iterations: u64,
    env_steps: u64,
    #[serde(rename = "final")]
    final_policy: bool,
    wall_s: f64,
    mean_return: f64,
    vx_error: f64,
}

/// The result line of `local` and `serve`; `stale_fraction` is the share of the chunks
/// that reached the learner and were dropped as older than `--max-policy-lag`.
fn report(o: &learner::cluster::ServeOutcome, schedule: learner::cluster::Schedule) {
    let last = o.history.last();
    let c = &o.status.counters;
    let stale = c.dropped_stale as f64 / c.received.max(1) as f64;
    let exported = deploy::policy::PolicyFile::load(&o.policy_path)
        .ok()
        .map(|p| p.meta.policy_version);
    println!(
        "{}",
        serde_json::json!({
            "policy": o.policy_path.display().to_string(),
            "iterations": o.status.iteration,
            "policy_version": o.status.policy_version,
            "final": o.complete,
            "wall_s": (o.wall_s * 10.0).round() / 10.0,
            "mean_return": last.map_or(f64::NAN, |m| m.mean_return),
            "exported_version": exported,
            "schedule": schedule.to_string(),
            "stale_fraction": (stale * 1e4).round() / 1e4,
            "counters": o.status.counters,
        })
    );
}

fn main() -> Result<()> {
    // PPO updates reuse MB-sized buffers: keep them mapped (learner::alloc).
    learner::alloc::keep_freed_memory();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().cmd {
        Cmd::Train {
            config,
            resume,
            overrides,
            quiet,
        } => {
            let path = actor::resolve_path(&config);
            let mut cfg = TrainConfig::from_file(&path)
                .with_context(|| format!("loading {}", path.display()))?;
            overrides.apply(&mut cfg);
            cfg.validate()?;
            let mut runner = Runner::new(cfg, resume)?;
            eprintln!(
                "training {} envs × {} steps on {} threads → {}",
                runner.cfg.num_envs,
                runner.cfg.num_steps_per_env,
                runner.cfg.threads,
                runner.out_dir().display()
            );
            let stop = stop::stop_on_signals()?;
            let outcome = runner.train_until(!quiet, &stop)?;
            let last = outcome.history.last();
            let line = TrainLine {
                policy: outcome.policy_path.display().to_string(),
                iterations: runner.ppo.iteration,
                env_steps: runner.ppo.env_steps,
                final_policy: outcome.complete,
                wall_s: (outcome.wall_s * 10.0).round() / 10.0,
                mean_return: last.map_or(f64::NAN, |m| m.mean_return),
                vx_error: last.map_or(f64::NAN, |m| m.vx_error),
            };
            println!("{}", serde_json::to_string(&line)?);
        }
        Cmd::Blend { a, b, alpha, out } => {
            let load = |p: &PathBuf| {
                deploy::policy::PolicyFile::load(p).with_context(|| format!("{}", p.display()))
            };
            let p = learner::blend::blend(&load(&a)?, &load(&b)?, alpha)?;
            p.write_atomic(&out)
                .with_context(|| format!("writing {}", out.display()))?;
            eprintln!(
                "wrote {}: (1 − {alpha})·{} + {alpha}·{}",
                out.display(),
                a.display(),
                b.display()
            );
        }
        Cmd::Average { files, out } => {
            let loaded = files
                .iter()
                .map(|p| {
                    deploy::policy::PolicyFile::load(p).with_context(|| format!("{}", p.display()))
                })
                .collect::<Result<Vec<_>>>()?;
            let p = learner::blend::average(&loaded.iter().collect::<Vec<_>>())?;
            p.write_atomic(&out)
                .with_context(|| format!("writing {}", out.display()))?;
            eprintln!("wrote {}: the mean of {} files", out.display(), files.len());
        }
        Cmd::Local {
            common,
            actors,
            connect,
        } => {
            let mut o = common.options()?;
            o.schedule = common.schedule.unwrap_or_default();
            if !connect.is_empty() {
                o.connect = connect;
                o.listen.clear();
            }
            eprintln!(
                "single-node mode: {} actor processes × {} envs, batch {} envs × {} steps, {} schedule → {}",
                actors,
                (o.cfg.num_envs / actors.max(1) as usize).max(1),
                o.cfg.num_envs,
                o.cfg.num_steps_per_env,
                o.schedule,
                o.cfg.out_dir().display()
            );
            let schedule = o.schedule;
            let outcome = learner::local::run_local(o, actors)?;
            report(&outcome, schedule);
        }
        Cmd::Serve {
            common,
            listen,
            connect,
            envs_per_actor,
            actor_threads,
        } => {
            let mut o = common.options()?;
            o.schedule = common.schedule.unwrap_or_default();
            if !connect.is_empty() {
                o.connect = connect;
                o.listen.clear();
            } else if !listen.is_empty() {
                o.listen = listen;
                o.connect.clear();
            }
            if let Some(n) = envs_per_actor {
                o.envs_per_actor = n;
            }
            if let Some(t) = actor_threads {
                o.threads_per_actor = t;
            }
            let schedule = o.schedule;
            let outcome = learner::cluster::serve(o)?;
            report(&outcome, schedule);
        }
        Cmd::Actor {
            connect,
            zenoh_config,
            tls,
            run,
            id,
            envs,
            threads,
            parent_pid,
        } => {
            let tls = tls.files();
            let args = actor::worker::WorkerArgs {
                connect,
                zenoh_config,
                run,
                id,
                envs,
                threads,
                seed: None,
                lease_ms: broker::session::DEFAULT_LEASE_MS,
                tls,
                trusted_keys: vec![],
                max_chunks: None,
            };
            let stats = actor::worker::run(&args, stop::actor_stop(parent_pid)?)?;
            eprintln!("{}", serde_json::to_string(&stats)?);
        }
        Cmd::Config { print } => {
            let path = actor::resolve_path(&print);
            let cfg = TrainConfig::from_file(&path)
                .with_context(|| format!("loading {}", path.display()))?;
            let mut text = String::new();
            for k in cfg.resolved_keys()? {
                let value = k.value.as_deref().unwrap_or("(unset)");
                match &k.default {
                    Some(d) if Some(d) == k.value.as_ref() => {
                        text += &format!("{} = {value}\n", k.key)
                    }
                    d => {
                        text += &format!(
                            "{} = {value}  # default: {}\n",
                            k.key,
                            d.as_deref().unwrap_or("(unset)")
                        )
                    }
                }
            }
            // A closed pipe (`| head`) is not an error.
            use std::io::Write as _;
            if let Err(e) = std::io::stdout().write_all(text.as_bytes()) {
                if e.kind() != std::io::ErrorKind::BrokenPipe {
                    return Err(e.into());
                }
            }
        }
        Cmd::Acl { cluster, base, out } => {
            let cluster_path = actor::resolve_path(&cluster);
            let c = learner::cluster_config::ClusterConfig::from_file(&cluster_path)
                .with_context(|| format!("loading {}", cluster.display()))?;
            let base_path = actor::resolve_path(&base);
            let base_text = std::fs::read_to_string(&base_path)
                .with_context(|| format!("reading {}", base.display()))?;
            let text = learner::cluster_config::router_acl_config(&c, &base_text, &cluster, &base)?;
            match out {
                Some(out) => {
                    deploy::policy::write_atomic_bytes(&out, text.as_bytes())
                        .with_context(|| format!("writing {}", out.display()))?;
                    eprintln!(
                        "wrote {}: access control for {} actors, robots {:?}",
                        out.display(),
                        c.actor_instances().len(),
                        c.deploy
                            .as_ref()
                            .map(|d| d.robots.clone())
                            .unwrap_or_default()
                    );
                }
                None => print!("{text}"),
            }
        }
        Cmd::Export { onnx, out } => {
            let p = deploy::policy::PolicyFile::load(&onnx)
                .with_context(|| format!("loading {}", onnx.display()))?;
            learner::onnx::export(&p, &out)?;
            eprintln!(
                "wrote {}: input {} [batch, {}], outputs {} and {} [batch, 12]",
                out.display(),
                learner::onnx::INPUT,
                p.obs_mean.len(),
                learner::onnx::OUTPUT_ACTION,
                learner::onnx::mapped_output(p.meta.action_space)
            );
        }
        Cmd::Annotate {
            config,
            policy,
            out,
        } => {
            let cfg = TrainConfig::from_file(&config)
                .with_context(|| format!("loading {}", config.display()))?;
            let mut p = deploy::policy::PolicyFile::load(&policy)
                .with_context(|| format!("loading {}", policy.display()))?;
            let layout = actor::config::policy_layout(&cfg.env);
            if layout.terms() != p.meta.observation.as_slice() {
                anyhow::bail!(
                    "{} trains another observation layout than {} has: not its run config",
                    config.display(),
                    policy.display()
                );
            }
            let expected = learner::train::policy_meta(&cfg.env, &layout);
            if expected.action_space != p.meta.action_space {
                anyhow::bail!(
                    "{} trains action space {:?}, {} is {:?}",
                    config.display(),
                    expected.action_space,
                    policy.display(),
                    p.meta.action_space
                );
            }
            p.meta.trained_for = expected.trained_for;
            let out = out.unwrap_or(policy);
            p.write_atomic(&out)
                .with_context(|| format!("writing {}", out.display()))?;
            println!(
                "{}",
                serde_json::json!({"wrote": out, "trained_for": p.meta.trained_for})
            );
        }
        Cmd::Pubkey { key } => {
            let s = broker::signing::PolicySigner::from_file(&key)?;
            println!("{}", broker::signing::to_hex(&s.public_key()));
        }
    }
    Ok(())
}

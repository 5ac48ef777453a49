//! The training loop, once for every way of collecting (rsl_rl `OnPolicyRunner.learn`):
//!
//! ```text
//! publish policy v0
//! until max_iterations, max_minutes or stop:
//!     batch  ← source.next_batch(policy v)      rollout (in-process) or inbox (zenoh)
//!     update ← values → GAE → PPO               the learning step, [`super::learn`]
//!     publish policy v+1; log the iteration
//!     every save_interval: checkpoint, policy_latest, snapshots
//!     when due: the deterministic evaluation ([`crate::selection`]) of the policy, or
//!         with average_snapshots of the average of the last save points
//! checkpoint; policy.safetensors (or the weight average); final evaluation;
//! with export_best policy.safetensors ← the best evaluated; source.finish
//! ```

use super::{artifacts, batch, Batch, RunnerError, TrainConfig};
use crate::metrics::{IterationMetrics, MetricsLog};
use crate::ppo::Ppo;
use crate::selection::Selector;
use crate::storage::RolloutStorage;
use deploy::policy::{PolicyFile, PolicyMeta};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How often a run whose progress bar is not drawn (no terminal, `--quiet`) logs its
/// one-line summary.
pub const SUMMARY_PERIOD: Duration = Duration::from_secs(10);

/// Where a run's rollouts come from and where its policies go.
pub trait RolloutSource {
    /// Make `ppo`'s current policy the one rollouts are collected with (called before the
    /// first batch and after every update).
    fn publish(&mut self, ppo: &Ppo) -> Result<(), RunnerError>;
    /// Fill `batch` with the next rollout of the published policy (or, for a lagged source,
    /// of recent ones); `Ok(false)` when `stop` was set before one was complete.
    fn next_batch(
        &mut self,
        ppo: &Ppo,
        stop: &AtomicBool,
        batch: &mut Batch,
    ) -> Result<bool, RunnerError>;
    /// After an iteration's update and publish: the source's own bookkeeping; returns a
    /// short note for the progress line.
    fn after_iteration(&mut self, ppo: &Ppo, m: &IterationMetrics) -> Result<String, RunnerError>;
    /// The checkpoint metadata's `mode`, if the source records one.
    fn mode(&self) -> Option<&'static str> {
        None
    }
    /// The run ended and `policy.safetensors` is written: `average` is what it holds when
    /// that is not `ppo`'s own policy (the weight average of the last save points, or the
    /// best evaluated snapshot with `[eval] export_best`);
    /// `complete` is false when `stop` ended it before its iteration or time budget (the
    /// file then says `"final": false`, and nothing may announce it as the final policy).
    fn finish(
        &mut self,
        ppo: &Ppo,
        average: Option<&PolicyFile>,
        complete: bool,
    ) -> Result<(), RunnerError>;
}

/// Outcome of a run.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
    /// Final policy file.
    pub policy_path: PathBuf,
    /// Metrics of every iteration.
    pub history: Vec<IterationMetrics>,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// The run reached its iteration or time budget (false: stopped by a signal).
    pub complete: bool,
}

/// Train `ppo` on `source` until `max_iterations`, `max_minutes` or `stop` (the iteration
/// in progress finishes; then the checkpoint is written as at the limits, so a stopped run
/// resumes from its last iteration, and `out/policy.safetensors` is the last policy marked
/// `"final": false`). Writes the metrics (CSV, MCAP, PNG), checkpoints and
/// `out/policy.safetensors`.
pub fn train(
    cfg: &TrainConfig,
    ppo: &mut Ppo,
    meta: &PolicyMeta,
    out: &Path,
    source: &mut dyn RolloutSource,
    progress: bool,
    stop: &AtomicBool,
) -> Result<TrainOutcome, RunnerError> {
    let started = Instant::now();
    // A resumed run continues its metrics.csv instead of starting it over.
    let mut log = MetricsLog::open(out, ppo.iteration)?;
    std::fs::write(
        out.join("config.toml"),
        toml::to_string(cfg).unwrap_or_default(),
    )?;
    let mut sel = Selector::open(cfg.eval.clone(), cfg.env.clone(), out, ppo.iteration)?;
    let bar = progress_bar(progress, cfg.max_iterations.saturating_sub(ppo.iteration));
    // Without a drawn bar (systemd, Slurm, CI, a pipe) a summary line every SUMMARY_PERIOD.
    let summary = !(progress && std::io::stderr().is_terminal());
    let mut last_summary: Option<Instant> = None;
    let first_iteration = ppo.iteration;
    let mut batch = Batch::default();
    let mut storage: Option<RolloutStorage> = None;
    source.publish(ppo)?;
    let mut complete = true;
    while ppo.iteration < cfg.max_iterations {
        if cfg.max_minutes > 0.0 && started.elapsed().as_secs_f64() > 60.0 * cfg.max_minutes {
            tracing::info!("time limit reached");
            break;
        }
        if stop.load(Ordering::Relaxed) {
            tracing::info!(iteration = ppo.iteration, "stopped by signal");
            complete = false;
            break;
        }
        // Rollout.
        let t0 = Instant::now();
        if !source.next_batch(ppo, stop, &mut batch)? {
            tracing::info!(iteration = ppo.iteration, "stopped by signal");
            complete = false;
            break;
        }
        let collect_s = t0.elapsed().as_secs_f64();
        // Update.
        let t1 = Instant::now();
        let stats = batch::learn(ppo, &mut storage, &batch)?;
        let update_s = t1.elapsed().as_secs_f64();
        let m = batch::iteration_metrics(ppo, &stats, &batch, cfg, started, collect_s, update_s);
        source.publish(ppo)?;
        // Log.
        let note = source.after_iteration(ppo, &m)?;
        bar.set_message(format!(
            "v{} ret {:.3}  |vx err| {:.3}  ep {:.1}s  falls {:.0}%  {:.0}+{:.0} samples/s{note}",
            m.policy_version,
            m.mean_return,
            m.vx_error,
            m.mean_episode_s,
            100.0 * m.fall_rate,
            m.collect_samples_per_s,
            m.update_samples_per_s
        ));
        if summary && last_summary.is_none_or(|t| t.elapsed() >= SUMMARY_PERIOD) {
            last_summary = Some(Instant::now());
            let elapsed = started.elapsed().as_secs_f64();
            let per_iteration = elapsed / (ppo.iteration - first_iteration).max(1) as f64;
            let mut eta_s = cfg.max_iterations.saturating_sub(ppo.iteration) as f64 * per_iteration;
            if cfg.max_minutes > 0.0 {
                eta_s = eta_s.min((60.0 * cfg.max_minutes - elapsed).max(0.0));
            }
            tracing::info!(
                iteration = ppo.iteration,
                of = cfg.max_iterations,
                env_steps = ppo.env_steps,
                mean_reward = format_args!("{:.5}", m.mean_reward),
                vx_error = format_args!("{:.3}", m.vx_error),
                samples_per_s = format_args!(
                    "{:.0}",
                    batch.samples() as f64 / (collect_s + update_s).max(1e-9)
                ),
                source = note.trim(),
                eta_s = format_args!("{eta_s:.0}"),
                "progress"
            );
        }
        tracing::debug!(?m, "iteration");
        log.push(m)?;
        bar.inc(1);
        // Save and select.
        if ppo.iteration.is_multiple_of(cfg.save_interval) {
            artifacts::save_checkpoint(ppo, cfg, meta, out, source.mode())?;
        }
        if sel.due(ppo.iteration) {
            let candidate = match artifacts::averaged_policy(cfg, out, ppo.iteration)? {
                Some(avg) => avg,
                None => ppo.export_policy(meta.clone())?,
            };
            sel.evaluate(&candidate, ppo.iteration, log.wall_s())?;
        }
    }
    bar.finish();
    artifacts::save_checkpoint(ppo, cfg, meta, out, source.mode())?;
    // Export.
    let mut last_meta = meta.clone();
    if !complete {
        last_meta.final_policy = Some(false);
    }
    let last = ppo.export_policy(last_meta)?;
    let mut avg = artifacts::write_final_policy(cfg, out, ppo.iteration, &last)?;
    // The final evaluation scores what the run exports without [eval] (an interrupted run
    // stops without it: the resumed run evaluates where it ends).
    if complete && sel.due_final(ppo.iteration) {
        sel.evaluate(avg.as_ref().unwrap_or(&last), ppo.iteration, log.wall_s())?;
    }
    if complete && cfg.eval.export_best {
        if let (Some(best), Some(row)) = (sel.best_policy()?, sel.best()) {
            last.write_atomic(out.join("policy_final.safetensors"))?;
            best.write_atomic(out.join("policy.safetensors"))?;
            tracing::info!(
                iteration = row.iteration,
                score = row.score,
                "policy.safetensors is the best evaluated snapshot"
            );
            avg = Some(best);
        }
    }
    source.finish(ppo, avg.as_ref(), complete)?;
    let policy_path = out.join("policy.safetensors");
    let png = log.finish()?;
    if complete {
        tracing::info!(policy = %policy_path.display(), plot = %png.display(), "training done");
    } else {
        tracing::warn!(
            policy = %policy_path.display(),
            iteration = ppo.iteration,
            of = cfg.max_iterations,
            "training interrupted: the policy says \"final\": false; --resume finishes the run"
        );
    }
    Ok(TrainOutcome {
        policy_path,
        history: log.history.clone(),
        wall_s: started.elapsed().as_secs_f64(),
        complete,
    })
}

fn progress_bar(show: bool, len: u64) -> indicatif::ProgressBar {
    let bar = if show {
        indicatif::ProgressBar::new(len)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} it  ETA {eta}  {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar
}

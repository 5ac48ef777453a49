//! Deterministic evaluation during training and best-snapshot selection (`[eval]` in a
//! training config).
//!
//! The training curve is the reward of the *exploring* policy; it does not say how the
//! deterministic policy — the one a file ships and a robot runs — walks. Issue 7's
//! minimal-observation run reached its best deterministic policy at 0.9 M env steps and
//! turned and fell later while its training reward still rose. With `interval > 0` the
//! learner runs [`crate::eval::evaluate`] on its current policy every `interval`
//! iterations (and on the final one), for every configured command on `seeds` robots
//! (training randomization off, fixed h and g_c), appends one JSON line to `eval.jsonl`,
//! redraws `eval_curve.png`, and keeps the policy with the lowest score as
//! `policy_best.safetensors` with its figures in `policy_best.json` (both written
//! atomically; a resumed run continues both).
//!
//! Score ([`score`]): the mean over commands and robots of the tracking error
//! |vx − vx*| + |vy − vy*| + |ωz − ωz*| (means over the measurement window, body frame); a
//! robot that falls counts 1 + |vx*| + |vy*| + |ωz*| — worse than standing still by 1.

use crate::eval::{self, EvalError, EvalResult, EvalSpec};
use actor::config::EnvConfig;
use deploy::policy::{write_atomic_bytes, PolicyFile};
use plotters::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;
use thiserror::Error;

/// Selection errors.
#[derive(Debug, Error)]
pub enum SelectionError {
    /// The evaluation.
    #[error(transparent)]
    Eval(#[from] EvalError),
    /// The `[eval]` section.
    #[error("invalid [eval] config: {0}")]
    Config(String),
    /// Files.
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
    /// `policy_best.json`.
    #[error("{0}: {1}")]
    Json(PathBuf, serde_json::Error),
    /// The plot.
    #[error("plot: {0}")]
    Plot(String),
    /// The policy file.
    #[error(transparent)]
    Policy(#[from] deploy::policy::PolicyError),
}

/// `[eval]`: what to evaluate during training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SelectionConfig {
    /// Evaluate every this many iterations (0 = never, the default).
    pub interval: u64,
    /// Commands (vx*, vy*, ωz*), body frame; every one is evaluated on `seeds` robots.
    pub commands: Vec<[f64; 3]>,
    /// Robots per command.
    pub seeds: usize,
    /// Base seed of the evaluation environments (the same robots at every evaluation).
    pub seed: u64,
    /// Episode duration (s).
    pub duration_s: f64,
    /// Start of the measurement window (s).
    pub measure_from_s: f64,
    /// Body height h (m).
    pub h: f64,
    /// Swing clearance g_c (m).
    pub g_c: f64,
    /// Export the best evaluated snapshot as the run's `policy.safetensors` (and
    /// `policy/final`) instead of the last policy; the last goes to
    /// `policy_final.safetensors`. Needs `interval > 0`. With `average_snapshots` the
    /// evaluated snapshots are the weight averages of the last save points, so the best
    /// average is exported.
    pub export_best: bool,
}

impl Default for SelectionConfig {
    fn default() -> Self {
        Self {
            interval: 0,
            commands: vec![[0.5, 0.0, 0.0]],
            seeds: 4,
            seed: 2000,
            duration_s: 20.0,
            measure_from_s: 5.0,
            h: 0.30,
            g_c: 0.07,
            export_best: false,
        }
    }
}

impl SelectionConfig {
    /// Check every value (only when evaluation is on).
    pub fn validate(&self) -> Result<(), SelectionError> {
        let bad = |m: String| Err(SelectionError::Config(m));
        if self.interval == 0 {
            if self.export_best {
                return bad("export_best needs interval > 0".into());
            }
            return Ok(());
        }
        if self.commands.is_empty() {
            return bad("commands must not be empty".into());
        }
        if let Some(c) = self
            .commands
            .iter()
            .find(|c| c.iter().any(|x| !x.is_finite() || x.abs() > 3.0))
        {
            return bad(format!("command {c:?}: need finite values within ±3"));
        }
        if self.seeds == 0 {
            return bad("seeds must be ≥ 1".into());
        }
        if !(self.measure_from_s.is_finite()
            && self.duration_s.is_finite()
            && self.measure_from_s >= 0.0
            && self.duration_s > self.measure_from_s)
        {
            return bad("need 0 ≤ measure_from_s < duration_s".into());
        }
        if !(self.h.is_finite() && self.h > 0.0 && self.g_c.is_finite() && self.g_c >= 0.0) {
            return bad("need h > 0 and g_c ≥ 0".into());
        }
        Ok(())
    }

    /// The `eval` run of one command (training randomization off, deterministic).
    pub fn spec(&self, command: [f64; 3]) -> EvalSpec {
        EvalSpec {
            command,
            h: Some(self.h),
            g_c: Some(self.g_c),
            seeds: self.seeds,
            seed: self.seed,
            duration_s: self.duration_s,
            measure_from_s: self.measure_from_s,
            ..EvalSpec::default()
        }
    }

    /// True when iteration `it` is an evaluation iteration.
    pub fn due(&self, it: u64) -> bool {
        self.interval > 0 && it.is_multiple_of(self.interval)
    }
}

/// One robot's outcome, as [`score`] reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// Fell.
    pub fell: bool,
    /// Window means: vx, vy (m/s), ωz (rad/s).
    pub v: [f64; 3],
}

/// The tracking error of robots under one command: mean of |v − v*|₁, a fall counting
/// 1 + |v*|₁. Empty input gives NaN.
pub fn score(command: [f64; 3], robots: &[Outcome]) -> f64 {
    let still: f64 = command.iter().map(|c| c.abs()).sum();
    let sum: f64 = robots
        .iter()
        .map(|o| {
            if o.fell || o.v.iter().any(|x| !x.is_finite()) {
                1.0 + still
            } else {
                (0..3).map(|k| (o.v[k] - command[k]).abs()).sum()
            }
        })
        .sum();
    sum / robots.len() as f64
}

/// Every robot's outcome in an `eval` result.
pub fn outcomes(r: &EvalResult) -> Vec<Outcome> {
    r.per_seed
        .iter()
        .map(|s| Outcome {
            fell: s.fell,
            v: [s.vx, s.vy, s.wz],
        })
        .collect()
}

/// One command's figures in an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandScore {
    /// The command.
    pub command: [f64; 3],
    /// Its [`score`].
    pub score: f64,
    /// Robots that fell.
    pub falls: usize,
    /// Means over the robots that did not fall (NaN → null if all fell).
    pub vx: Option<f64>,
    /// Mean vy.
    pub vy: Option<f64>,
    /// Mean ωz.
    pub wz: Option<f64>,
}

/// Evaluate `policy` on every command with `spec(command)` and score each ([`score`]) —
/// what `[eval]` does at an evaluation iteration, without the files.
pub fn score_commands(
    policy: &PolicyFile,
    env: &EnvConfig,
    commands: &[[f64; 3]],
    spec: impl Fn([f64; 3]) -> EvalSpec,
) -> Result<Vec<CommandScore>, SelectionError> {
    commands
        .iter()
        .map(|&command| {
            let (r, _) = eval::evaluate(policy, env, &spec(command))?;
            Ok(CommandScore {
                command,
                score: score(command, &outcomes(&r)),
                falls: r.falls,
                vx: finite(r.vx),
                vy: finite(r.vy),
                wz: finite(r.wz),
            })
        })
        .collect()
}

/// The snapshot score: the mean of the commands' scores (NaN for none).
pub fn mean_score(commands: &[CommandScore]) -> f64 {
    commands.iter().map(|c| c.score).sum::<f64>() / commands.len() as f64
}

/// One evaluation of a snapshot (a line of `eval.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SnapshotScore {
    /// Iteration.
    pub iteration: u64,
    /// Policy version.
    pub policy_version: u64,
    /// Env steps so far.
    pub env_steps: u64,
    /// Wall-clock seconds of the training process so far.
    pub wall_s: f64,
    /// Mean of the commands' scores (lower is better).
    pub score: f64,
    /// Robots that fell, over all commands.
    pub falls: usize,
    /// Robots evaluated.
    pub robots: usize,
    /// Per command.
    pub commands: Vec<CommandScore>,
    /// Seconds the evaluation took.
    pub eval_s: f64,
}

/// One line of `eval.jsonl`.
fn json_line(r: &SnapshotScore, path: &Path) -> Result<Vec<u8>, SelectionError> {
    let mut line = serde_json::to_vec(r).map_err(|e| SelectionError::Json(path.into(), e))?;
    line.push(b'\n');
    Ok(line)
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// The evaluator of one run: history, best snapshot, files.
pub struct Selector {
    cfg: SelectionConfig,
    env: EnvConfig,
    dir: PathBuf,
    history: Vec<SnapshotScore>,
    best: Option<SnapshotScore>,
}

impl Selector {
    /// Evaluation history file.
    pub const HISTORY: &'static str = "eval.jsonl";
    /// Best policy.
    pub const BEST_POLICY: &'static str = "policy_best.safetensors";
    /// Its figures.
    pub const BEST_JSON: &'static str = "policy_best.json";
    /// The plot.
    pub const PLOT: &'static str = "eval_curve.png";

    /// Open the run directory `dir` at iteration `iteration` (0 for a fresh run). A
    /// resumed run keeps the history up to `iteration` (later lines came from a run that
    /// was not checkpointed, as with the metrics) and its best snapshot; a fresh run starts
    /// both over. A line that does not parse (a torn write) is skipped with a warning.
    pub fn open(
        cfg: SelectionConfig,
        env: EnvConfig,
        dir: &Path,
        iteration: u64,
    ) -> Result<Self, SelectionError> {
        cfg.validate()?;
        let mut s = Self {
            cfg,
            env,
            dir: dir.to_path_buf(),
            history: Vec::new(),
            best: None,
        };
        if s.cfg.interval == 0 {
            return Ok(s);
        }
        let hist = dir.join(Self::HISTORY);
        if iteration == 0 {
            for f in [
                Self::HISTORY,
                Self::BEST_POLICY,
                Self::BEST_JSON,
                Self::PLOT,
            ] {
                match std::fs::remove_file(dir.join(f)) {
                    Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e.into()),
                    _ => {}
                }
            }
            return Ok(s);
        }
        if hist.exists() {
            let f = std::io::BufReader::new(std::fs::File::open(&hist)?);
            for (k, line) in f.lines().enumerate() {
                let line = line?;
                match serde_json::from_str::<SnapshotScore>(&line) {
                    Ok(r) if r.iteration <= iteration => s.history.push(r),
                    Ok(_) => {}
                    Err(e) => {
                        tracing::warn!(line = k + 1, error = %e, "eval.jsonl: skipped a line")
                    }
                }
            }
            // Rewrite without the dropped lines.
            let mut bytes = Vec::new();
            for r in &s.history {
                bytes.extend(json_line(r, &hist)?);
            }
            write_atomic_bytes(&hist, &bytes)?;
        }
        let best = dir.join(Self::BEST_JSON);
        if best.exists() && dir.join(Self::BEST_POLICY).exists() {
            let b: SnapshotScore = serde_json::from_slice(&std::fs::read(&best)?)
                .map_err(|e| SelectionError::Json(best.clone(), e))?;
            if b.iteration <= iteration {
                s.best = Some(b);
            }
        }
        Ok(s)
    }

    /// The config.
    pub fn config(&self) -> &SelectionConfig {
        &self.cfg
    }

    /// Evaluations so far (this run and the resumed part).
    pub fn history(&self) -> &[SnapshotScore] {
        &self.history
    }

    /// The best snapshot so far.
    pub fn best(&self) -> Option<&SnapshotScore> {
        self.best.as_ref()
    }

    /// The best snapshot's policy file, when there is one.
    pub fn best_policy(&self) -> Result<Option<PolicyFile>, SelectionError> {
        if self.best.is_none() {
            return Ok(None);
        }
        Ok(Some(PolicyFile::load(self.dir.join(Self::BEST_POLICY))?))
    }

    fn evaluated(&self, it: u64) -> bool {
        self.history.last().is_some_and(|r| r.iteration == it)
    }

    /// True when iteration `it` should be evaluated and has not been.
    pub fn due(&self, it: u64) -> bool {
        self.cfg.due(it) && !self.evaluated(it)
    }

    /// True when the final policy at iteration `it` still needs its evaluation.
    pub fn due_final(&self, it: u64) -> bool {
        self.cfg.interval > 0 && !self.evaluated(it)
    }

    /// Evaluate `policy` (its version and env steps from its metadata) at `iteration`
    /// and `wall_s`, append it to the history, keep it if it is the best, redraw the plot.
    pub fn evaluate(
        &mut self,
        policy: &PolicyFile,
        iteration: u64,
        wall_s: f64,
    ) -> Result<SnapshotScore, SelectionError> {
        let t0 = Instant::now();
        let commands = score_commands(policy, &self.env, &self.cfg.commands, |c| self.cfg.spec(c))?;
        let row = SnapshotScore {
            iteration,
            policy_version: policy.meta.policy_version,
            env_steps: policy.meta.trained_env_steps,
            wall_s,
            score: mean_score(&commands),
            falls: commands.iter().map(|c| c.falls).sum(),
            robots: commands.len() * self.cfg.seeds,
            commands,
            eval_s: t0.elapsed().as_secs_f64(),
        };
        let hist = self.dir.join(Self::HISTORY);
        let line = json_line(&row, &hist)?;
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&hist)?;
        f.write_all(&line)?;
        f.flush()?;
        let better = self.best.as_ref().is_none_or(|b| row.score < b.score);
        if better {
            policy.write_atomic(self.dir.join(Self::BEST_POLICY))?;
            let json = self.dir.join(Self::BEST_JSON);
            let bytes = serde_json::to_vec_pretty(&row)
                .map_err(|e| SelectionError::Json(json.clone(), e))?;
            write_atomic_bytes(&json, &bytes)?;
            self.best = Some(row.clone());
        }
        self.history.push(row.clone());
        plot(&self.history, &self.dir.join(Self::PLOT))?;
        tracing::info!(
            iteration,
            version = row.policy_version,
            score = row.score,
            falls = row.falls,
            robots = row.robots,
            best = better,
            eval_s = row.eval_s,
            "evaluated the deterministic policy"
        );
        Ok(row)
    }
}

/// Score and fall fraction against env steps, the best snapshot marked.
pub fn plot(h: &[SnapshotScore], path: &Path) -> Result<(), SelectionError> {
    let err = |e: String| SelectionError::Plot(e);
    let root = BitMapBackend::new(path, (1200, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let areas = root.split_evenly((2, 1));
    let x = |r: &SnapshotScore| r.env_steps as f64 / 1e6;
    let xmax = h.iter().map(x).fold(1e-6, f64::max) * 1.02;
    let best = h
        .iter()
        .filter(|r| r.score.is_finite())
        .min_by(|a, b| a.score.total_cmp(&b.score));
    type Series = fn(&SnapshotScore) -> f64;
    let series: [(&str, Series); 2] = [
        (
            "deterministic score: tracking error, a fall = 1 + |v*| (lower is better)",
            |r| r.score,
        ),
        ("fraction of evaluation robots that fell", |r| {
            r.falls as f64 / r.robots.max(1) as f64
        }),
    ];
    for (area, (name, f)) in areas.iter().zip(series.iter()) {
        let hi = h
            .iter()
            .map(f)
            .filter(|v| v.is_finite())
            .fold(0.0f64, f64::max)
            .max(1e-3)
            * 1.1;
        let mut chart = crate::metrics::steps_chart(area, name, xmax, 0.0..hi).map_err(err)?;
        let pts: Vec<(f64, f64)> = h
            .iter()
            .filter(|r| f(r).is_finite())
            .map(|r| (x(r), f(r)))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), &BLUE))
            .map_err(|e| err(e.to_string()))?;
        chart
            .draw_series(pts.iter().map(|p| Circle::new(*p, 3, BLUE.filled())))
            .map_err(|e| err(e.to_string()))?;
        if let Some(b) = best {
            chart
                .draw_series(std::iter::once(Circle::new(
                    (x(b), f(b)),
                    7,
                    RED.stroke_width(2),
                )))
                .map_err(|e| err(e.to_string()))?;
        }
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

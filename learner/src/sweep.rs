//! The seed sweep (`sweep` binary): one training run per seed with the README's command,
//! the evaluation of each policy, the table of all of them and a PNG of vx per seed. This
//! module holds what does not start processes: reading the learner's and `eval`'s result
//! lines, the pass/fail rule of result 1, the Markdown table and the plot.

use plotters::prelude::*;
use serde::Serialize;
use serde_json::Value;
use std::path::Path;
use thiserror::Error;

/// Result 1's bar: vx ≥ 0.47 m/s at vx* 0.5 and no fall in any evaluation seed.
pub const VX_MIN: f64 = 0.47;

/// A result line could not be read.
#[derive(Debug, Error)]
pub enum SweepError {
    /// No line of the output is the expected JSON object.
    #[error("no {what} result line in the output")]
    NoLine {
        /// Which program's.
        what: &'static str,
    },
    /// A key is missing or of the wrong type.
    #[error("{what} result line: key {key} missing or not a number")]
    Key {
        /// Which program's.
        what: &'static str,
        /// The key.
        key: &'static str,
    },
    /// The plot.
    #[error("plot: {0}")]
    Plot(String),
}

/// The last line of `text` that is a JSON object with every key of `keys`.
fn last_object(text: &str, keys: &[&str]) -> Option<Value> {
    text.lines().rev().find_map(|l| {
        let v: Value = serde_json::from_str(l.trim()).ok()?;
        keys.iter().all(|k| v.get(k).is_some()).then_some(v)
    })
}

fn num(v: &Value, what: &'static str, key: &'static str) -> Result<f64, SweepError> {
    v.get(key)
        .and_then(Value::as_f64)
        .ok_or(SweepError::Key { what, key })
}

/// What `learner local` reported at its end.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainSummary {
    /// Iterations trained.
    pub iterations: u64,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// Reached its budget (`"final": true`).
    pub complete: bool,
    /// Trajectory chunks the learner received from its actors (0 if not reported).
    pub chunks_received: u64,
    /// Of those, dropped as older than `--max-policy-lag`.
    pub chunks_dropped_stale: u64,
    /// Policy version of the exported `policy.safetensors` (the best evaluated snapshot
    /// with `[eval] export_best`; None when not reported).
    pub exported_version: Option<u64>,
}

impl TrainSummary {
    /// Fraction of the received chunks dropped as stale (0 with none received).
    pub fn stale_fraction(&self) -> f64 {
        self.chunks_dropped_stale as f64 / self.chunks_received.max(1) as f64
    }
}

/// Read `learner local`'s result line (`{"policy": …, "iterations": …, "final": …, "wall_s": …}`).
pub fn parse_train(text: &str) -> Result<TrainSummary, SweepError> {
    let what = "learner";
    let v = last_object(text, &["policy", "iterations", "wall_s"])
        .ok_or(SweepError::NoLine { what })?;
    Ok(TrainSummary {
        iterations: num(&v, what, "iterations")? as u64,
        wall_s: num(&v, what, "wall_s")?,
        complete: v["final"].as_bool().unwrap_or(true),
        chunks_received: v["counters"]["received"].as_u64().unwrap_or(0),
        chunks_dropped_stale: v["counters"]["dropped_stale"].as_u64().unwrap_or(0),
        exported_version: v["exported_version"].as_u64(),
    })
}

/// What `eval` reported for one command.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalSummary {
    /// Commanded vx (m/s).
    pub vx_star: f64,
    /// Mean vx over the seeds that did not fall (NaN if all fell).
    pub vx: f64,
    /// Its std over seeds.
    pub vx_std: f64,
    /// Seeds that fell.
    pub falls: u64,
    /// Seeds run.
    pub seeds: u64,
}

/// Read `eval`'s JSON line (an `EvalResult`; the last one if several). `vx` may be `null`
/// (every seed fell): NaN.
pub fn parse_eval(text: &str) -> Result<EvalSummary, SweepError> {
    let what = "eval";
    let v = last_object(text, &["spec", "vx", "falls"]).ok_or(SweepError::NoLine { what })?;
    let f = |k: &'static str| v.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
    Ok(EvalSummary {
        vx_star: v["spec"]["command"][0].as_f64().ok_or(SweepError::Key {
            what,
            key: "spec.command",
        })?,
        vx: f("vx"),
        vx_std: f("vx_std"),
        falls: num(&v, what, "falls")? as u64,
        seeds: v["spec"]["seeds"].as_u64().ok_or(SweepError::Key {
            what,
            key: "spec.seeds",
        })?,
    })
}

/// One seed of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeedResult {
    /// Training seed.
    pub seed: u64,
    /// The training run.
    pub train: TrainSummary,
    /// Its policy's evaluation.
    pub eval: EvalSummary,
}

impl SeedResult {
    /// Meets result 1: vx ≥ [`VX_MIN`] and no fall.
    pub fn walks(&self) -> bool {
        self.eval.falls == 0 && self.eval.vx >= VX_MIN
    }
}

/// The Markdown table of a sweep, with a last line counting the seeds that walk.
pub fn table(results: &[SeedResult]) -> String {
    let mut s = String::from(
        "| seed | iterations | exported version | train wall (min) | chunks dropped stale | vx (m/s) | vx std | falls | walks |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in results {
        s += &format!(
            "| {} | {}{} | {} | {:.1} | {} of {} ({:.0} %) | {:.3} | {:.3} | {}/{} | {} |\n",
            r.seed,
            r.train.iterations,
            if r.train.complete { "" } else { " (stopped)" },
            r.train
                .exported_version
                .map_or("–".to_string(), |v| v.to_string()),
            r.train.wall_s / 60.0,
            r.train.chunks_dropped_stale,
            r.train.chunks_received,
            100.0 * r.train.stale_fraction(),
            r.eval.vx,
            r.eval.vx_std,
            r.eval.falls,
            r.eval.seeds,
            if r.walks() { "yes" } else { "no" }
        );
    }
    let n = results.iter().filter(|r| r.walks()).count();
    s += &format!(
        "\n{n} of {} seeds walk (vx ≥ {VX_MIN} m/s, no fall).\n",
        results.len()
    );
    s
}

/// A bar per seed (vx, with its std as an error bar), the [`VX_MIN`] line, to `path` (PNG).
pub fn plot(results: &[SeedResult], vx_star: f64, path: &Path) -> Result<(), SweepError> {
    let err = |e: String| SweepError::Plot(e);
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let n = results.len().max(1) as f64;
    let ymax = results
        .iter()
        .map(|r| r.eval.vx + r.eval.vx_std)
        .filter(|v| v.is_finite())
        .fold(vx_star * 1.2, f64::max);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("vx per training seed at vx* {vx_star} (line: {VX_MIN} m/s)"),
            ("sans-serif", 22),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5..n - 0.5, 0.0..ymax)
        .map_err(|e| err(e.to_string()))?;
    let labels: Vec<String> = results.iter().map(|r| r.seed.to_string()).collect();
    chart
        .configure_mesh()
        .x_desc("seed")
        .y_desc("vx (m/s)")
        .x_labels(results.len().max(1))
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                labels.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .draw()
        .map_err(|e| err(e.to_string()))?;
    chart
        .draw_series(results.iter().enumerate().map(|(i, r)| {
            let x = i as f64;
            let vx = if r.eval.vx.is_finite() {
                r.eval.vx
            } else {
                0.0
            };
            let color = if r.walks() {
                GREEN.mix(0.7)
            } else {
                RED.mix(0.7)
            };
            Rectangle::new([(x - 0.35, 0.0), (x + 0.35, vx)], color.filled())
        }))
        .map_err(|e| err(e.to_string()))?;
    chart
        .draw_series(
            results
                .iter()
                .enumerate()
                .filter(|(_, r)| r.eval.vx.is_finite())
                .map(|(i, r)| {
                    let x = i as f64;
                    PathElement::new(
                        vec![
                            (x, r.eval.vx - r.eval.vx_std),
                            (x, r.eval.vx + r.eval.vx_std),
                        ],
                        BLACK.stroke_width(2),
                    )
                }),
        )
        .map_err(|e| err(e.to_string()))?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(-0.5, VX_MIN), (n - 0.5, VX_MIN)],
            BLUE.stroke_width(2),
        )))
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

//! Training metrics: one row per iteration, written as CSV and as a JSON channel
//! (`/metrics`, jsonschema) in an MCAP file that opens in Foxglove, plus PNG training
//! curves at the end (plotters).

use mcap::records::MessageHeader;
use mcap::{WriteOptions, Writer};
use plotters::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Metrics errors.
#[derive(Debug, Error)]
pub enum MetricsError {
    /// File I/O.
    #[error("metrics I/O: {0}")]
    Io(#[from] std::io::Error),
    /// MCAP writer.
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    /// Plotting.
    #[error("plot: {0}")]
    Plot(String),
}

/// One iteration's metrics.
#[derive(Debug, Clone, Default, Serialize)]
pub struct IterationMetrics {
    /// Iteration (1-based).
    pub iteration: u64,
    /// Policy version after the update.
    pub policy_version: u64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Wall-clock seconds since the start.
    pub wall_s: f64,
    /// Mean return of the episodes finished in this iteration (NaN if none).
    pub mean_return: f64,
    /// Mean episode length (s) of those episodes.
    pub mean_episode_s: f64,
    /// Fraction of those episodes that ended by a fall.
    pub fall_rate: f64,
    /// Episodes finished.
    pub episodes: u64,
    /// Mean reward per step.
    pub mean_reward: f64,
    /// Mean |vx* − vx| (m/s) of the finished episodes.
    pub vx_error: f64,
    /// Mean per-step value of each reward term over the iteration's samples.
    pub terms: BTreeMap<String, f64>,
    /// Mean minibatch KL.
    pub kl: f64,
    /// Learning rate after the update.
    pub learning_rate: f64,
    /// Entropy.
    pub entropy: f64,
    /// Mean action std.
    pub action_std: f64,
    /// Value loss.
    pub value_loss: f64,
    /// Surrogate loss.
    pub surrogate_loss: f64,
    /// Mean pairwise cosine of the first epoch's minibatch policy gradients
    /// ([`crate::ppo::UpdateStats::grad_cosine`]; NaN during the value warm-up).
    pub grad_cosine: f64,
    /// Collection throughput (samples/s).
    pub collect_samples_per_s: f64,
    /// Update throughput (samples/s).
    pub update_samples_per_s: f64,
    /// Collection time (s).
    pub collect_s: f64,
    /// Update time (s).
    pub update_s: f64,
}

/// A fixed CSV column: its name (the [`IterationMetrics`] field's) and how the field is
/// written (as f64) and read back.
struct Column {
    name: &'static str,
    get: fn(&IterationMetrics) -> f64,
    set: fn(&mut IterationMetrics, f64),
}

/// A field type of a CSV column: f64, or a count stored as u64.
trait ColumnValue {
    fn to_f64(self) -> f64;
    fn from_f64(x: f64) -> Self;
}

impl ColumnValue for f64 {
    fn to_f64(self) -> f64 {
        self
    }
    fn from_f64(x: f64) -> Self {
        x
    }
}

impl ColumnValue for u64 {
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn from_f64(x: f64) -> Self {
        x as u64
    }
}

/// One [`Column`] per named field, in this order.
macro_rules! columns {
    ($($field:ident),* $(,)?) => {
        [$(Column {
            name: stringify!($field),
            get: |m| m.$field.to_f64(),
            set: |m, x| m.$field = ColumnValue::from_f64(x),
        }),*]
    };
}

/// The fixed columns of `metrics.csv`, in file order (the reward terms follow).
const COLUMNS: [Column; 21] = columns! {
    iteration, policy_version, env_steps, wall_s, mean_return, mean_episode_s, fall_rate,
    episodes, mean_reward, vx_error, kl, learning_rate, entropy, action_std, value_loss,
    surrogate_loss, grad_cosine, collect_samples_per_s, update_samples_per_s, collect_s,
    update_s,
};

/// Writes the CSV and MCAP logs and keeps the history for the plots.
pub struct MetricsLog {
    dir: PathBuf,
    csv: BufWriter<File>,
    mcap: Option<Writer<BufWriter<File>>>,
    channel: u16,
    seq: u32,
    /// Reward-term columns of the CSV header, once written.
    term_names: Option<Vec<String>>,
    /// Added to every row's `wall_s` (the wall time of the run being resumed).
    wall_offset_s: f64,
    /// All rows so far.
    pub history: Vec<IterationMetrics>,
}

impl MetricsLog {
    /// The logs of a run whose learner is at `iteration`: fresh ones at 0, else
    /// [`MetricsLog::resume`].
    pub fn open(dir: &Path, iteration: u64) -> Result<Self, MetricsError> {
        if iteration == 0 {
            Self::create(dir)
        } else {
            Self::resume(dir, iteration)
        }
    }

    /// Continue the logs of a resumed run: the rows of `dir/metrics.csv` up to and
    /// including `iteration` (the checkpoint's; rows after it are redone by the resumed
    /// run) are kept and written again to fresh CSV and MCAP files, and the new rows'
    /// `wall_s` continues from the last kept one. Nothing is lost: the old CSV is read
    /// completely and kept as `metrics.csv.prev` until its rows are written again; one
    /// that cannot be read is kept as `metrics.csv.unreadable` and a new log is started.
    pub fn resume(dir: &Path, iteration: u64) -> Result<Self, MetricsError> {
        let csv = dir.join("metrics.csv");
        let (old, keep) = match read_csv(&csv) {
            Ok(rows) => (Some(rows), dir.join("metrics.csv.prev")),
            Err(MetricsError::Io(e)) if e.kind() == std::io::ErrorKind::NotFound => {
                tracing::warn!(path = %csv.display(), "no metrics.csv to continue: starting a new one");
                return Self::create(dir);
            }
            Err(e) => {
                let keep = dir.join("metrics.csv.unreadable");
                tracing::warn!(error = %e, kept = %keep.display(), "metrics.csv unreadable: starting a new one");
                (None, keep)
            }
        };
        std::fs::rename(&csv, &keep)?;
        let mut log = Self::create(dir)?;
        if let Some(old) = old {
            for m in old.into_iter().filter(|m| m.iteration <= iteration) {
                log.push(m)?;
            }
            std::fs::remove_file(&keep)?;
        }
        log.wall_offset_s = log.wall_s();
        Ok(log)
    }

    /// Create `dir/metrics.csv` and `dir/metrics.mcap` fresh.
    pub fn create(dir: &Path) -> Result<Self, MetricsError> {
        std::fs::create_dir_all(dir)?;
        let csv = BufWriter::new(File::create(dir.join("metrics.csv"))?);
        let mut w = Writer::with_options(
            BufWriter::new(File::create(dir.join("metrics.mcap"))?),
            WriteOptions::new().profile("cpgrl"),
        )?;
        let schema = serde_json::json!({
            "type": "object",
            "title": "cpgrl.TrainingMetrics",
            "properties": {
                "iteration": {"type": "integer"},
                "mean_return": {"type": "number"},
                "kl": {"type": "number"},
                "learning_rate": {"type": "number"},
                "grad_cosine": {"type": ["number", "null"]},
                "terms": {"type": "object"}
            }
        });
        let sid = w.add_schema(
            "cpgrl.TrainingMetrics",
            "jsonschema",
            schema.to_string().as_bytes(),
        )?;
        let channel = w.add_channel(sid, "/metrics", "json", &BTreeMap::new())?;
        Ok(Self {
            dir: dir.to_path_buf(),
            csv,
            mcap: Some(w),
            channel,
            seq: 0,
            term_names: None,
            wall_offset_s: 0.0,
            history: Vec::new(),
        })
    }

    /// Wall-clock seconds of the last row (a resumed run's continue the old ones); 0
    /// before the first.
    pub fn wall_s(&self) -> f64 {
        self.history.last().map_or(0.0, |m| m.wall_s)
    }

    /// Append one row.
    pub fn push(&mut self, mut m: IterationMetrics) -> Result<(), MetricsError> {
        m.wall_s += self.wall_offset_s;
        let fixed = COLUMNS.map(|c| (c.name, (c.get)(&m)));
        let names = match &self.term_names {
            Some(names) => names,
            None => {
                let names: Vec<String> = m.terms.keys().cloned().collect();
                let mut h: Vec<String> = fixed.iter().map(|(k, _)| k.to_string()).collect();
                h.extend(names.iter().map(|k| format!("term_{k}")));
                writeln!(self.csv, "{}", h.join(","))?;
                self.term_names.insert(names)
            }
        };
        // The header's term columns stay fixed (a resumed run with another reward keeps
        // the old columns: a missing term is NaN, a new one is only in the MCAP).
        let mut row: Vec<String> = fixed.iter().map(|(_, v)| format!("{v}")).collect();
        row.extend(
            names
                .iter()
                .map(|k| format!("{}", m.terms.get(k).copied().unwrap_or(f64::NAN))),
        );
        writeln!(self.csv, "{}", row.join(","))?;
        self.csv.flush()?;
        if let Some(w) = self.mcap.as_mut() {
            let t = (m.wall_s * 1e9) as u64;
            let json = serde_json::to_vec(&m).unwrap_or_default();
            w.write_to_known_channel(
                &MessageHeader {
                    channel_id: self.channel,
                    sequence: self.seq,
                    log_time: t,
                    publish_time: t,
                },
                &json,
            )?;
            // Close the chunk: a live run's file (or a killed one's, whose summary is
            // never written) reads up to the last row, not just its header.
            w.flush()?;
            self.seq += 1;
        }
        self.history.push(m);
        Ok(())
    }

    /// Finish the MCAP file and draw the training curves (`training_curve.png`).
    pub fn finish(&mut self) -> Result<PathBuf, MetricsError> {
        if let Some(mut w) = self.mcap.take() {
            w.finish()?;
        }
        let png = self.dir.join("training_curve.png");
        plot_training_curve(&self.history, &png)?;
        Ok(png)
    }
}

impl Drop for MetricsLog {
    fn drop(&mut self) {
        if let Some(mut w) = self.mcap.take() {
            let _ = w.finish();
        }
    }
}

/// Read back a `metrics.csv` written by [`MetricsLog`] (for re-plotting the training
/// curve); unknown columns are kept as reward terms when they start with `term_`.
pub fn read_csv(path: &Path) -> Result<Vec<IterationMetrics>, MetricsError> {
    let text = std::fs::read_to_string(path)?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let bad = |m: String| MetricsError::Io(std::io::Error::new(std::io::ErrorKind::InvalidData, m));
    let mut out = Vec::new();
    for (k, line) in lines.enumerate() {
        let vals: Vec<&str> = line.split(',').collect();
        if vals.len() != header.len() {
            return Err(bad(format!(
                "{}: row {} has {} columns, header {}",
                path.display(),
                k + 2,
                vals.len(),
                header.len()
            )));
        }
        let mut m = IterationMetrics::default();
        for (h, v) in header.iter().zip(&vals) {
            let x: f64 = v.parse().map_err(|_| {
                bad(format!(
                    "{}: row {}: `{v}` is not a number",
                    path.display(),
                    k + 2
                ))
            })?;
            if let Some(c) = COLUMNS.iter().find(|c| c.name == *h) {
                (c.set)(&mut m, x);
            } else if let Some(t) = h.strip_prefix("term_") {
                m.terms.insert(t.to_string(), x);
            }
        }
        out.push(m);
    }
    Ok(out)
}

fn finite_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite()) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// The chart of one panel of a training plot: `caption` on top, env steps (millions) on
/// x over [0, `xmax`], `y` on y, the mesh drawn. Shared by the training curve and the
/// evaluation curve ([`crate::selection::plot`]).
pub(crate) fn steps_chart<'a, 'b>(
    area: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    caption: &str,
    xmax: f64,
    y: std::ops::Range<f64>,
) -> Result<
    ChartContext<
        'a,
        BitMapBackend<'b>,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    String,
> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 22))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..xmax, y)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("env steps (millions)")
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

/// Draw mean return, vx tracking error and episode length against env steps.
pub fn plot_training_curve(h: &[IterationMetrics], path: &Path) -> Result<(), MetricsError> {
    let err = |e: String| MetricsError::Plot(e);
    let root = BitMapBackend::new(path, (1200, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let areas = root.split_evenly((3, 1));
    let xmax = h
        .last()
        .map(|m| m.env_steps as f64 / 1e6)
        .unwrap_or(1.0)
        .max(1e-6);
    type Series = fn(&IterationMetrics) -> f64;
    let series: [(&str, Series); 3] = [
        ("mean return", |m| m.mean_return),
        ("|vx* - vx| (m/s)", |m| m.vx_error),
        ("episode length (s)", |m| m.mean_episode_s),
    ];
    for (area, (name, f)) in areas.iter().zip(series.iter()) {
        let (lo, hi) = finite_range(h.iter().map(f));
        let mut chart = steps_chart(area, name, xmax, lo..hi).map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                h.iter()
                    .filter(|m| f(m).is_finite())
                    .map(|m| (m.env_steps as f64 / 1e6, f(m))),
                &BLUE,
            ))
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

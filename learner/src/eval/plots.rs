//! The paper-style figures: CPG states (Fig. 4), foot trajectories (Fig. 5), load sweep (Fig. 6).

use super::{EvalError, Frame, Recording};
use deploy::NUM_LEGS;
use plotters::prelude::*;
use std::path::Path;

fn perr<E: std::fmt::Display>(e: E) -> EvalError {
    EvalError::Plot(e.to_string())
}

/// The legend box every plot here uses.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), EvalError> {
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(perr)
}

const LEG_NAMES: [&str; NUM_LEGS] = ["FR", "FL", "RR", "RL"];
const LEG_COLORS: [RGBColor; NUM_LEGS] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
];

/// Fig. 4: CPG amplitude r and phase θ of each leg over `[t0, t0 + 1 s]`.
pub fn plot_cpg(rec: &Recording, t0: f64, path: &Path) -> Result<(), EvalError> {
    let frames: Vec<&Frame> = rec
        .frames
        .iter()
        .filter(|f| f.t >= t0 && f.t <= t0 + 1.0)
        .collect();
    if frames.is_empty() {
        return Err(EvalError::Plot(format!("no frames in [{t0}, {t0} + 1 s]")));
    }
    let root = BitMapBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let areas = root.split_evenly((2, 1));
    let t_end = frames.last().map_or(t0 + 1.0, |f| f.t);
    type Get = fn(&Frame, usize) -> f64;
    let series: [(&str, Get, (f64, f64)); 2] = [
        ("CPG amplitude r", |f, l| f.r[l], (0.9, 2.1)),
        (
            "CPG phase θ (rad)",
            |f, l| f.theta[l],
            (0.0, std::f64::consts::TAU),
        ),
    ];
    for (area, (name, get, (lo, hi))) in areas.iter().zip(series) {
        let mut chart = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 22))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(t0..t_end, lo..hi)
            .map_err(perr)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .draw()
            .map_err(perr)?;
        for l in 0..NUM_LEGS {
            chart
                .draw_series(LineSeries::new(
                    frames.iter().map(|f| (f.t, get(f, l))),
                    LEG_COLORS[l].stroke_width(2),
                ))
                .map_err(perr)?
                .label(LEG_NAMES[l])
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], LEG_COLORS[l].stroke_width(2))
                });
        }
        draw_legend(&mut chart)?;
    }
    root.present().map_err(perr)?;
    Ok(())
}

/// Fig. 5: foot trajectories in the leg (hip) frame, x–z plane, measured (solid) and the
/// CPG's desired trajectory (dotted), over `[t0, t0 + span]`.
pub fn plot_foot_xz(rec: &Recording, t0: f64, span: f64, path: &Path) -> Result<(), EvalError> {
    let frames: Vec<&Frame> = rec
        .frames
        .iter()
        .filter(|f| f.t >= t0 && f.t <= t0 + span)
        .collect();
    if frames.is_empty() {
        return Err(EvalError::Plot(format!(
            "no frames in [{t0}, {t0} + {span} s]"
        )));
    }
    let root = BitMapBackend::new(path, (1000, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let areas = root.split_evenly((2, 2));
    for (l, area) in areas.iter().enumerate() {
        let pts = |des: bool| -> Vec<(f64, f64)> {
            frames
                .iter()
                .map(|f| {
                    let p = if des { f.foot_des[l] } else { f.foot_hip[l] };
                    (p[0], p[2])
                })
                .collect()
        };
        let (meas, des) = (pts(false), pts(true));
        let xs = meas.iter().chain(&des).map(|p| p.0);
        let zs = meas.iter().chain(&des).map(|p| p.1);
        let (xlo, xhi) = xs.fold((-0.1f64, 0.1f64), |(a, b), x| (a.min(x), b.max(x)));
        let (zlo, zhi) = zs.fold((-0.35f64, -0.15f64), |(a, b), z| (a.min(z), b.max(z)));
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("{} foot, hip frame", LEG_NAMES[l]),
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(xlo - 0.01..xhi + 0.01, zlo - 0.01..zhi + 0.01)
            .map_err(perr)?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("z (m)")
            .draw()
            .map_err(perr)?;
        chart
            .draw_series(LineSeries::new(meas, LEG_COLORS[l].stroke_width(2)))
            .map_err(perr)?
            .label("measured")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], LEG_COLORS[l].stroke_width(2))
            });
        chart
            .draw_series(
                des.iter()
                    .map(|&(x, z)| Circle::new((x, z), 1, BLACK.filled())),
            )
            .map_err(perr)?
            .label("CPG desired (dotted)")
            .legend(|(x, y)| Circle::new((x + 10, y), 2, BLACK.filled()));
        draw_legend(&mut chart)?;
    }
    root.present().map_err(perr)?;
    Ok(())
}

/// One named load sweep: (load kg, vx, falls) per point.
pub type LoadSeries = (String, Vec<(f64, f64, usize)>);

/// Fig. 6: mean forward velocity against added load, one series per named sweep; a fallen
/// point (every seed fell) is drawn at 0 with a cross.
pub fn plot_load_sweep(
    series: &[LoadSeries],
    command_vx: f64,
    path: &Path,
) -> Result<(), EvalError> {
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let max_load = series
        .iter()
        .flat_map(|(_, v)| v.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    let mut chart = ChartBuilder::on(&root)
        .caption("Mean forward velocity vs added load", ("sans-serif", 22))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..max_load, -0.1..(command_vx * 1.5).max(0.2))
        .map_err(perr)?;
    chart
        .configure_mesh()
        .x_desc("added load (kg)")
        .y_desc("vx (m/s)")
        .draw()
        .map_err(perr)?;
    chart
        .draw_series(LineSeries::new(
            [(0.0, command_vx), (max_load, command_vx)],
            BLACK.stroke_width(1),
        ))
        .map_err(perr)?
        .label("command");
    for (k, (name, pts)) in series.iter().enumerate() {
        let color = LEG_COLORS[k % LEG_COLORS.len()];
        let v: Vec<(f64, f64)> = pts
            .iter()
            .map(|&(l, vx, _)| (l, if vx.is_finite() { vx } else { 0.0 }))
            .collect();
        chart
            .draw_series(LineSeries::new(v.clone(), color.stroke_width(2)))
            .map_err(perr)?
            .label(name.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        chart
            .draw_series(pts.iter().zip(&v).map(|(&(_, vx, _), &(l, y))| {
                if vx.is_finite() {
                    EmptyElement::at((l, y)) + Circle::new((0, 0), 3, color.filled())
                } else {
                    EmptyElement::at((l, y)) + Circle::new((0, 0), 5, color.stroke_width(2))
                }
            }))
            .map_err(perr)?;
    }
    draw_legend(&mut chart)?;
    root.present().map_err(perr)?;
    Ok(())
}

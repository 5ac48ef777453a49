//! The one-line-per-result human summary table.

use super::EvalResult;

/// A one-line human summary row (the table's columns).
pub fn table_header() -> String {
    format!(
        "{:>6} {:>6} {:>6} {:>5} | {:>6} {:>6} {:>6} {:>5} {:>5} {:>6} {:>6} {:>6} {:>5} {:>8} | {}",
        "vx*",
        "vy*",
        "wz*",
        "load",
        "vx",
        "vy",
        "wz",
        "falls",
        "DF",
        "T (s)",
        "h (m)",
        "g (m)",
        "CoT",
        "r/step",
        "φ FR, FL, RR, RL (rad)"
    )
}

/// The row of a result.
pub fn table_row(r: &EvalResult) -> String {
    let c = r.spec.command;
    format!(
        "{:>6.2} {:>6.2} {:>6.2} {:>5.1} | {:>6.3} {:>6.3} {:>6.3} {:>2}/{:<2} {:>5.2} {:>6.3} {:>6.3} {:>6.3} {:>5.2} {:>8.5} | {}",
        c[0],
        c[1],
        c[2],
        r.spec.load_kg,
        r.vx,
        r.vy,
        r.wz,
        r.falls,
        r.spec.seeds,
        r.duty_factor,
        r.period,
        r.body_height,
        r.clearance,
        r.cost_of_transport,
        r.reward.per_step,
        r.phi.map_or_else(
            || "-".to_string(),
            |p| format!("{:+.2} {:+.2} {:+.2} {:+.2}", p[0], p[1], p[2], p[3])
        ) + &r.trim.map_or_else(String::new, |b| format!(
            " | trim {:+.3} {:+.3} {:+.3}",
            b[0], b[1], b[2]
        ))
    )
}

//! Benchmark of the 1 kHz controller tick (4 oscillators + foot mapping + IK + PD).
//! Prints one JSON line; figures are medians over repetitions. The in-process baseline is
//! an explicit-Euler oscillator step (what public reimplementations use), so the cost of
//! the exact integrator is quoted as a ratio.

use deploy::controller::{Controller, ControllerConfig};
use deploy::cpg::CpgSetpoints;
use deploy::state::RobotState;
use std::hint::black_box;
use std::time::Instant;

/// The one output line (a struct, so the keys keep this order).
#[derive(serde::Serialize)]
struct BenchLine {
    bench: &'static str,
    tick_ns: f64,
    budget_ns: f64,
    ratio_vs_budget: f64,
    cpg_exact_step_ns: f64,
    cpg_euler_step_ns: f64,
    ratio_exact_vs_euler: f64,
    iters: usize,
    reps: usize,
}

/// `x` rounded to `digits` decimals (what the line reports).
fn round_to(x: f64, digits: i32) -> f64 {
    let s = 10f64.powi(digits);
    (x * s).round() / s
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn time_ns<F: FnMut()>(iters: usize, reps: usize, mut f: F) -> f64 {
    let mut out = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t = Instant::now();
        for _ in 0..iters {
            f();
        }
        out.push(t.elapsed().as_nanos() as f64 / iters as f64);
    }
    median(out)
}

fn euler_step(
    r: &mut [f64; 4],
    rd: &mut [f64; 4],
    th: &mut [f64; 4],
    sp: &CpgSetpoints,
    a: f64,
    dt: f64,
) {
    for i in 0..4 {
        let rdd = a * (a / 4.0 * (sp.mu[i] - r[i]) - rd[i]);
        rd[i] += rdd * dt;
        r[i] += rd[i] * dt;
        th[i] =
            (th[i] + std::f64::consts::TAU * sp.omega_hz[i] * dt).rem_euclid(std::f64::consts::TAU);
    }
}

fn main() {
    let iters = 200_000;
    let reps = 9;
    let mut c = Controller::new(ControllerConfig::default());
    c.apply_action(&[
        0.3, 0.1, -0.2, 0.5, 0.4, 0.6, 0.2, -0.1, 0.0, 0.1, -0.3, 0.2,
    ]);
    let state = RobotState::default();
    let tick_ns = time_ns(iters, reps, || {
        let q = *c.tick(black_box(1e-3));
        black_box(q);
        black_box(c.torques(black_box(&state)));
    });

    let sp = CpgSetpoints {
        mu: [1.5; 4],
        omega_hz: [2.0; 4],
        psi_hz: [0.0; 4],
    };
    let mut cpg = deploy::cpg::Cpg::new(150.0);
    cpg.set_setpoints(sp);
    let exact_ns = time_ns(iters, reps, || {
        cpg.step(black_box(1e-3));
        black_box(&cpg.state);
    });
    let (mut r, mut rd, mut th) = ([1.0; 4], [0.0; 4], [0.0; 4]);
    let euler_ns = time_ns(iters, reps, || {
        euler_step(
            &mut r,
            &mut rd,
            &mut th,
            black_box(&sp),
            150.0,
            black_box(1e-3),
        );
        black_box((&r, &th));
    });
    let budget_ns = 2000.0;
    let line = BenchLine {
        bench: "controller_tick",
        tick_ns: round_to(tick_ns, 1),
        budget_ns,
        ratio_vs_budget: round_to(tick_ns / budget_ns, 4),
        cpg_exact_step_ns: round_to(exact_ns, 1),
        cpg_euler_step_ns: round_to(euler_ns, 1),
        ratio_exact_vs_euler: round_to(exact_ns / euler_ns, 3),
        iters,
        reps,
    };
    println!(
        "{}",
        serde_json::to_string(&line).expect("numbers and strings serialize")
    );
}

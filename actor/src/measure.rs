//! Cost and faithfulness measurements of a [`SimConfig`], shared by `bench-sim`,
//! `sim-measure` and the tests: joint PD standing, analytic standing height from forward
//! kinematics, free-swing energy drift, foot slip, joint anchor drift, step timing.

use std::sync::Arc;
use std::time::Instant;

use deploy::model::{
    LegGeometry, NOMINAL_JOINT_POS, NUM_JOINTS, NUM_LEGS, SIDE_SIGN, TORQUE_LIMIT,
};

use crate::robot::RobotModel;
use crate::sim::{BasePose, Sim, SimConfig};

/// PD gains of the standing test (CPG-RL course sample values).
pub const STAND_KP: f64 = 100.0;
/// Derivative gain of the standing test.
pub const STAND_KD: f64 = 2.0;

/// Joint PD torques, clamped to ±[`TORQUE_LIMIT`].
pub fn pd_torques(
    q: &[f64; NUM_JOINTS],
    qd: &[f64; NUM_JOINTS],
    target: &[f64; NUM_JOINTS],
    kp: f64,
    kd: f64,
) -> [f64; NUM_JOINTS] {
    std::array::from_fn(|i| {
        (kp * (target[i] - q[i]) - kd * qd[i]).clamp(-TORQUE_LIMIT, TORQUE_LIMIT)
    })
}

/// Foot centre in the hip frame (fact sheet §9).
pub fn foot_in_hip(geom: &LegGeometry, leg: usize, q: [f64; 3]) -> [f64; 3] {
    let (l1, l2, lh) = (geom.l_thigh, geom.l_calf, geom.l_hip);
    let s = SIDE_SIGN[leg];
    let a = l1 * q[1].cos() + l2 * (q[1] + q[2]).cos();
    let b = l1 * q[1].sin() + l2 * (q[1] + q[2]).sin();
    [
        -b,
        s * lh * q[0].cos() + a * q[0].sin(),
        s * lh * q[0].sin() - a * q[0].cos(),
    ]
}

/// Trunk height with all feet on flat ground at joint angles `q` (mean over legs of
/// −z_foot + foot radius; hip z = 0 in the trunk frame).
pub fn analytic_stand_height(geom: &LegGeometry, q: &[f64; NUM_JOINTS]) -> f64 {
    (0..NUM_LEGS)
        .map(|l| {
            -foot_in_hip(geom, l, [q[3 * l], q[3 * l + 1], q[3 * l + 2]])[2] + geom.foot_radius
        })
        .sum::<f64>()
        / NUM_LEGS as f64
}

/// Result of [`stand`].
#[derive(Debug, Clone, serde::Serialize)]
pub struct StandReport {
    /// Mean trunk height over the last 0.5 s (m).
    pub height: f64,
    /// Analytic height (m).
    pub analytic_height: f64,
    /// Final up-vector z component of the trunk.
    pub up_z: f64,
    /// All four feet in contact at the end.
    pub all_feet_contact: bool,
    /// Largest horizontal foot displacement between t = 0.5 s and the end (m).
    pub foot_slip: f64,
    /// Largest joint anchor error seen after t = 0.5 s (m).
    pub max_anchor_error: f64,
    /// Sum of vertical foot forces at the end / weight.
    pub support_ratio: f64,
    /// Final joint angles of robot 0.
    pub joint_pos: [f64; NUM_JOINTS],
}

/// Places every robot of `sim` at the nominal pose with its feet on the ground.
pub fn place_standing(sim: &mut Sim) {
    let h = analytic_stand_height(&LegGeometry::a1(), &NOMINAL_JOINT_POS);
    for r in 0..sim.num_robots() {
        sim.reset_robot(
            r,
            &BasePose::upright(h + 0.002),
            &NOMINAL_JOINT_POS,
            &[0.0; NUM_JOINTS],
        );
    }
}

/// One control step for every robot: joint PD towards the nominal pose, then a physics step.
pub fn pd_step(sim: &mut Sim) {
    for r in 0..sim.num_robots() {
        let (q, qd) = sim.joint_state(r);
        let tau = pd_torques(&q, &qd, &NOMINAL_JOINT_POS, STAND_KP, STAND_KD);
        sim.set_joint_torques(r, &tau);
    }
    sim.step();
}

/// Standing under PD for `seconds`, robot 0 reported.
pub fn stand(model: Arc<RobotModel>, config: SimConfig, seconds: f64) -> StandReport {
    let mut sim = Sim::new(model, config, 1);
    place_standing(&mut sim);
    let dt = sim.dt();
    let n = (seconds / dt).round() as usize;
    let n_settle = (0.5 / dt).round() as usize;
    let n_avg = (0.5 / dt).round() as usize;
    let mut feet0 = [[0.0; 3]; NUM_LEGS];
    let mut anchor: f64 = 0.0;
    let mut hsum = 0.0;
    let mut hcount = 0;
    for i in 0..n {
        pd_step(&mut sim);
        if i + 1 == n_settle {
            for (l, f) in feet0.iter_mut().enumerate() {
                *f = sim.foot_position(0, l);
            }
        }
        if i + 1 >= n_settle {
            anchor = anchor.max(sim.max_anchor_error(0));
        }
        if i + n_avg >= n {
            hsum += sim.robot_state(0).base_pos[2];
            hcount += 1;
        }
    }
    let st = sim.robot_state(0);
    let slip = (0..NUM_LEGS)
        .map(|l| {
            let p = sim.foot_position(0, l);
            ((p[0] - feet0[l][0]).powi(2) + (p[1] - feet0[l][1]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);
    let q = st.base_quat;
    // z component of the body z axis in the world: 1 − 2(x² + y²).
    let up_z = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]);
    let weight = sim.model.total_mass() * sim.config.gravity;
    StandReport {
        height: hsum / hcount.max(1) as f64,
        analytic_height: analytic_stand_height(&LegGeometry::a1(), &st.joint_pos),
        up_z,
        all_feet_contact: st.foot_contact.iter().all(|&c| c),
        foot_slip: slip,
        max_anchor_error: anchor,
        support_ratio: st.foot_force.iter().map(|f| f[2]).sum::<f64>() / weight,
        joint_pos: st.joint_pos,
    }
}

/// Result of [`swing_energy`].
#[derive(Debug, Clone, serde::Serialize)]
pub struct SwingReport {
    /// Initial mechanical energy minus the hanging-rest energy (J): the energy in play.
    pub swing_energy: f64,
    /// Largest |E(t) − E(0)| (J).
    pub max_abs_drift: f64,
    /// E(end) − E(0) (J).
    pub final_drift: f64,
    /// `max_abs_drift / swing_energy`.
    pub rel_drift: f64,
    /// Largest joint anchor error during the swing (m).
    pub max_anchor_error: f64,
}

/// Trunk fixed at 0.6 m, PD off, joint limits off, the FR leg released from
/// (0.3, 1.2, −1.0) and the other legs hanging straight: energy over `seconds`.
pub fn swing_energy(model: Arc<RobotModel>, mut config: SimConfig, seconds: f64) -> SwingReport {
    config.joint_limits = false;
    let mut sim = Sim::new(model, config, 1);
    sim.set_base_fixed(0, true);
    let base = BasePose::upright(0.6);
    sim.reset_robot(0, &base, &[0.0; NUM_JOINTS], &[0.0; NUM_JOINTS]);
    sim.step();
    sim.reset_robot(0, &base, &[0.0; NUM_JOINTS], &[0.0; NUM_JOINTS]);
    let e_rest = sim.mechanical_energy(0);
    let mut q = [0.0; NUM_JOINTS];
    q[0] = 0.3;
    q[1] = 1.2;
    q[2] = -1.0;
    sim.reset_robot(0, &base, &q, &[0.0; NUM_JOINTS]);
    let e0 = sim.mechanical_energy(0);
    let n = (seconds / sim.dt()).round() as usize;
    let mut max_drift: f64 = 0.0;
    let mut anchor: f64 = 0.0;
    let mut e = e0;
    for _ in 0..n {
        sim.step();
        e = sim.mechanical_energy(0);
        max_drift = max_drift.max((e - e0).abs());
        anchor = anchor.max(sim.max_anchor_error(0));
    }
    let swing = e0 - e_rest;
    SwingReport {
        swing_energy: swing,
        max_abs_drift: max_drift,
        final_drift: e - e0,
        rel_drift: max_drift / swing,
        max_anchor_error: anchor,
    }
}

/// CPU time of the calling thread (s), from `/proc/thread-self/schedstat` (ns resolution);
/// `None` where that file does not exist. Robust to other processes sharing the cores.
pub fn thread_cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

/// One timing repetition: wall-clock and thread-CPU µs per robot-step.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Timing {
    /// Wall-clock µs per robot-step.
    pub wall_us: f64,
    /// Thread CPU µs per robot-step (NaN if unavailable).
    pub cpu_us: f64,
}

/// Cost of standing robots under PD (PD + torque application + state readout + step),
/// µs per robot-step for each of `reps` repetitions, with `robots` robots in one world, or
/// in `robots` separate worlds if `separate_worlds`.
pub fn time_per_robot_step(
    model: Arc<RobotModel>,
    config: SimConfig,
    robots: usize,
    separate_worlds: bool,
    steps: usize,
    reps: usize,
) -> Vec<Timing> {
    let mut sims: Vec<Sim> = if separate_worlds {
        (0..robots)
            .map(|_| Sim::new(model.clone(), config.clone(), 1))
            .collect()
    } else {
        vec![Sim::new(model, config, robots)]
    };
    for s in &mut sims {
        place_standing(s);
        for _ in 0..500 {
            pd_step(s);
        }
    }
    (0..reps)
        .map(|_| {
            let c0 = thread_cpu_seconds();
            let t = Instant::now();
            for _ in 0..steps {
                for s in &mut sims {
                    pd_step(s);
                }
            }
            let wall = t.elapsed().as_secs_f64();
            let cpu = match (c0, thread_cpu_seconds()) {
                (Some(a), Some(b)) => b - a,
                _ => f64::NAN,
            };
            let per = 1e6 / (steps * robots) as f64;
            Timing {
                wall_us: wall * per,
                cpu_us: cpu * per,
            }
        })
        .collect()
}

/// Medians of the wall and CPU columns.
pub fn median_timing(v: &[Timing]) -> Timing {
    Timing {
        wall_us: median(&v.iter().map(|t| t.wall_us).collect::<Vec<_>>()),
        cpu_us: median(&v.iter().map(|t| t.cpu_us).collect::<Vec<_>>()),
    }
}

/// Median of a slice (NaN for an empty one).
pub fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        f64::NAN
    } else if v.len() % 2 == 1 {
        v[v.len() / 2]
    } else {
        0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
    }
}

/// Result of [`drop_impact`].
#[derive(Debug, Clone, serde::Serialize)]
pub struct DropReport {
    /// Largest joint anchor error during the drop and landing (m).
    pub max_anchor_error: f64,
    /// Lowest trunk height reached (m).
    pub min_height: f64,
    /// Trunk height after 1.5 s (m).
    pub final_height: f64,
}

/// A dynamic check: the robot at the nominal pose dropped from 0.25 m above standing height
/// with PD on; anchor error through the impact.
pub fn drop_impact(model: Arc<RobotModel>, config: SimConfig) -> DropReport {
    let mut sim = Sim::new(model, config, 1);
    let h = analytic_stand_height(&LegGeometry::a1(), &NOMINAL_JOINT_POS);
    sim.reset_robot(
        0,
        &BasePose::upright(h + 0.25),
        &NOMINAL_JOINT_POS,
        &[0.0; NUM_JOINTS],
    );
    let n = (1.5 / sim.dt()).round() as usize;
    let mut anchor: f64 = 0.0;
    let mut min_h = f64::INFINITY;
    for _ in 0..n {
        pd_step(&mut sim);
        anchor = anchor.max(sim.max_anchor_error(0));
        min_h = min_h.min(sim.robot_state(0).base_pos[2]);
    }
    DropReport {
        max_anchor_error: anchor,
        min_height: min_h,
        final_height: sim.robot_state(0).base_pos[2],
    }
}

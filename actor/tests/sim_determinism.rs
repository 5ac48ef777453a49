//! Determinism: identical runs are bit-identical; robot 0 with or without neighbours.

use actor::measure::{pd_step, place_standing};
use actor::robot::{JointModel, RobotModel};
use actor::sim::{RobotState, Sim};
use std::sync::Arc;

fn run(m: &Arc<RobotModel>, jm: JointModel, robots: usize, steps: usize) -> RobotState {
    let mut sim = Sim::new(m.clone(), crate::common::sim_config(jm), robots);
    place_standing(&mut sim);
    for i in 0..steps {
        if i == 300 {
            for r in 0..robots {
                sim.push(r, [0.5, 0.2 * r as f64, 0.0]);
            }
        }
        pd_step(&mut sim);
    }
    sim.robot_state(0)
}

fn max_diff(a: &RobotState, b: &RobotState) -> f64 {
    let mut d: f64 = 0.0;
    for i in 0..3 {
        d = d.max((a.base_pos[i] - b.base_pos[i]).abs());
    }
    for i in 0..12 {
        d = d.max((a.joint_pos[i] - b.joint_pos[i]).abs());
    }
    d
}

#[test]
fn identical_runs_are_bit_identical() {
    let m = crate::common::a1_model();
    for jm in [JointModel::Impulse, JointModel::Multibody] {
        let a = run(&m, jm, 2, 800);
        let b = run(&m, jm, 2, 800);
        assert_eq!(a, b, "{jm:?}");
    }
}

#[test]
fn neighbours_do_not_change_robot_0() {
    // rapier does not promise that a body's result is independent of the other bodies in
    // the world (constraint batching into SIMD lanes and solver order depend on the whole
    // set), so this measures the difference instead of asserting bit-identity.
    let m = crate::common::a1_model();
    for jm in [JointModel::Impulse, JointModel::Multibody] {
        let a = run(&m, jm, 1, 1000);
        let b = run(&m, jm, 8, 1000);
        let d = max_diff(&a, &b);
        tracing::info!("{jm:?}: max |Δ| robot 0, 1 vs 8 robots: {d:e}");
        eprintln!("{jm:?}: robot 0 alone vs with 7 neighbours, max |Δ| (m, rad) = {d:e}, bit-identical = {}", a == b);
        assert!(d < 1e-3, "{jm:?}: {d}");
    }
}

//! Randomization hooks: push, friction, masses read back from the world.

use actor::measure::{pd_step, place_standing};
use actor::sim::Sim;

#[test]
fn push_changes_trunk_velocity() {
    let m = crate::common::a1_model();
    for (jm, cfg) in crate::common::joint_model_configs() {
        let mut sim = Sim::new(m.clone(), cfg, 1);
        place_standing(&mut sim);
        for _ in 0..500 {
            pd_step(&mut sim);
        }
        let v0 = sim.robot_state(0).base_lin_vel;
        let dv = [0.6, -0.3, 0.0];
        sim.push(0, dv);
        pd_step(&mut sim);
        let v1 = sim.robot_state(0).base_lin_vel; // body frame ≈ world (upright, no yaw)
        for d in 0..2 {
            let got = v1[d] - v0[d];
            assert!(
                (got - dv[d]).abs() <= 0.1 * dv[d].abs(),
                "{jm:?} axis {d}: wanted {} got {got}",
                dv[d]
            );
        }
    }
}

#[test]
fn friction_and_mass_read_back() {
    let m = crate::common::a1_model();
    for (jm, cfg) in crate::common::joint_model_configs() {
        let mut sim = Sim::new(m.clone(), cfg, 2);
        sim.set_foot_friction(1, [0.3, 0.4, 0.5, 0.6]);
        sim.set_ground_friction(0.8);
        let f0 = sim.foot_friction(0);
        let f1 = sim.foot_friction(1);
        for l in 0..4 {
            assert!((f0[l] - 0.8).abs() < 1e-6);
            assert!((f1[l] - 0.8 * (0.3 + 0.1 * l as f64)).abs() < 1e-6);
        }
        let nominal: Vec<f64> = m.mass_props.iter().map(|p| p.mass() as f64).collect();
        sim.set_limb_mass_scale(1, 1.2);
        sim.set_trunk_added_mass(1, 2.5);
        sim.step(); // rapier applies mass changes at the next step
        let b0 = sim.body_masses(0);
        let b1 = sim.body_masses(1);
        for i in 0..b0.len() {
            assert!((b0[i] - nominal[i]).abs() < 1e-5, "robot 0 body {i}");
            let want = if i == m.root {
                nominal[i] + 2.5
            } else {
                nominal[i] * 1.2
            };
            assert!(
                (b1[i] - want).abs() < 1e-4,
                "{jm:?} body {i}: {} vs {want}",
                b1[i]
            );
        }
        let total: f64 = b1.iter().sum();
        assert!(
            (total - (6.001 + 2.5 + 1.2 * 4.0 * 1.935)).abs() < 1e-3,
            "{total}"
        );
    }
}

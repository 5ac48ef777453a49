//! The robot model under the deploy controller before any learning: standing on the CPG
//! with ω = 0, and the open-loop coupled trot walking forward.

use actor::robot::RobotModel;
use actor::sim::{BasePose, Sim, SimConfig};
use deploy::controller::{Controller, ControllerConfig};
use deploy::coupled::{CoupledCpg, CoupledParams, Gait};
use deploy::cpg::CpgSetpoints;
use deploy::state::RobotState;
use std::sync::Arc;

fn spawn(sim: &mut Sim, ctrl: &Controller) {
    let q = *ctrl.q_des();
    let kin = ctrl.kinematics();
    let lowest = (0..4)
        .map(|l| kin.fk_trunk(l, [q[3 * l], q[3 * l + 1], q[3 * l + 2]])[2])
        .fold(f64::INFINITY, f64::min);
    sim.reset_robot(
        0,
        &BasePose::upright(-lowest + 0.02 + 0.005),
        &q,
        &[0.0; 12],
    );
}

fn run(sim: &mut Sim, ctrl: &mut Controller, seconds: f64, mut each: impl FnMut(&Sim, u64)) {
    let dt = sim.dt();
    let n = (seconds / dt).round() as u64;
    let mut state = RobotState::default();
    for k in 0..n {
        let (q, qd) = sim.joint_state(0);
        state.joint_pos = q;
        state.joint_vel = qd;
        ctrl.tick(dt);
        let tau = ctrl.torques(&state);
        sim.set_joint_torques(0, &tau);
        sim.step();
        each(sim, k);
    }
}

#[test]
fn stands_on_the_cpg_at_the_analytic_height() {
    let model = Arc::new(RobotModel::a1().unwrap());
    for h in [0.25, 0.30] {
        let mut sim = Sim::new(model.clone(), SimConfig::default(), 1);
        sim.set_foot_friction(0, [0.8; 4]);
        let mut ctrl = Controller::new(ControllerConfig::default());
        ctrl.set_height(h);
        ctrl.cpg_mut().unwrap().set_setpoints(CpgSetpoints::STAND);
        ctrl.tick(1e-3);
        spawn(&mut sim, &ctrl);
        let analytic = h + 0.02; // feet straight below the hips, sphere radius 0.02
        let mut worst: f64 = 0.0;
        run(&mut sim, &mut ctrl, 10.0, |sim, k| {
            if k > 1000 {
                let s = sim.robot_state(0);
                worst = worst.max((s.base_pos[2] - analytic).abs());
                assert!(!s.trunk_contact);
            }
        });
        assert!(worst < 0.01, "h = {h}: trunk height off by {worst:.4} m");
        let s = sim.robot_state(0);
        assert!(s.foot_contact.iter().all(|c| *c), "all feet on the ground");
    }
}

#[test]
fn open_loop_trot_walks_forward() {
    let model = Arc::new(RobotModel::a1().unwrap());
    let mut sim = Sim::new(model, SimConfig::default(), 1);
    sim.set_foot_friction(0, [0.8; 4]);
    let net = CoupledCpg::new(
        CoupledParams::gait(Gait::Trot, 1.8, 5.0),
        Gait::Trot.phase_offsets(),
    );
    let mut ctrl = Controller::open_loop(ControllerConfig::default(), net);
    ctrl.set_height(0.28);
    ctrl.set_clearance(0.07);
    spawn(&mut sim, &ctrl);
    let mut fell = false;
    let (mut vx_sum, mut n) = (0.0, 0u64);
    run(&mut sim, &mut ctrl, 20.0, |sim, k| {
        let s = sim.robot_state(0);
        fell |= s.trunk_contact || s.thigh_contact.iter().any(|c| *c);
        // Forward speed in the body frame after a 2 s start-up.
        if k >= 2000 {
            vx_sum += s.base_lin_vel[0];
            n += 1;
        }
    });
    let s = sim.robot_state(0);
    let v = vx_sum / n as f64;
    eprintln!(
        "open-loop trot: mean body vx {v:.3} m/s, final pos {:?}, quat {:?}",
        s.base_pos, s.base_quat
    );
    assert!(!fell, "the trot must not fall");
    assert!(v >= 0.2, "open-loop trot too slow: {v:.3} m/s");
}

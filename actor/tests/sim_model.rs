//! The URDF loads and agrees with `deploy::model`; joints come out in SDK order.

use actor::measure::foot_in_hip;
use actor::robot::RobotModel;
use actor::sim::{BasePose, Sim};
use deploy::model::{
    joint_limits, LegGeometry, JOINT_NAMES, NOMINAL_JOINT_POS, NUM_JOINTS, TORQUE_LIMIT,
    VELOCITY_LIMIT,
};

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn urdf_matches_deploy_model() {
    let m = RobotModel::a1().expect("a1.urdf loads");
    let g = LegGeometry::a1();
    // 13 bodies after merging feet and imu, 12 revolute joints.
    assert_eq!(m.links.len(), 13);
    assert_eq!(m.joints.len(), 12);
    assert!(
        close(m.total_mass(), deploy::model::A1_MASS_KG, 1e-4),
        "mass {}",
        m.total_mass()
    );
    for (k, a) in m.actuated.iter().enumerate() {
        assert_eq!(a.name, format!("{}_joint", JOINT_NAMES[k]));
        let (lo, hi) = joint_limits(k);
        assert!(
            close(a.limits.0, lo, 1e-9) && close(a.limits.1, hi, 1e-9),
            "{}",
            a.name
        );
        assert_eq!(a.effort, TORQUE_LIMIT);
        assert_eq!(a.velocity, VELOCITY_LIMIT);
        let j = &m.joints[a.joint].joint;
        let t = j.local_frame1.translation;
        let leg = k / 3;
        match k % 3 {
            0 => {
                assert_eq!(a.parent, m.root);
                for d in 0..3 {
                    assert!(
                        close(t[d] as f64, g.hip_pos[leg][d], 1e-6),
                        "{} hip pos",
                        a.name
                    );
                }
            }
            1 => {
                let s = deploy::model::SIDE_SIGN[leg];
                assert!(close(t.y as f64, s * g.l_hip, 1e-6), "{} l_hip", a.name);
                assert!(close(t.x as f64, 0.0, 1e-7) && close(t.z as f64, 0.0, 1e-7));
            }
            _ => assert!(
                close(t.z as f64, -g.l_thigh, 1e-6),
                "{} thigh length",
                a.name
            ),
        }
    }
    for leg in 0..4 {
        let f = m.feet[leg];
        let c = &m.links[f.link].colliders[f.collider].collider;
        // Foot sphere at (0, 0, −l_calf) of the calf body.
        assert_eq!(f.link, m.actuated[3 * leg + 2].child);
        let p = c.position().translation;
        assert!(close(p.z as f64, -g.l_calf, 1e-6) && close(p.x as f64, 0.0, 1e-7));
        assert!(close(m.foot_radius[leg], g.foot_radius, 1e-7));
        assert!(m.thighs[leg].is_some() && m.calves[leg].is_some());
    }
}

#[test]
fn forward_kinematics_matches_fact_sheet() {
    let m = crate::common::a1_model();
    let g = LegGeometry::a1();
    for (jm, cfg) in crate::common::joint_model_configs() {
        let mut sim = Sim::new(m.clone(), cfg, 1);
        sim.reset_robot(
            0,
            &BasePose::upright(1.0),
            &NOMINAL_JOINT_POS,
            &[0.0; NUM_JOINTS],
        );
        let (q, _) = sim.joint_state(0);
        for k in 0..NUM_JOINTS {
            assert!(
                close(q[k], NOMINAL_JOINT_POS[k], 1e-5),
                "{jm:?} joint {k}: {}",
                q[k]
            );
        }
        for leg in 0..4 {
            let qq = [q[3 * leg], q[3 * leg + 1], q[3 * leg + 2]];
            let f = foot_in_hip(&g, leg, qq);
            let p = sim.foot_position(0, leg);
            for d in 0..3 {
                let want = g.hip_pos[leg][d] + f[d] + if d == 2 { 1.0 } else { 0.0 };
                assert!(
                    close(p[d], want, 1e-5),
                    "{jm:?} leg {leg} axis {d}: {} vs {want}",
                    p[d]
                );
            }
        }
    }
}

#[test]
fn joint_order_is_sdk_order() {
    let m = crate::common::a1_model();
    for (jm, cfg) in crate::common::joint_model_configs() {
        let mut sim = Sim::new(m.clone(), cfg, 1);
        let base = BasePose::upright(1.0);
        sim.reset_robot(0, &base, &NOMINAL_JOINT_POS, &[0.0; NUM_JOINTS]);
        let before: Vec<_> = (0..4).map(|l| sim.foot_position(0, l)).collect();
        let mut q = NOMINAL_JOINT_POS;
        q[1] += 0.3; // FR_thigh
        sim.reset_robot(0, &base, &q, &[0.0; NUM_JOINTS]);
        let after: Vec<_> = (0..4).map(|l| sim.foot_position(0, l)).collect();
        // Positive thigh angle moves the FR foot backward (−x); other feet stay.
        assert!(
            after[0][0] < before[0][0] - 0.03,
            "{jm:?}: {:?} {:?}",
            before[0],
            after[0]
        );
        for l in 1..4 {
            for d in 0..3 {
                assert!(close(after[l][d], before[l][d], 1e-6));
            }
        }
        // And the state reads the new angle at index 1.
        let (qs, _) = sim.joint_state(0);
        assert!(close(qs[1], q[1], 1e-5));
    }
}

//! Standing under joint PD holds the analytic height; an upside-down drop reports trunk
//! contact.

use actor::measure::{analytic_stand_height, stand};
use actor::sim::{BasePose, Sim};
use deploy::model::{LegGeometry, NOMINAL_JOINT_POS, NUM_JOINTS};

#[test]
fn stands_at_analytic_height() {
    let m = crate::common::a1_model();
    let nominal = analytic_stand_height(&LegGeometry::a1(), &NOMINAL_JOINT_POS);
    for (jm, cfg) in crate::common::joint_model_configs() {
        let r = stand(m.clone(), cfg, 5.0);
        assert!(r.all_feet_contact, "{jm:?}: {r:?}");
        // Against FK of the joint angles actually held, and against the PD targets.
        assert!((r.height - r.analytic_height).abs() < 0.01, "{jm:?}: {r:?}");
        assert!(
            (r.height - nominal).abs() < 0.01,
            "{jm:?}: {r:?} vs {nominal}"
        );
        assert!(r.up_z > 0.99, "{jm:?}: {r:?}");
        assert!((r.support_ratio - 1.0).abs() < 0.05, "{jm:?}: {r:?}");
        assert!(r.foot_slip < 0.005, "{jm:?}: {r:?}");
    }
}

#[test]
fn upside_down_drop_touches_trunk() {
    let m = crate::common::a1_model();
    for (jm, cfg) in crate::common::joint_model_configs() {
        let mut sim = Sim::new(m.clone(), cfg, 1);
        // Roll by π: quaternion (w, x, y, z) = (0, 1, 0, 0).
        let base = BasePose {
            pos: [0.0, 0.0, 0.5],
            quat: [0.0, 1.0, 0.0, 0.0],
        };
        sim.reset_robot(0, &base, &NOMINAL_JOINT_POS, &[0.0; NUM_JOINTS]);
        let mut touched = false;
        for _ in 0..1000 {
            sim.step();
            touched |= sim.robot_state(0).trunk_contact;
        }
        let s = sim.robot_state(0);
        assert!(touched && s.trunk_contact, "{jm:?}: {s:?}");
        assert!(!s.foot_contact.iter().any(|&c| c), "{jm:?}: feet up: {s:?}");
    }
}

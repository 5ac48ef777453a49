//! The safety state machine, one test per fault and per request rule.

use deploy::model::NOMINAL_JOINT_POS;
use deploy::safety::{Fault, Mode, NonFiniteIn, Reason, Request, Safety, SafetyConfig, TickInputs};

const Q: [f64; 12] = NOMINAL_JOINT_POS;
const ZERO: [f64; 12] = [0.0; 12];

fn ok_inputs(now: f64) -> TickInputs<'static> {
    TickInputs {
        now,
        state_age_s: Some(0.001),
        policy_age_s: Some(0.005),
        state_finite: true,
        roll_pitch: (0.0, 0.0),
        q: &Q,
        dq: &ZERO,
        q_des: &Q,
        kp: 100.0,
        kd: 2.0,
        clamped: false,
        external: None,
    }
}

/// A machine in Policy mode at t = 3.
fn in_policy() -> Safety {
    let mut s = Safety::new(SafetyConfig::default());
    s.request(Request::Stand, 0.0, true).unwrap().unwrap();
    assert!(
        s.request(Request::Walk, 1.0, true).is_err(),
        "ramp not finished"
    );
    s.request(Request::Walk, 2.5, true).unwrap().unwrap();
    assert_eq!(s.mode(), Mode::Policy);
    assert!(s.tick(&ok_inputs(3.0)).is_none());
    s
}

fn fault_of(s: &mut Safety, inp: TickInputs<'_>) -> Fault {
    let tr = s.tick(&inp).expect("a fault");
    assert_eq!((tr.from, tr.to), (Mode::Policy, Mode::Damping));
    assert_eq!(s.mode(), Mode::Damping);
    match tr.reason {
        Reason::Fault(f) => f,
        r => panic!("not a fault: {r:?}"),
    }
}

#[test]
fn starts_passive_and_needs_state_to_stand() {
    let mut s = Safety::new(SafetyConfig::default());
    assert_eq!(s.mode(), Mode::Passive);
    assert!(s.may_load_policy());
    assert!(s.request(Request::Stand, 0.0, false).is_err());
    assert!(
        s.request(Request::Walk, 0.0, true).is_err(),
        "Passive → Policy forbidden"
    );
    // Passive ignores faults (nothing is commanded).
    let mut bad = ok_inputs(0.0);
    bad.state_age_s = None;
    assert!(s.tick(&bad).is_none());
    s.request(Request::Stand, 0.0, true).unwrap();
    assert!(s.may_load_policy());
    assert!(
        (s.stand_up_progress(1.0) - 0.5).abs() < 1e-12,
        "smoothstep midpoint"
    );
}

#[test]
fn stale_state() {
    let mut s = in_policy();
    let mut i = ok_inputs(3.001);
    i.state_age_s = Some(0.0101);
    assert!(matches!(fault_of(&mut s, i), Fault::StaleState { age_s: Some(a) } if a > 0.01));
    let mut s = in_policy();
    let mut i = ok_inputs(3.001);
    i.state_age_s = Some(0.010);
    assert!(s.tick(&i).is_none(), "exactly 10 ms is still fresh");
}

#[test]
fn stale_policy() {
    let mut s = in_policy();
    assert!(!s.may_load_policy(), "never reload while walking");
    let mut i = ok_inputs(3.001);
    i.policy_age_s = Some(0.0301);
    assert!(matches!(fault_of(&mut s, i), Fault::StalePolicy { .. }));
    // No output at all since entering Policy at 2.5 s.
    let mut s = in_policy();
    let mut i = ok_inputs(2.531);
    i.policy_age_s = None;
    assert!(matches!(fault_of(&mut s, i), Fault::StalePolicy { .. }));
}

#[test]
fn non_finite_everywhere() {
    let mut s = in_policy();
    let mut i = ok_inputs(3.0);
    i.state_finite = false;
    assert_eq!(fault_of(&mut s, i), Fault::NonFinite(NonFiniteIn::State));
    let mut s = in_policy();
    let mut qd = Q;
    qd[4] = f64::NAN;
    let mut i = ok_inputs(3.0);
    i.q_des = &qd;
    assert_eq!(fault_of(&mut s, i), Fault::NonFinite(NonFiniteIn::Targets));
    let mut s = in_policy();
    let mut i = ok_inputs(3.0);
    i.external = Some(Fault::NonFinite(NonFiniteIn::Action));
    assert_eq!(fault_of(&mut s, i), Fault::NonFinite(NonFiniteIn::Action));
    let mut s = in_policy();
    let mut i = ok_inputs(3.0);
    i.roll_pitch = (f64::NAN, 0.0);
    assert!(
        matches!(fault_of(&mut s, i), Fault::Tilt { .. }),
        "NaN attitude"
    );
}

#[test]
fn tilt() {
    let mut s = in_policy();
    let mut i = ok_inputs(3.0);
    i.roll_pitch = (0.79, -0.79);
    assert!(s.tick(&i).is_none());
    i.roll_pitch = (0.0, -0.81);
    assert!(matches!(fault_of(&mut s, i), Fault::Tilt { .. }));
}

#[test]
fn joint_limit_clamps_counted_then_fault() {
    let mut s = in_policy();
    let mut i = ok_inputs(3.0);
    i.clamped = true;
    for _ in 0..50 {
        assert!(s.tick(&i).is_none());
    }
    // An unclamped tick resets the streak.
    assert!(s.tick(&ok_inputs(3.0)).is_none());
    for _ in 0..50 {
        assert!(s.tick(&i).is_none());
    }
    assert_eq!(fault_of(&mut s, i), Fault::JointLimits { streak: 51 });
    assert_eq!(s.clamped_ticks, 101);
}

#[test]
fn torque_estimate() {
    let mut s = in_policy();
    let mut q = Q;
    q[7] -= 0.40; // 40 N·m: above 33.5 but within the 10 N·m margin
    let mut i = ok_inputs(3.0);
    i.q = &q;
    for _ in 0..10 {
        assert!(s.tick(&i).is_none());
    }
    let mut q2 = Q;
    q2[7] -= 0.40;
    let dq = {
        let mut d = [0.0; 12];
        d[7] = -3.0; // −Kd·dq adds 6 N·m → 46 N·m
        d
    };
    let mut i = ok_inputs(3.0);
    i.q = &q2;
    i.dq = &dq;
    assert!(s.tick(&i).is_none());
    assert!(s.tick(&i).is_none());
    match fault_of(&mut s, i) {
        Fault::Torque { joint, tau } => assert!(joint == 7 && (tau - 46.0).abs() < 1e-9),
        f => panic!("{f:?}"),
    }
}

#[test]
fn operator_stop_and_latched_damping() {
    let mut s = in_policy();
    let tr = s.request(Request::Stop, 3.0, true).unwrap().unwrap();
    assert_eq!(tr.reason, Reason::Fault(Fault::OperatorStop));
    assert_eq!(s.mode(), Mode::Damping);
    // Latched: no stand, no walk; faults ignored; back to Passive only with a fresh state.
    assert!(s.request(Request::Stand, 3.1, true).is_err());
    assert!(s.request(Request::Walk, 3.1, true).is_err());
    assert!(s.request(Request::Passive, 3.1, false).is_err());
    assert!(s.request(Request::Stop, 3.1, true).unwrap().is_none());
    s.request(Request::Passive, 3.2, true).unwrap().unwrap();
    assert_eq!(s.mode(), Mode::Passive);
    assert!(s.may_load_policy());
    // Every transition is countable and printable with its reason.
    assert_eq!(s.transitions, 4);
    assert!(tr.to_string().contains("operator stop"), "{tr}");
}

#[test]
fn stand_up_checks_too() {
    let mut s = Safety::new(SafetyConfig::default());
    s.request(Request::Stand, 0.0, true).unwrap();
    let mut i = ok_inputs(0.5);
    i.policy_age_s = None; // no policy check while standing up
    assert!(s.tick(&i).is_none());
    i.roll_pitch = (1.0, 0.0);
    let tr = s.tick(&i).unwrap();
    assert_eq!((tr.from, tr.to), (Mode::StandUp, Mode::Damping));
}

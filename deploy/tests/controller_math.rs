//! Closed-form and property tests of the controller math: oscillators, coupled network,
//! foot mapping, kinematics, PD, action mapping, observations and the controller tick.

use deploy::action::{CpgActionMap, JointPdActionMap};
use deploy::controller::{ActionMapping, Controller, ControllerConfig};
use deploy::coupled::{CoupledCpg, CoupledParams, Gait};
use deploy::cpg::{amplitude_closed_form, settling_time, wrap_pi, Cpg, CpgSetpoints, CpgState};
use deploy::foot::{foot_target, FootParams};
use deploy::kinematics::{IkError, LegKinematics};
use deploy::model::{joint_limits, LegGeometry, NOMINAL_JOINT_POS};
use deploy::obs::{ObsError, ObsInput, ObsLayout, ObsSpace, ObsTerm, ObsTermSpec, PerDim};
use deploy::pd::pd_torque;
use deploy::state::RobotState;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use std::f64::consts::{PI, TAU};

const DT: f64 = 1e-3;

#[test]
fn amplitude_is_critically_damped_without_overshoot() {
    let mut cpg = Cpg::new(150.0);
    let mu = 1.8;
    cpg.set_setpoints(CpgSetpoints {
        mu: [mu; 4],
        omega_hz: [0.0; 4],
        psi_hz: [0.0; 4],
    });
    let mut max_r: f64 = 0.0;
    let mut prev = 1.0;
    for k in 1..=500 {
        cpg.step(DT);
        let r = cpg.state.r[0];
        max_r = max_r.max(r);
        assert!(
            r >= prev - 1e-15,
            "r must rise monotonically (critical damping), step {k}"
        );
        prev = r;
        // The integrator is exact: equal to the closed form at every step.
        let (rc, rdc) = amplitude_closed_form(150.0, mu, 1.0, 0.0, k as f64 * DT);
        assert!((r - rc).abs() < 1e-12, "r {r} vs closed form {rc}");
        assert!((cpg.state.r_dot[0] - rdc).abs() < 1e-9);
    }
    assert!(max_r <= mu + 1e-12, "overshoot: {max_r} > {mu}");
}

#[test]
fn amplitude_settles_when_closed_form_predicts() {
    let a = 150.0;
    let tol = 0.02;
    let ts = settling_time(a, tol);
    // λ = 75: (1 + λt)e^{−λt} = 0.02 at λt ≈ 5.834 → t ≈ 77.8 ms.
    assert!((ts - 0.07779).abs() < 2e-4, "settling time {ts}");
    let mut cpg = Cpg::new(a);
    cpg.set_setpoints(CpgSetpoints {
        mu: [2.0; 4],
        omega_hz: [0.0; 4],
        psi_hz: [0.0; 4],
    });
    let n_before = (ts / DT).floor() as usize - 2;
    for _ in 0..n_before {
        cpg.step(DT);
    }
    assert!((2.0 - cpg.state.r[0]) / 1.0 > tol, "settled too early");
    for _ in n_before..n_before + 4 {
        cpg.step(DT);
    }
    assert!(
        (2.0 - cpg.state.r[0]) / 1.0 <= tol,
        "not settled at the predicted time"
    );
}

#[test]
fn integrator_is_dt_independent() {
    // Exact ZOH: 1 ms and 2 ms steps land on the same trajectory.
    let sp = CpgSetpoints {
        mu: [1.3, 1.9, 1.5, 2.0],
        omega_hz: [1.0, 2.0, 3.0, 4.5],
        psi_hz: [0.5, -0.5, 1.5, -1.5],
    };
    let mut c1 = Cpg::new(150.0);
    let mut c2 = Cpg::new(150.0);
    c1.set_setpoints(sp);
    c2.set_setpoints(sp);
    for _ in 0..100 {
        c1.step(1e-3);
        c1.step(1e-3);
        c2.step(2e-3);
    }
    for i in 0..4 {
        assert!((c1.state.r[i] - c2.state.r[i]).abs() < 1e-12);
        assert!((c1.state.theta[i] - c2.state.theta[i]).abs() < 1e-9);
    }
}

#[test]
fn phase_advances_two_pi_omega_t() {
    let mut cpg = Cpg::new(150.0);
    let omega = [0.0, 1.0, 2.7, 4.5];
    cpg.set_setpoints(CpgSetpoints {
        mu: [1.5; 4],
        omega_hz: omega,
        psi_hz: [0.0, 0.3, -1.5, 1.5],
    });
    let n = 1234;
    for _ in 0..n {
        cpg.step(DT);
    }
    let t = n as f64 * DT;
    for i in 0..4 {
        let expected = (TAU * omega[i] * t).rem_euclid(TAU);
        let got = cpg.state.theta[i];
        let d = wrap_pi(got - expected).abs();
        assert!(d < 1e-9, "leg {i}: θ {got} expected {expected}");
        assert!((0.0..TAU).contains(&got));
        assert!((cpg.state.theta_dot[i] - TAU * omega[i]).abs() < 1e-12);
        assert!(cpg.state.phi[i] > -PI && cpg.state.phi[i] <= PI);
    }
}

fn trot_converged(theta0: [f64; 4]) -> CoupledCpg {
    let mut net = CoupledCpg::new(CoupledParams::gait(Gait::Trot, 1.5, 5.0), theta0);
    for _ in 0..20_000 {
        net.step(DT);
    }
    net
}

#[test]
fn open_loop_trot_converges_from_random_phases() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for _ in 0..5 {
        let theta0: [f64; 4] = std::array::from_fn(|_| rng.random_range(0.0..TAU));
        let mut net = trot_converged(theta0);
        // Over one more second: FR/RL stay in phase, FL/RR in phase, the pairs ~antiphase.
        let mut worst_in = 0.0f64;
        let mut mean_anti = 0.0;
        let n = 1000;
        for _ in 0..n {
            net.step(DT);
            let th = net.state.theta;
            worst_in = worst_in
                .max(wrap_pi(th[0] - th[3]).abs())
                .max(wrap_pi(th[1] - th[2]).abs());
            mean_anti += wrap_pi(th[0] - th[1]).abs() / n as f64;
        }
        assert!(worst_in < 1e-3, "diagonal legs not in phase: {worst_in}");
        // Swing and stance run at different speeds, so the antiphase wobbles around π.
        assert!(
            (mean_anti - PI).abs() < 0.35,
            "pairs not in antiphase: {mean_anti}"
        );
        assert!((net.state.r[0] - 1.5).abs() < 1e-9);
    }
}

#[test]
fn other_gaits_reach_their_offsets() {
    for gait in [Gait::Pace, Gait::Bound, Gait::Walk] {
        let mut net = CoupledCpg::new(CoupledParams::gait(gait, 1.5, 5.0), [0.3, 2.0, 4.0, 5.5]);
        // Equal swing/stance speeds make the offsets exact fixed points.
        net.params.omega_stance_hz = net.params.omega_swing_hz;
        for _ in 0..20_000 {
            net.step(DT);
        }
        let off = gait.phase_offsets();
        for i in 0..4 {
            let d = wrap_pi((net.state.theta[i] - net.state.theta[0]) - (off[i] - off[0])).abs();
            assert!(d < 1e-3, "{gait:?} leg {i}: off by {d}");
        }
    }
}

#[test]
fn foot_trajectory_shape() {
    let p = FootParams {
        d_step: 0.15,
        h: 0.28,
        g_c: 0.08,
        g_p: 0.015,
    };
    let l_hip = 0.0838;
    for leg in 0..4 {
        let apex = foot_target(leg, 1.6, PI / 2.0, 0.0, &p, l_hip);
        assert!(
            (apex[2] - (-(p.h - p.g_c))).abs() < 1e-12,
            "apex at h − g_c"
        );
        let deep = foot_target(leg, 1.6, 1.5 * PI, 0.0, &p, l_hip);
        assert!(
            (deep[2] - (-(p.h + p.g_p))).abs() < 1e-12,
            "deepest at h + g_p"
        );
        let front = foot_target(leg, 1.6, PI, 0.0, &p, l_hip);
        let back = foot_target(leg, 1.6, 0.0, 0.0, &p, l_hip);
        let step = front[0] - back[0];
        assert!(
            (step - 2.0 * p.d_step * 0.6).abs() < 1e-12,
            "step length 2·d_step(μ−1)"
        );
        let sigma = if leg % 2 == 0 { -1.0 } else { 1.0 };
        assert!(
            (apex[1] - sigma * l_hip).abs() < 1e-12,
            "lateral hip offset"
        );
        // Lowest z over a cycle is −(h + g_p), highest −(h − g_c).
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for k in 0..3600 {
            let z = foot_target(leg, 1.6, k as f64 * TAU / 3600.0, 0.0, &p, l_hip)[2];
            lo = lo.min(z);
            hi = hi.max(z);
        }
        assert!((hi + p.h - p.g_c).abs() < 1e-9 && (lo + p.h + p.g_p).abs() < 1e-9);
    }
    // φ rotates the stride: at φ = π/2 it is purely lateral.
    let s = foot_target(1, 2.0, 0.0, PI / 2.0, &p, l_hip);
    assert!(s[0].abs() < 1e-12 && (s[1] - (l_hip - 0.15)).abs() < 1e-12);
}

#[test]
fn step_length_once_r_converged() {
    let mut cpg = Cpg::new(150.0);
    let mu = 1.7;
    cpg.set_setpoints(CpgSetpoints {
        mu: [mu; 4],
        omega_hz: [1.0; 4],
        psi_hz: [0.0; 4],
    });
    let p = FootParams::DEFAULT;
    for _ in 0..500 {
        cpg.step(DT);
    }
    let (mut xmin, mut xmax) = (f64::MAX, f64::MIN);
    for _ in 0..1000 {
        cpg.step(DT);
        let s = &cpg.state;
        let x = foot_target(0, s.r[0], s.theta[0], s.phi[0], &p, 0.0838)[0];
        xmin = xmin.min(x);
        xmax = xmax.max(x);
    }
    assert!(((xmax - xmin) - 2.0 * p.d_step * (mu - 1.0)).abs() < 1e-6);
}

#[test]
fn fk_matches_fact_sheet_numbers() {
    let k = LegKinematics::new(LegGeometry::a1());
    // (0, 0.9, −1.8): x = 0, y = σ l_hip, z = −0.2486.
    for leg in 0..4 {
        let p = k.fk(leg, [0.0, 0.9, -1.8]);
        let sigma = if leg % 2 == 0 { -1.0 } else { 1.0 };
        assert!(p[0].abs() < 1e-12);
        assert!((p[1] - sigma * 0.0838).abs() < 1e-12);
        assert!((p[2] + 0.2486).abs() < 1e-4, "z {}", p[2]);
    }
    // (0, π/4, −π/2): z = −0.2828.
    let p = k.fk(1, [0.0, PI / 4.0, -PI / 2.0]);
    assert!((p[2] + 0.2828).abs() < 1e-4 && p[0].abs() < 1e-12);
    // legged_gym front left (0.1, 0.8, −1.5): (−0.0146, 0.1126, −0.2825).
    let p = k.fk(1, [0.1, 0.8, -1.5]);
    assert!(
        (p[0] + 0.0146).abs() < 1e-4
            && (p[1] - 0.1126).abs() < 1e-4
            && (p[2] + 0.2825).abs() < 1e-4,
        "{p:?}"
    );
    // Rear left (0.1, 1.0, −1.5): (−0.0724, 0.1117, −0.2738).
    let p = k.fk(3, [0.1, 1.0, -1.5]);
    assert!(
        (p[0] + 0.0724).abs() < 1e-4
            && (p[1] - 0.1117).abs() < 1e-4
            && (p[2] + 0.2738).abs() < 1e-4,
        "{p:?}"
    );
    // Trunk frame adds the hip position.
    let t = k.fk_trunk(0, [0.0, 0.9, -1.8]);
    assert!((t[0] - 0.1805).abs() < 1e-12 && (t[1] + 0.047 + 0.0838).abs() < 1e-12);
}

#[test]
fn ik_inverts_fk_on_a_grid() {
    let k = LegKinematics::default();
    let (h_lo, h_hi) = joint_limits(0);
    let (c_lo, c_hi) = joint_limits(2);
    let mut checked = 0;
    for leg in 0..4 {
        for i in 0..=12 {
            let q1 = h_lo + (h_hi - h_lo) * i as f64 / 12.0;
            for j in 0..=20 {
                let q2 = -1.0 + 3.0 * j as f64 / 20.0;
                for m in 0..=12 {
                    let q3 = c_lo + (c_hi - c_lo) * m as f64 / 12.0;
                    // Knee-backward branch with the foot below the hip in the leg plane.
                    let a = 0.2 * q2.cos() + 0.2 * (q2 + q3).cos();
                    if a < 1e-3 {
                        continue;
                    }
                    let p = k.fk(leg, [q1, q2, q3]);
                    let sol = k.ik(leg, p).unwrap();
                    assert!(!sol.clamped, "reachable target flagged as clamped");
                    for (got, want) in sol.q.iter().zip([q1, q2, q3]) {
                        assert!(
                            (got - want).abs() < 1e-9,
                            "leg {leg} q {:?} vs {:?}",
                            sol.q,
                            [q1, q2, q3]
                        );
                    }
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 5000, "grid too sparse: {checked}");
}

#[test]
fn jacobian_matches_finite_differences() {
    let k = LegKinematics::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for _ in 0..200 {
        let leg = rng.random_range(0..4);
        let q = [
            rng.random_range(-0.8..0.8),
            rng.random_range(-1.0..3.0),
            rng.random_range(-2.6..-0.9),
        ];
        let j = k.jacobian(leg, q);
        let eps = 1e-6;
        for c in 0..3 {
            let mut qp = q;
            let mut qm = q;
            qp[c] += eps;
            qm[c] -= eps;
            let (fp, fm) = (k.fk(leg, qp), k.fk(leg, qm));
            for r in 0..3 {
                let fd = (fp[r] - fm[r]) / (2.0 * eps);
                assert!(
                    (fd - j[(r, c)]).abs() < 1e-8,
                    "J[{r},{c}] {} vs fd {fd}",
                    j[(r, c)]
                );
            }
        }
    }
}

#[test]
fn ik_clamps_unreachable_targets() {
    let k = LegKinematics::default();
    // Too far: straight leg pointing at the target.
    let sol = k.ik(0, [0.0, -0.0838, -1.0]).unwrap();
    assert!(sol.clamped);
    assert!(sol.q[2].abs() < 1e-6, "knee straight");
    let p = k.fk(0, sol.q);
    assert!((p[2] + (0.4f64.powi(2)).sqrt()).abs() < 1e-6);
    // Inside the hip cylinder.
    assert!(k.ik(1, [0.0, 0.0, 0.0]).unwrap().clamped);
    // Non-finite.
    assert!(matches!(
        k.ik(2, [f64::NAN, 0.0, -0.3]),
        Err(IkError::NonFinite(_))
    ));
    assert!(matches!(
        k.ik(2, [0.0, f64::INFINITY, -0.3]),
        Err(IkError::NonFinite(_))
    ));
}

proptest! {
    #[test]
    fn ik_never_returns_nan(leg in 0usize..4, x in -1e6f64..1e6, y in -1e6f64..1e6, z in -1e6f64..1e6) {
        let sol = LegKinematics::default().ik(leg, [x, y, z]).unwrap();
        prop_assert!(sol.q.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn ik_never_nan_near_hip(leg in 0usize..4, x in -0.5f64..0.5, y in -0.5f64..0.5, z in -0.5f64..0.5) {
        let sol = LegKinematics::default().ik(leg, [x, y, z]).unwrap();
        prop_assert!(sol.q.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn action_mapping_stays_in_range(u in proptest::array::uniform12(proptest::num::f32::ANY)) {
        let m = CpgActionMap::PAPER;
        let (sp, bad) = m.map(&u);
        for leg in 0..4 {
            prop_assert!((1.0..=2.0).contains(&sp.mu[leg]));
            prop_assert!((0.0..=4.5).contains(&sp.omega_hz[leg]));
            prop_assert!((-1.5..=1.5).contains(&sp.psi_hz[leg]));
        }
        prop_assert_eq!(bad, u.iter().any(|v| !v.is_finite()));
        let (q, _) = JointPdActionMap::PAPER.map(&u);
        for j in 0..12 {
            prop_assert!(q[j].is_finite());
            prop_assert!((q[j] - NOMINAL_JOINT_POS[j]).abs() <= 0.25 + 1e-12);
        }
    }

    #[test]
    fn controller_tick_never_nan(u in proptest::array::uniform12(proptest::num::f32::ANY), h in 0.05f64..0.5, g_c in 0.0f64..0.2) {
        let mut c = Controller::new(ControllerConfig::default());
        c.set_height(h);
        c.set_clearance(g_c);
        c.apply_action(&u);
        for _ in 0..20 {
            let q = *c.tick(DT);
            for (j, v) in q.iter().enumerate() {
                let (lo, hi) = joint_limits(j);
                prop_assert!(v.is_finite() && *v >= lo && *v <= hi);
            }
        }
    }
}

#[test]
fn action_mapping_endpoints() {
    let m = CpgActionMap::PAPER;
    let (sp, _) = m.map(&[-1.0; 12]);
    assert_eq!((sp.mu[0], sp.omega_hz[1], sp.psi_hz[2]), (1.0, 0.0, -1.5));
    let (sp, _) = m.map(&[1.0; 12]);
    assert_eq!((sp.mu[3], sp.omega_hz[0], sp.psi_hz[3]), (2.0, 4.5, 1.5));
    let (sp, _) = m.map(&[0.0; 12]);
    assert_eq!((sp.mu[0], sp.omega_hz[0], sp.psi_hz[0]), (1.5, 2.25, 0.0));
    // Layout [μ×4, ω×4, ψ×4]: index 5 is ω of FL.
    let mut u = [0.0f32; 12];
    u[5] = 1.0;
    let (sp, _) = m.map(&u);
    assert_eq!(sp.omega_hz, [2.25, 4.5, 2.25, 2.25]);
    // Clipping beyond ±1, and unmap inverts map.
    let (sp, _) = m.map(&[7.0; 12]);
    assert_eq!(sp.mu[0], 2.0);
    let u = [
        0.3f32, -0.2, 0.9, -1.0, 0.0, 0.5, 1.0, -0.7, 0.1, 0.2, -0.3, 0.4,
    ];
    let back = m.unmap(&m.map(&u).0);
    for (a, b) in u.iter().zip(back) {
        assert!((a - b).abs() < 1e-6);
    }
}

#[test]
fn pd_law_and_limit() {
    assert!((pd_torque(0.5, 0.4, 1.0, 100.0, 2.0, 33.5) - 8.0).abs() < 1e-12);
    assert_eq!(pd_torque(2.0, 0.0, 0.0, 100.0, 2.0, 33.5), 33.5);
    assert_eq!(pd_torque(-2.0, 0.0, 0.0, 100.0, 2.0, 33.5), -33.5);
    assert_eq!(pd_torque(f64::NAN, 0.0, 0.0, 100.0, 2.0, 33.5), 0.0);
}

#[test]
fn observation_presets_have_the_paper_terms() {
    assert_eq!(ObsSpace::Full.layout().dim(), 80);
    assert_eq!(ObsSpace::Medium.layout().dim(), 44);
    assert_eq!(ObsSpace::Minimal.layout().dim(), 24);
    let med = ObsSpace::Medium.layout();
    assert!(!med.contains(ObsTerm::JointPos) && !med.contains(ObsTerm::LastAction));
    let min = ObsSpace::Minimal.layout();
    assert!(min.contains(ObsTerm::FootContact) && !min.contains(ObsTerm::Command));
    let blind = ObsSpace::MinimalNoContact.layout();
    assert_eq!(blind.dim(), 20);
    assert!(!blind.contains(ObsTerm::FootContact) && blind.contains(ObsTerm::CpgThetaSin));
}

#[test]
fn observation_values_and_scaling() {
    let mut robot = RobotState {
        base_lin_vel: [0.5, -0.1, 0.02],
        foot_contact: [true, false, true, false],
        ..Default::default()
    };
    robot.joint_pos[4] += 0.2;
    // Roll +90° about x: the body's −y axis points down, so gravity reads (0, −1, 0).
    let c = std::f64::consts::FRAC_1_SQRT_2;
    robot.base_quat = [c, c, 0.0, 0.0];
    let g = robot.projected_gravity();
    assert!(
        (g[0]).abs() < 1e-12 && (g[1] + 1.0).abs() < 1e-12 && g[2].abs() < 1e-12,
        "{g:?}"
    );
    let cpg = CpgState {
        theta: [0.0, PI / 2.0, PI, 1.5 * PI],
        r: [1.5, 2.0, 1.0, 1.25],
        ..CpgState::default()
    };
    let last = [0.5f32; 12];
    let inp = ObsInput {
        robot: &robot,
        cpg: &cpg,
        command: [0.5, 0.0, 0.1],
        last_action: &last,
        nominal_joint_pos: &NOMINAL_JOINT_POS,
        foot_h_gc: [0.30, 0.07],
    };
    let layout = ObsLayout::new(vec![
        ObsTermSpec::new(ObsTerm::Command),
        ObsTermSpec::new(ObsTerm::BaseLinVel),
        ObsTermSpec::new(ObsTerm::FootContact),
        ObsTermSpec::new(ObsTerm::JointPos),
        ObsTermSpec::new(ObsTerm::CpgR),
        ObsTermSpec::new(ObsTerm::CpgThetaSin),
        ObsTermSpec::new(ObsTerm::ProjectedGravity),
    ])
    .unwrap();
    let mut out = vec![0.0f32; layout.dim()];
    layout.build(&inp, &mut out).unwrap();
    assert_eq!(&out[0..3], &[1.0, 0.0, 0.025]);
    assert_eq!(&out[3..6], &[1.0, -0.2, 0.04]);
    assert_eq!(&out[6..10], &[1.0, 0.0, 1.0, 0.0]);
    assert!((out[10 + 4] - 0.2).abs() < 1e-6 && out[10].abs() < 1e-7);
    assert_eq!(&out[22..26], &[0.0, 1.0, -1.0, -0.5]);
    assert!((out[27] - 1.0).abs() < 1e-6 && (out[28]).abs() < 1e-6);
    assert!((out[31] + 1.0).abs() < 1e-6);
    // Wrong buffer size.
    assert!(matches!(
        layout.build(&inp, &mut [0.0; 3]),
        Err(ObsError::BufferSize { .. })
    ));
}

/// `layout` built for a robot at rest (default state, zero command and last action)
/// with the given CPG state and foot-mapping (h, g_c).
fn build_at_rest(layout: &ObsLayout, cpg: &CpgState, foot_h_gc: [f64; 2]) -> Vec<f32> {
    let inp = ObsInput {
        robot: &RobotState::default(),
        cpg,
        command: [0.0; 3],
        last_action: &[0.0f32; 12],
        nominal_joint_pos: &NOMINAL_JOINT_POS,
        foot_h_gc,
    };
    let mut out = vec![0.0f32; layout.dim()];
    layout.build(&inp, &mut out).unwrap();
    out
}

/// `cpg_phi_sin` / `cpg_phi_cos` are sin φ and cos φ per leg (closed form), and stay
/// continuous where the raw `cpg_phi` jumps from π to −π.
#[test]
fn phi_sin_cos_terms_are_continuous_across_the_wrap() {
    let layout = ObsLayout::new(vec![
        ObsTermSpec::new(ObsTerm::CpgPhi),
        ObsTermSpec::new(ObsTerm::CpgPhiSin),
        ObsTermSpec::new(ObsTerm::CpgPhiCos),
    ])
    .unwrap();
    assert_eq!(layout.dim(), 12);
    let build = |phi: [f64; 4]| {
        let cpg = CpgState {
            phi,
            ..CpgState::default()
        };
        build_at_rest(&layout, &cpg, [0.30, 0.07])
    };
    let phi = [0.0, PI / 2.0, -PI / 3.0, 2.5];
    let out = build(phi);
    for leg in 0..4 {
        assert!((out[4 + leg] as f64 - phi[leg].sin()).abs() < 1e-6);
        assert!((out[8 + leg] as f64 - phi[leg].cos()).abs() < 1e-6);
    }
    // just either side of ±π: raw φ (scaled by 1/π) jumps by ≈ 2, sin/cos by ≈ 2e-3
    let a = build([PI - 1e-3; 4]);
    let b = build([-PI + 1e-3; 4]);
    assert!((a[0] - b[0]).abs() > 1.99);
    for j in 4..12 {
        assert!((a[j] - b[j]).abs() < 3e-3, "{j}: {} vs {}", a[j], b[j]);
    }
}

#[test]
fn cpg_terms_are_the_oscillator_readings() {
    // `is_cpg` decides which terms a Joint-PD layout may not hold: exactly the terms
    // that read the oscillators, i.e. the `cpg_*` names of the policy-file vocabulary.
    for t in ObsTerm::ALL {
        let name = serde_json::to_string(&t).unwrap();
        assert_eq!(t.is_cpg(), name.starts_with("\"cpg_"), "{name}");
    }
    // The presets: minimal is contacts + oscillator states only.
    let minimal: Vec<ObsTerm> = ObsSpace::Minimal
        .layout()
        .terms()
        .iter()
        .map(|t| t.name)
        .collect();
    assert_eq!(minimal.iter().filter(|t| !t.is_cpg()).count(), 1);
}

#[test]
fn observation_layout_validation() {
    let mut t = ObsTermSpec::new(ObsTerm::JointVel);
    t.dim = 11;
    assert!(matches!(
        ObsLayout::new(vec![t]),
        Err(ObsError::WrongDim { .. })
    ));
    let mut t = ObsTermSpec::new(ObsTerm::Command);
    t.scale = PerDim::Vector(vec![1.0, 2.0]);
    assert!(matches!(
        ObsLayout::new(vec![t]),
        Err(ObsError::BadScaling(_))
    ));
    assert!(matches!(ObsLayout::new(vec![]), Err(ObsError::Empty)));
    // The layout round-trips through JSON (policy-file contract).
    let l = ObsSpace::Full.layout();
    let json = serde_json::to_string(l.terms()).unwrap();
    assert!(json.contains("\"cpg_theta_dot\"") && json.contains("\"projected_gravity\""));
    let back: Vec<ObsTermSpec> = serde_json::from_str(&json).unwrap();
    assert_eq!(ObsLayout::new(back).unwrap(), l);
    assert!(serde_json::from_str::<Vec<ObsTermSpec>>(
        r#"[{"name":"command","dim":3,"scale":1,"offset":0,"extra":1}]"#
    )
    .is_err());
    assert!(serde_json::from_str::<Vec<ObsTermSpec>>(
        r#"[{"name":"joint_torque","dim":3,"scale":1,"offset":0}]"#
    )
    .is_err());
}

#[test]
fn controller_follows_height_changes_between_ticks() {
    let mut c = Controller::new(ControllerConfig::default());
    c.apply_action(&[0.0; 12]);
    let k = *c.kinematics();
    for h in [0.30, 0.19, 0.30] {
        c.set_height(h);
        c.set_clearance(0.0);
        c.tick(DT);
        for leg in 0..4 {
            let q = c.q_des();
            let p = k.fk(leg, [q[3 * leg], q[3 * leg + 1], q[3 * leg + 2]]);
            assert!((p[2] + h).abs() < 0.011, "leg {leg} z {} for h {h}", p[2]);
        }
    }
}

#[test]
fn controller_standing_targets_reproduce_foot_mapping() {
    // μ = 1 (no stride), ω = 0: every foot at (0, σ l_hip, −h) → IK → FK round trip.
    let mut c = Controller::new(ControllerConfig::default());
    c.apply_action(&CpgActionMap::PAPER.unmap(&CpgSetpoints::STAND));
    c.tick(DT);
    let q = *c.q_des();
    for leg in 0..4 {
        let p = c
            .kinematics()
            .fk(leg, [q[3 * leg], q[3 * leg + 1], q[3 * leg + 2]]);
        let sigma = if leg % 2 == 0 { -1.0 } else { 1.0 };
        assert!(
            p[0].abs() < 1e-9 && (p[1] - sigma * 0.0838).abs() < 1e-9 && (p[2] + 0.30).abs() < 1e-9
        );
    }
    assert_eq!(c.stats.ik_clamped, 0);
}

#[test]
fn joint_pd_mode_holds_targets() {
    let cfg = ControllerConfig {
        mapping: ActionMapping::JointPd(JointPdActionMap::PAPER),
        ..Default::default()
    };
    let mut c = Controller::new(cfg);
    let mut u = [0.0f32; 12];
    u[1] = 1.0;
    c.apply_action(&u);
    let q = *c.tick(DT);
    assert!((q[1] - (0.8 + 0.25)).abs() < 1e-12);
    assert_eq!(q[0], NOMINAL_JOINT_POS[0]);
    let robot = RobotState::default();
    let tau = c.torques(&robot);
    assert!((tau[1] - 25.0).abs() < 1e-9);
}

/// `cpg_h_gc` is the foot mapping's (h, g_c), centred on the training ranges:
/// (h − 0.27)·10, (g_c − 0.095)·20.
#[test]
fn h_gc_term_is_the_scaled_setpoint() {
    let layout = ObsLayout::new(vec![ObsTermSpec::new(ObsTerm::CpgHGc)]).unwrap();
    assert_eq!(layout.dim(), 2);
    for (h, g_c) in [(0.30, 0.07), (0.19, 0.12), (0.22, 0.03)] {
        let out = build_at_rest(&layout, &CpgState::default(), [h, g_c]);
        assert!((out[0] as f64 - (h - 0.27) * 10.0).abs() < 1e-6, "{out:?}");
        assert!(
            (out[1] as f64 - (g_c - 0.095) * 20.0).abs() < 1e-6,
            "{out:?}"
        );
    }
}

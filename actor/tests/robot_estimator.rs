//! The base-velocity estimator against the simulated A1's ground truth, over UDP
//! (lockstep `sim-a1`), while the open-loop coupled trot (`deploy::coupled`) walks it
//! forward (μ 1.5: the open-loop trot at μ 1.8 is marginally stable in rapier and tips
//! over within a few seconds from a settled stance): the test sends the joint targets (Kp 100, Kd 2) and feeds every LowState to
//! `deploy::estimator::Estimator`, then compares with the truth of the same tick.

use crate::common;

use deploy::a1::{LowCmd, RobotDriver, UdpDriver};
use deploy::controller::{Controller, ControllerConfig};
use deploy::coupled::{CoupledCpg, CoupledParams, Gait};
use deploy::estimator::{Estimator, EstimatorConfig, EstimatorInput};
use deploy::model::LegGeometry;
use std::collections::HashMap;
use std::time::{Duration, Instant};

#[test]
fn estimator_tracks_ground_truth_during_the_trot() {
    let sim = common::SimProc::spawn(true, 1);
    let mut d = UdpDriver::new(sim.addr, "127.0.0.1:0".parse().unwrap()).unwrap();
    let net = CoupledCpg::new(
        CoupledParams::gait(Gait::Trot, 1.5, 5.0),
        Gait::Trot.phase_offsets(),
    );
    let mut ctrl = Controller::open_loop(ControllerConfig::default(), net);
    ctrl.set_height(0.28);
    let mut est = Estimator::new(EstimatorConfig::default(), LegGeometry::a1());
    // The same stream through the filter without the rolling-foot correction: the
    // baseline, in the same run.
    let mut est_still = Estimator::new(
        EstimatorConfig {
            rolling_contact: false,
            ..EstimatorConfig::default()
        },
        LegGeometry::a1(),
    );
    let mut cmd = LowCmd::init_cmd_data();
    let seconds = 6.0;
    let n = (seconds * 1000.0) as usize;
    let mut estimates: Vec<(u32, [f64; 3], [f64; 3])> = Vec::with_capacity(n);
    for k in 0..n {
        // 0.5 s standing still first, then trot.
        let q = if k < 500 {
            *ctrl.q_des()
        } else {
            *ctrl.tick(1e-3)
        };
        common::set_pd_targets(&mut cmd, &q, 100.0, 2.0);
        d.send(&cmd).unwrap();
        let deadline = Instant::now() + Duration::from_secs(2);
        let s = loop {
            if let Some(s) = d.try_recv().unwrap() {
                break s;
            }
            assert!(Instant::now() < deadline, "no state");
            std::thread::yield_now();
        };
        let f = |a: [f32; 3]| a.map(|v| v as f64);
        let q: [f64; 12] = std::array::from_fn(|j| s.motor_state[j].q as f64);
        let dq: [f64; 12] = std::array::from_fn(|j| s.motor_state[j].dq as f64);
        let inp = EstimatorInput {
            quat: s.imu.quaternion.map(|v| v as f64),
            gyro: f(s.imu.gyroscope),
            accel: f(s.imu.accelerometer),
            q: &q,
            dq: &dq,
            foot_force: s.foot_force.map(|v| v as f64),
        };
        let e = est.update(1e-3, &inp);
        let e0 = est_still.update(1e-3, &inp);
        estimates.push((s.tick, e.v_body, e0.v_body));
    }
    std::thread::sleep(Duration::from_millis(300));
    let truth: HashMap<u32, common::Truth> = sim
        .truth
        .lock()
        .unwrap()
        .iter()
        .map(|t| (t.tick, *t))
        .collect();
    let (mut se, mut s0, mut m) = ([0.0f64; 3], [0.0f64; 3], 0usize);
    let (mut bias, mut bias_still, mut se_still) = ([0.0f64; 3], [0.0f64; 3], [0.0f64; 3]);
    let mut mean_vx = 0.0;
    for (tick, v, v_still) in &estimates {
        if *tick < 1_500_000 {
            continue; // 1 s into the trot
        }
        let t = truth.get(tick).expect("truth of every tick");
        assert!(!t.fallen, "the trot fell at tick {tick}: {t:?}");
        for k in 0..3 {
            se[k] += (v[k] - t.vel_body[k]).powi(2);
            se_still[k] += (v_still[k] - t.vel_body[k]).powi(2);
            bias[k] += v[k] - t.vel_body[k];
            bias_still[k] += v_still[k] - t.vel_body[k];
            s0[k] += t.vel_body[k].powi(2);
        }
        mean_vx += t.vel_body[0];
        m += 1;
    }
    let mf = m as f64;
    let rms = se.map(|x| (x / mf).sqrt());
    let rms_still = se_still.map(|x| (x / mf).sqrt());
    let rms0 = s0.map(|x| (x / mf).sqrt());
    let (bias, bias_still) = (bias.map(|b| b / mf), bias_still.map(|b| b / mf));
    mean_vx /= mf;
    eprintln!(
        "estimator over {m} ticks: RMS error (x, y, z) = ({:.3}, {:.3}, {:.3}) m/s, mean error \
         ({:+.3}, {:+.3}, {:+.3}); without the rolling-foot correction RMS ({:.3}, {:.3}, {:.3}), \
         mean ({:+.3}, {:+.3}, {:+.3}); RMS of the true velocity = ({:.3}, {:.3}, {:.3}); \
         mean true vx {mean_vx:.3}",
        rms[0],
        rms[1],
        rms[2],
        bias[0],
        bias[1],
        bias[2],
        rms_still[0],
        rms_still[1],
        rms_still[2],
        bias_still[0],
        bias_still[1],
        bias_still[2],
        rms0[0],
        rms0[1],
        rms0[2]
    );
    assert!(mean_vx > 0.2, "the trot walks forward ({mean_vx})");
    // Bounds: forward RMS error < 0.13 m/s and under a third of the signal itself (a
    // zero estimate would score 1.0 relative); lateral and vertical < 0.10 m/s.
    assert!(rms[0] < 0.13 && rms[0] < rms0[0] / 3.0, "vx RMS {}", rms[0]);
    assert!(rms[1] < 0.10 && rms[2] < 0.10, "vy/vz RMS {rms:?}");
    // The rolling foot: without the correction the forward estimate reads low.
    assert!(
        bias[0].abs() < bias_still[0].abs(),
        "mean vx error {:+.3} with the correction, {:+.3} without",
        bias[0],
        bias_still[0]
    );
}

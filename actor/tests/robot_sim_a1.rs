//! The simulated A1 over UDP: the real `sim-a1` binary in lockstep mode answers every
//! LowCmd with a LowState; idle motors let it sag, a position command holds it; the IMU
//! reads gravity (+9.81 on body z at rest) and the joints match the ground truth.

use crate::common;

use deploy::a1::{LowCmd, RobotDriver, UdpDriver};
use deploy::model::NOMINAL_JOINT_POS;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

fn recv(d: &mut UdpDriver) -> deploy::a1::LowState {
    let deadline = Instant::now() + Duration::from_secs(2);
    loop {
        if let Some(s) = d.try_recv().unwrap() {
            return s;
        }
        assert!(Instant::now() < deadline, "no LowState from sim-a1");
        std::thread::yield_now();
    }
}

#[test]
fn lockstep_position_hold_and_imu() {
    let sim = common::SimProc::spawn(true, 1);
    let local: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let mut d = UdpDriver::new(sim.addr, local).unwrap();
    let mut cmd = LowCmd::init_cmd_data();
    common::set_pd_targets(&mut cmd, &NOMINAL_JOINT_POS, 100.0, 2.0);
    let mut last = None;
    for k in 0..1500 {
        d.send(&cmd).unwrap();
        let s = recv(&mut d);
        assert_eq!(s.tick, (k + 1) * 1000, "one step (1 ms) per command");
        last = Some(s);
    }
    let s = last.unwrap();
    let err = (0..12)
        .map(|j| (s.motor_state[j].q as f64 - NOMINAL_JOINT_POS[j]).abs())
        .fold(0.0, f64::max);
    assert!(err < 0.1, "position hold error {err}");
    let a = s.imu.accelerometer;
    assert!((a[2] - 9.81).abs() < 1.0 && a[0].abs() < 1.0, "accel {a:?}");
    assert!(
        s.foot_force.iter().all(|f| *f > 20),
        "feet loaded {:?}",
        s.foot_force
    );
    std::thread::sleep(Duration::from_millis(100));
    let t = sim.last_truth().expect("truth lines");
    assert_eq!(t.tick, s.tick);
    assert!(!t.fallen && t.pos[2] > 0.2, "standing: {t:?}");
}

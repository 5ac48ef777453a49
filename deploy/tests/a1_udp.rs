//! End-to-end tests of [`UdpDriver`] over real UDP sockets on 127.0.0.1 (ephemeral
//! ports): a fake robot socket receives LowCmds and answers with good and bad
//! LowStates.

use deploy::a1::wire::{
    decode_low_cmd, encode_low_state, LowCmd, LowState, LOW_CMD_LEN, LOW_STATE_LEN, MODE_SERVO,
};
use deploy::a1::{DriverError, RobotDriver, UdpDriver};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

fn localhost_any() -> SocketAddr {
    "127.0.0.1:0".parse().unwrap()
}

/// A fake robot socket plus a driver connected to it.
fn pair() -> (UdpSocket, UdpDriver) {
    let robot = UdpSocket::bind(localhost_any()).unwrap();
    robot
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let driver = UdpDriver::new(robot.local_addr().unwrap(), localhost_any()).unwrap();
    (robot, driver)
}

fn state_packet(tick: u32) -> [u8; LOW_STATE_LEN] {
    let mut s = LowState {
        level_flag: 0xFF,
        tick,
        ..LowState::default()
    };
    s.motor_state[2].q = -1.5;
    s.motor_state[2].tau_est = 3.25;
    s.foot_force = [10, 20, 30, 40];
    let mut p = [0u8; LOW_STATE_LEN];
    encode_low_state(&s, &mut p);
    p
}

/// Poll `try_recv` until it yields a state or 5 s pass.
fn recv_within(driver: &mut UdpDriver, until: impl Fn(&UdpDriver) -> bool) -> Option<LowState> {
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut last = None;
    while Instant::now() < deadline {
        if let Some(s) = driver.try_recv().unwrap() {
            last = Some(s);
        }
        if last.is_some() && until(driver) {
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    last
}

#[test]
fn command_out_good_state_back_bad_ones_counted() {
    let (robot, mut driver) = pair();
    assert!(driver.try_recv().unwrap().is_none(), "nothing queued yet");

    let mut cmd = LowCmd::init_cmd_data();
    cmd.motor_cmd[1].q = 0.9;
    cmd.motor_cmd[1].dq = 0.0;
    cmd.motor_cmd[1].kp = 20.0;
    cmd.motor_cmd[1].kd = 0.5;
    cmd.motor_cmd[1].tau = 0.65;
    driver.send(&cmd).unwrap();

    let mut buf = [0u8; 2048];
    let (n, from) = robot.recv_from(&mut buf).unwrap();
    assert_eq!(n, LOW_CMD_LEN);
    assert_eq!(from, driver.local_addr().unwrap());
    let got = decode_low_cmd(&buf[..n]).unwrap();
    assert_eq!(got.level_flag, 0xFF);
    assert_eq!(got.motor_cmd[1].mode, MODE_SERVO);
    assert_eq!(got.motor_cmd[1].q, 0.9);
    assert_eq!(got.motor_cmd[1].kp, 20.0);
    assert_eq!(got.motor_cmd[1].kd, 0.5);
    assert_eq!(got.motor_cmd[1].tau, 166.0 / 256.0);
    assert_eq!(got.motor_cmd[0], cmd.motor_cmd[0]);

    // Good state first, then a corrupted one and a short one: the driver must still
    // return the good state and count the other two.
    let good = state_packet(777);
    let mut corrupted = state_packet(778);
    corrupted[300] ^= 0x01;
    robot.send_to(&good, from).unwrap();
    robot.send_to(&corrupted, from).unwrap();
    robot.send_to(&good[..770], from).unwrap();

    let state = recv_within(&mut driver, |d| {
        let s = d.stats();
        s.bad_crc + s.wrong_length >= 2
    })
    .expect("a state");
    assert_eq!(state.tick, 777);
    assert_eq!(state.motor_state[2].q, -1.5);
    assert_eq!(state.motor_state[2].tau_est, 3.25);
    assert_eq!(state.foot_force, [10, 20, 30, 40]);

    let st = driver.stats();
    assert_eq!(st.sent, 1);
    assert_eq!(st.received, 1);
    assert_eq!(st.bad_crc, 1);
    assert_eq!(st.wrong_length, 1);
    assert_eq!(st.io_errors, 0);
    assert!(driver.try_recv().unwrap().is_none());
}

#[test]
fn newest_valid_state_wins_and_long_packets_are_wrong_length() {
    let (robot, mut driver) = pair();
    driver.send(&LowCmd::init_cmd_data()).unwrap();
    let mut buf = [0u8; 2048];
    let (_, from) = robot.recv_from(&mut buf).unwrap();

    let mut long = state_packet(5).to_vec();
    long.push(0);
    for tick in 1..=4 {
        robot.send_to(&state_packet(tick), from).unwrap();
    }
    robot.send_to(&long, from).unwrap();
    robot.send_to(&[0u8; 3000], from).unwrap();

    let state = recv_within(&mut driver, |d| {
        let s = d.stats();
        s.received == 4 && s.wrong_length == 2
    })
    .expect("a state");
    assert_eq!(state.tick, 4);
    let st = driver.stats();
    assert_eq!((st.received, st.wrong_length, st.bad_crc), (4, 2, 0));
}

#[test]
fn datagrams_from_other_peers_are_ignored() {
    let (robot, mut driver) = pair();
    driver.send(&LowCmd::init_cmd_data()).unwrap();
    let mut buf = [0u8; 2048];
    let (_, from) = robot.recv_from(&mut buf).unwrap();

    let stranger = UdpSocket::bind(localhost_any()).unwrap();
    stranger.send_to(&state_packet(99), from).unwrap();
    robot.send_to(&state_packet(1), from).unwrap();
    let state = recv_within(&mut driver, |_| true).expect("a state");
    assert_eq!(state.tick, 1);
    std::thread::sleep(Duration::from_millis(20));
    assert!(driver.try_recv().unwrap().is_none());
    assert_eq!(driver.stats().received, 1);
}

#[test]
fn invalid_command_is_refused_and_not_sent() {
    let (robot, mut driver) = pair();
    let mut cmd = LowCmd::init_cmd_data();
    cmd.motor_cmd[5].tau = 200.0;
    assert!(matches!(driver.send(&cmd), Err(DriverError::Rejected(_))));
    let st = driver.stats();
    assert_eq!((st.sent, st.rejected), (0, 1));

    robot
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let mut buf = [0u8; 2048];
    assert!(robot.recv_from(&mut buf).is_err(), "nothing must arrive");
}

#[test]
fn absent_robot_is_not_fatal() {
    // Reserve a port, then close it so nobody listens there.
    let gone = UdpSocket::bind(localhost_any()).unwrap();
    let addr = gone.local_addr().unwrap();
    drop(gone);
    let mut driver = UdpDriver::new(addr, localhost_any()).unwrap();
    for _ in 0..3 {
        // The send itself may or may not report the ICMP error of the previous one.
        let _ = driver.send(&LowCmd::init_cmd_data());
        std::thread::sleep(Duration::from_millis(5));
        assert!(driver.try_recv().unwrap().is_none());
    }
}

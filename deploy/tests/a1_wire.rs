//! Wire-format tests of the A1 low-level codec against the numbers of
//! `shared/facts/unitree_a1_lowlevel_udp.md` (offsets are written out here from the
//! sheet's tables, independently of the encoder's own layout).

use deploy::a1::crc::crc32_words_bitwise;
use deploy::a1::wire::*;
use proptest::prelude::*;

/// Sheet §4 table: per joint (record, q, dq, tau, Kp, Kd) absolute offsets in LowCmd.
const CMD_OFFSETS: [(usize, usize, usize, usize, usize, usize); 12] = [
    (10, 11, 15, 19, 21, 23),
    (37, 38, 42, 46, 48, 50),
    (64, 65, 69, 73, 75, 77),
    (91, 92, 96, 100, 102, 104),
    (118, 119, 123, 127, 129, 131),
    (145, 146, 150, 154, 156, 158),
    (172, 173, 177, 181, 183, 185),
    (199, 200, 204, 208, 210, 212),
    (226, 227, 231, 235, 237, 239),
    (253, 254, 258, 262, 264, 266),
    (280, 281, 285, 289, 291, 293),
    (307, 308, 312, 316, 318, 320),
];

/// Sheet §5 table: per joint (record, q, dq, tauEst) absolute offsets in LowState.
const STATE_OFFSETS: [(usize, usize, usize, usize); 12] = [
    (63, 64, 68, 74),
    (95, 96, 100, 106),
    (127, 128, 132, 138),
    (159, 160, 164, 170),
    (191, 192, 196, 202),
    (223, 224, 228, 234),
    (255, 256, 260, 266),
    (287, 288, 292, 298),
    (319, 320, 324, 330),
    (351, 352, 356, 362),
    (383, 384, 388, 394),
    (415, 416, 420, 426),
];

fn f32_at(p: &[u8], o: usize) -> f32 {
    f32::from_le_bytes(p[o..o + 4].try_into().unwrap())
}
fn i16_at(p: &[u8], o: usize) -> i16 {
    i16::from_le_bytes(p[o..o + 2].try_into().unwrap())
}
fn u32_at(p: &[u8], o: usize) -> u32 {
    u32::from_le_bytes(p[o..o + 4].try_into().unwrap())
}

fn encode_cmd(cmd: &LowCmd) -> [u8; LOW_CMD_LEN] {
    let mut p = [0u8; LOW_CMD_LEN];
    encode_low_cmd(cmd, &mut p);
    p
}

fn encode_state(s: &LowState) -> [u8; LOW_STATE_LEN] {
    let mut p = [0u8; LOW_STATE_LEN];
    encode_low_state(s, &mut p);
    p
}

/// Independent statement of the sheet's conversion: ×scale, truncate toward zero,
/// low 16 bits (with 0 for NaN / beyond ±2³¹, the x86 library's result).
fn sheet_fixed(x: f32, scale: f64) -> i16 {
    let v = x as f64 * scale;
    if v.is_nan() || v.abs() >= 2_147_483_648.0 {
        return 0;
    }
    (v.trunc() as i64).rem_euclid(65536) as u16 as i16
}

#[test]
fn low_cmd_motor_offsets_match_sheet() {
    for (j, &(rec, q, dq, tau, kp, kd)) in CMD_OFFSETS.iter().enumerate() {
        let mut cmd = LowCmd::init_cmd_data();
        let jf = j as f32;
        cmd.motor_cmd[j] = MotorCmd {
            mode: 0x5A,
            q: 1.25 + jf,
            dq: -3.5 - jf,
            tau: 10.0 + jf / 256.0,
            kp: 100.0 + jf / 32.0,
            kd: 3.0 + jf / 16.0,
            reserve: [0xA1A2_A3A4, 0xB1B2_B3B4, 0xC1C2_C3C4],
        };
        let p = encode_cmd(&cmd);
        assert_eq!(p[rec], 0x5A, "{j} mode");
        assert_eq!(f32_at(&p, q), 1.25 + jf, "{j} q");
        assert_eq!(f32_at(&p, dq), -3.5 - jf, "{j} dq");
        assert_eq!(i16_at(&p, tau), 2560 + j as i16, "{j} tau");
        assert_eq!(i16_at(&p, kp), 3200 + j as i16, "{j} kp");
        assert_eq!(i16_at(&p, kd), 48 + j as i16, "{j} kd");
        assert_eq!(u32_at(&p, rec + 15), 0xA1A2_A3A4, "{j} reserve0");
        assert_eq!(u32_at(&p, rec + 23), 0xC1C2_C3C4, "{j} reserve2");
        // The neighbouring records are untouched InitCmdData records.
        if j > 0 {
            assert_eq!(p[rec - 27], 0x0A);
        }
        assert_eq!(p[rec + 27], 0x0A);
    }
}

#[test]
fn low_cmd_spot_offsets() {
    let mut cmd = LowCmd::default();
    cmd.motor_cmd[0].kp = 20.0; // FR_hip Kp at 21
    cmd.motor_cmd[11].kd = 0.5; // RL_calf Kd at 320
    let p = encode_cmd(&cmd);
    assert_eq!(&p[21..23], &640i16.to_le_bytes());
    assert_eq!(&p[320..322], &8i16.to_le_bytes());
}

#[test]
fn low_cmd_header_and_tail_offsets() {
    let mut cmd = LowCmd {
        level_flag: 0xFF,
        comm_version: 0x0102,
        robot_id: 0x0304,
        sn: 0x0506_0708,
        band_width: 0x09,
        reserve: 0xDEAD_BEEF,
        ..LowCmd::default()
    };
    cmd.led[0] = Led { r: 1, g: 2, b: 3 };
    cmd.led[3] = Led { r: 7, g: 8, b: 9 };
    cmd.wireless_remote[0] = 0x55;
    cmd.wireless_remote[39] = 0x66;
    let p = encode_cmd(&cmd);
    assert_eq!(
        &p[0..10],
        &[0xFF, 0x02, 0x01, 0x04, 0x03, 0x08, 0x07, 0x06, 0x05, 0x09]
    );
    assert_eq!(&p[550..553], &[1, 2, 3]);
    assert_eq!(&p[559..562], &[7, 8, 9]);
    assert_eq!(p[562], 0x55);
    assert_eq!(p[601], 0x66);
    assert_eq!(u32_at(&p, 602), 0xDEAD_BEEF);
    assert_eq!(u32_at(&p, 606), crc32_words_bitwise(&p[..604]));
}

#[test]
fn low_state_motor_offsets_match_sheet() {
    for (j, &(rec, q, dq, tau_est)) in STATE_OFFSETS.iter().enumerate() {
        let jf = j as f32;
        let mut p = [0u8; LOW_STATE_LEN];
        p[rec] = 0x0A;
        p[q..q + 4].copy_from_slice(&(0.5 + jf).to_le_bytes());
        p[dq..dq + 4].copy_from_slice(&(-7.0 - jf).to_le_bytes());
        p[rec + 9..rec + 11].copy_from_slice(&(-300i16 - j as i16).to_le_bytes()); // ddq
        p[tau_est..tau_est + 2].copy_from_slice(&(-(5 * 256) - j as i16).to_le_bytes());
        p[rec + 13..rec + 17].copy_from_slice(&(11.0 + jf).to_le_bytes()); // q_raw
        p[rec + 17..rec + 21].copy_from_slice(&(12.0 + jf).to_le_bytes()); // dq_raw
        p[rec + 21..rec + 23].copy_from_slice(&(40i16 + j as i16).to_le_bytes()); // ddq_raw
        p[rec + 23] = (-(j as i8) - 3) as u8; // temperature
        p[rec + 24..rec + 28].copy_from_slice(&0x1122_3344u32.to_le_bytes());
        p[rec + 28..rec + 32].copy_from_slice(&0x5566_7788u32.to_le_bytes());
        let crc = crc32_words_bitwise(&p[..764]);
        p[767..].copy_from_slice(&crc.to_le_bytes());

        let s = decode_low_state(&p).unwrap();
        let m = s.motor_state[j];
        assert_eq!(m.mode, 0x0A);
        assert_eq!(m.q, 0.5 + jf);
        assert_eq!(m.dq, -7.0 - jf);
        assert_eq!(m.ddq, -300.0 - jf);
        assert_eq!(m.tau_est, -5.0 - jf / 256.0);
        assert_eq!(m.q_raw, 11.0 + jf);
        assert_eq!(m.dq_raw, 12.0 + jf);
        assert_eq!(m.ddq_raw, 40.0 + jf);
        assert_eq!(m.temperature, -(j as i8) - 3);
        assert_eq!(m.reserve, [0x1122_3344, 0x5566_7788]);
        for (k, other) in s.motor_state.iter().enumerate() {
            if k != j {
                assert_eq!(*other, MotorState::default(), "record {k} disturbed by {j}");
            }
        }
        // And the encoder puts them back at the same bytes.
        assert_eq!(encode_state(&s), p);
    }
}

#[test]
fn low_state_spot_offsets() {
    let mut s = LowState::default();
    s.motor_state[0].q = 0.123; // FR_hip q at 64
    s.motor_state[11].tau_est = -2.5; // RL_calf tauEst at 426
    let p = encode_state(&s);
    assert_eq!(f32_at(&p, 64), 0.123);
    assert_eq!(i16_at(&p, 426), -640);
}

#[test]
fn low_state_header_imu_feet_tail_offsets() {
    let mut p = [0u8; LOW_STATE_LEN];
    p[..10].copy_from_slice(&[0xFF, 0x02, 0x01, 0x04, 0x03, 0x08, 0x07, 0x06, 0x05, 0x09]);
    let floats: [f32; 13] = [
        1.0, 0.1, 0.2, 0.3, 4.0, 5.0, 6.0, 7.0, 8.0, 9.81, 0.01, 0.02, 0.03,
    ];
    for (k, v) in floats.iter().enumerate() {
        p[10 + 4 * k..14 + 4 * k].copy_from_slice(&v.to_le_bytes());
    }
    p[62] = (-12i8) as u8;
    for leg in 0..4 {
        let o = 703 + 2 * leg;
        p[o..o + 2].copy_from_slice(&(100 + leg as i16).to_le_bytes());
        let o = 711 + 2 * leg;
        p[o..o + 2].copy_from_slice(&(-200 - leg as i16).to_le_bytes());
    }
    p[719..723].copy_from_slice(&123_456_789u32.to_le_bytes());
    p[723] = 0xAB;
    p[762] = 0xCD;
    p[763..767].copy_from_slice(&0x0BAD_F00Du32.to_le_bytes());
    let crc = crc32_words_bitwise(&p[..764]);
    p[767..].copy_from_slice(&crc.to_le_bytes());

    let s = decode_low_state(&p).unwrap();
    assert_eq!(
        (s.level_flag, s.comm_version, s.robot_id, s.sn, s.band_width),
        (0xFF, 0x0102, 0x0304, 0x0506_0708, 0x09)
    );
    assert_eq!(s.imu.quaternion, [1.0, 0.1, 0.2, 0.3]);
    assert_eq!(s.imu.gyroscope, [4.0, 5.0, 6.0]);
    assert_eq!(s.imu.accelerometer, [7.0, 8.0, 9.81]);
    assert_eq!(s.imu.rpy, [0.01, 0.02, 0.03]);
    assert_eq!(s.imu.temperature, -12);
    assert_eq!(s.foot_force, [100, 101, 102, 103]);
    assert_eq!(s.foot_force_est, [-200, -201, -202, -203]);
    assert_eq!(s.tick, 123_456_789);
    assert_eq!(s.wireless_remote[0], 0xAB);
    assert_eq!(s.wireless_remote[39], 0xCD);
    assert_eq!(s.reserve, 0x0BAD_F00D);
    assert_eq!(s.crc, crc);
    assert_eq!(encode_state(&s), p);
}

#[test]
fn fixed_point_truncation_examples() {
    let mut cmd = LowCmd::default();
    cmd.motor_cmd[0].kp = 20.0;
    cmd.motor_cmd[0].kd = 0.8;
    cmd.motor_cmd[1].kd = 0.5;
    cmd.motor_cmd[2].tau = -0.65;
    let p = encode_cmd(&cmd);
    assert_eq!(i16_at(&p, 21), 640);
    assert_eq!(i16_at(&p, 23), 12);
    assert_eq!(i16_at(&p, 50), 8);
    assert_eq!(i16_at(&p, 73), -166); // −0.65·256 = −166.4 → −166 (toward zero)
    let back = decode_low_cmd(&p).unwrap();
    assert_eq!(back.motor_cmd[0].kp, 20.0);
    assert_eq!(back.motor_cmd[0].kd, 0.75);
    assert_eq!(back.motor_cmd[1].kd, 0.5);
    assert_eq!(back.motor_cmd[2].tau, -166.0 / 256.0);
}

#[test]
fn out_of_range_gains_wrap_in_encoder_but_fail_validation() {
    let mut cmd = LowCmd::init_cmd_data();
    cmd.motor_cmd[4].kp = 1100.0; // 35200 → wraps to −30336
    let p = encode_cmd(&cmd);
    assert_eq!(i16_at(&p, 129), (35200i32 - 65536) as i16);
    assert!(matches!(
        cmd.validate(),
        Err(WireError::OutOfRange {
            motor: 4,
            field: CmdField::Kp,
            ..
        })
    ));
}

#[test]
fn init_cmd_data_wire_crc() {
    let p = encode_cmd(&LowCmd::init_cmd_data());
    assert_eq!(&p[606..610], &[0x2F, 0x69, 0x59, 0x13]);
    let back = decode_low_cmd(&p).unwrap();
    assert_eq!(back.crc, 0x1359_692F);
    assert_eq!(LowCmd { crc: 0, ..back }, LowCmd::init_cmd_data());
}

#[test]
fn corrupted_byte_is_bad_crc() {
    let mut s = LowState {
        tick: 42,
        ..LowState::default()
    };
    s.motor_state[3].q = 0.7;
    let good = encode_state(&s);
    // Every covered byte (0..764) and every CRC byte (767..771) is detected.
    for i in (0..764).chain(767..771) {
        let mut p = good;
        p[i] ^= 0x10;
        assert!(
            matches!(decode_low_state(&p), Err(WireError::BadCrc { .. })),
            "byte {i}"
        );
    }
    // Bytes 764..767 are not covered by the SDK's CRC (sheet §7).
    let mut p = good;
    p[765] ^= 0xFF;
    assert!(decode_low_state(&p).is_ok());

    let cmd = encode_cmd(&LowCmd::init_cmd_data());
    let mut p = cmd;
    p[300] ^= 1;
    assert!(matches!(decode_low_cmd(&p), Err(WireError::BadCrc { .. })));
}

#[test]
fn wrong_lengths() {
    let good = encode_state(&LowState::default());
    let short = &good[..770];
    let mut long = good.to_vec();
    long.push(0);
    assert_eq!(
        decode_low_state(short),
        Err(WireError::WrongLength {
            expected: 771,
            got: 770
        })
    );
    assert_eq!(
        decode_low_state(&long),
        Err(WireError::WrongLength {
            expected: 771,
            got: 772
        })
    );
    assert!(matches!(
        decode_low_state(&[]),
        Err(WireError::WrongLength { got: 0, .. })
    ));
    let cmd = encode_cmd(&LowCmd::default());
    assert!(matches!(
        decode_low_cmd(&cmd[..609]),
        Err(WireError::WrongLength {
            expected: 610,
            got: 609
        })
    ));
    // A LowCmd is not a LowState.
    assert!(matches!(
        decode_low_state(&cmd),
        Err(WireError::WrongLength { got: 610, .. })
    ));
}

// ---------------------------------------------------------------- property tests

fn finite_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        -50.0f32..50.0,
        prop::num::f32::POSITIVE
            | prop::num::f32::NEGATIVE
            | prop::num::f32::NORMAL
            | prop::num::f32::SUBNORMAL
            | prop::num::f32::ZERO,
    ]
}

/// Values that mostly lie in (and slightly beyond) the wire range of a scale.
fn fixed_f32(max: f32) -> impl Strategy<Value = f32> {
    prop_oneof![
        4 => -max..max,
        1 => -4.0 * max..4.0 * max,
        1 => finite_f32(),
    ]
}

fn arb_u8_40() -> impl Strategy<Value = [u8; 40]> {
    prop::collection::vec(any::<u8>(), 40).prop_map(|v| {
        let mut a = [0u8; 40];
        a.copy_from_slice(&v);
        a
    })
}

fn arb_motor_cmd() -> impl Strategy<Value = MotorCmd> {
    (
        any::<u8>(),
        finite_f32(),
        finite_f32(),
        fixed_f32(128.0),
        fixed_f32(1024.0),
        fixed_f32(2048.0),
        any::<[u32; 3]>(),
    )
        .prop_map(|(mode, q, dq, tau, kp, kd, reserve)| MotorCmd {
            mode,
            q,
            dq,
            tau,
            kp,
            kd,
            reserve,
        })
}

fn arb_low_cmd() -> impl Strategy<Value = LowCmd> {
    (
        (
            any::<u8>(),
            any::<u16>(),
            any::<u16>(),
            any::<u32>(),
            any::<u8>(),
        ),
        prop::array::uniform20(arb_motor_cmd()),
        any::<[(u8, u8, u8); 4]>(),
        arb_u8_40(),
        any::<u32>(),
        any::<u32>(),
    )
        .prop_map(
            |((lf, cv, rid, sn, bw), motor_cmd, led, wr, reserve, crc)| LowCmd {
                level_flag: lf,
                comm_version: cv,
                robot_id: rid,
                sn,
                band_width: bw,
                motor_cmd,
                led: led.map(|(r, g, b)| Led { r, g, b }),
                wireless_remote: wr,
                reserve,
                crc,
            },
        )
}

fn arb_motor_state() -> impl Strategy<Value = MotorState> {
    (
        (any::<u8>(), finite_f32(), finite_f32(), fixed_f32(32768.0)),
        (
            fixed_f32(128.0),
            finite_f32(),
            finite_f32(),
            fixed_f32(32768.0),
        ),
        (any::<i8>(), any::<[u32; 2]>()),
    )
        .prop_map(
            |((mode, q, dq, ddq), (tau_est, q_raw, dq_raw, ddq_raw), (temperature, reserve))| {
                MotorState {
                    mode,
                    q,
                    dq,
                    ddq,
                    tau_est,
                    q_raw,
                    dq_raw,
                    ddq_raw,
                    temperature,
                    reserve,
                }
            },
        )
}

fn arb_low_state() -> impl Strategy<Value = LowState> {
    (
        (
            any::<u8>(),
            any::<u16>(),
            any::<u16>(),
            any::<u32>(),
            any::<u8>(),
        ),
        (
            prop::array::uniform4(finite_f32()),
            prop::array::uniform3(finite_f32()),
            prop::array::uniform3(finite_f32()),
            prop::array::uniform3(finite_f32()),
            any::<i8>(),
        ),
        prop::array::uniform20(arb_motor_state()),
        (any::<[i16; 4]>(), any::<[i16; 4]>(), any::<u32>()),
        (arb_u8_40(), any::<u32>(), any::<u32>()),
    )
        .prop_map(
            |(
                (lf, cv, rid, sn, bw),
                (quaternion, gyroscope, accelerometer, rpy, temperature),
                motor_state,
                (foot_force, foot_force_est, tick),
                (wireless_remote, reserve, crc),
            )| LowState {
                level_flag: lf,
                comm_version: cv,
                robot_id: rid,
                sn,
                band_width: bw,
                imu: Imu {
                    quaternion,
                    gyroscope,
                    accelerometer,
                    rpy,
                    temperature,
                },
                motor_state,
                foot_force,
                foot_force_est,
                tick,
                wireless_remote,
                reserve,
                crc,
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn low_cmd_round_trip(cmd in arb_low_cmd()) {
        let p = encode_cmd(&cmd);
        prop_assert_eq!(u32_at(&p, 606), crc32_words_bitwise(&p[..604]));
        let back = decode_low_cmd(&p).unwrap();
        prop_assert_eq!(back.crc, u32_at(&p, 606));
        prop_assert_eq!(
            (back.level_flag, back.comm_version, back.robot_id, back.sn, back.band_width),
            (cmd.level_flag, cmd.comm_version, cmd.robot_id, cmd.sn, cmd.band_width)
        );
        for (a, b) in cmd.motor_cmd.iter().zip(&back.motor_cmd) {
            prop_assert_eq!(b.mode, a.mode);
            prop_assert_eq!(b.q.to_bits(), a.q.to_bits());
            prop_assert_eq!(b.dq.to_bits(), a.dq.to_bits());
            prop_assert_eq!(b.tau, sheet_fixed(a.tau, 256.0) as f32 / 256.0);
            prop_assert_eq!(b.kp, sheet_fixed(a.kp, 32.0) as f32 / 32.0);
            prop_assert_eq!(b.kd, sheet_fixed(a.kd, 16.0) as f32 / 16.0);
            prop_assert_eq!(b.reserve, a.reserve);
            // Validation passes exactly when the conversion does not wrap, for
            // non-negative gains.
            if a.validate(0).is_ok() {
                prop_assert!((b.tau - a.tau).abs() < 1.0 / 256.0);
                prop_assert!((b.kp - a.kp).abs() < 1.0 / 32.0);
                prop_assert!((b.kd - a.kd).abs() < 1.0 / 16.0);
            }
        }
        prop_assert_eq!(back.led, cmd.led);
        prop_assert_eq!(back.wireless_remote, cmd.wireless_remote);
        prop_assert_eq!(back.reserve, cmd.reserve);
        // Re-encoding the decoded command gives the same bytes.
        prop_assert_eq!(encode_cmd(&back), p);
    }

    #[test]
    fn low_state_round_trip(s in arb_low_state()) {
        let p = encode_state(&s);
        let back = decode_low_state(&p).unwrap();
        prop_assert_eq!(back.crc, crc32_words_bitwise(&p[..764]));
        for (a, b) in s.motor_state.iter().zip(&back.motor_state) {
            prop_assert_eq!(b.mode, a.mode);
            prop_assert_eq!(b.q.to_bits(), a.q.to_bits());
            prop_assert_eq!(b.dq.to_bits(), a.dq.to_bits());
            prop_assert_eq!(b.q_raw.to_bits(), a.q_raw.to_bits());
            prop_assert_eq!(b.dq_raw.to_bits(), a.dq_raw.to_bits());
            prop_assert_eq!(b.ddq, sheet_fixed(a.ddq, 1.0) as f32);
            prop_assert_eq!(b.ddq_raw, sheet_fixed(a.ddq_raw, 1.0) as f32);
            prop_assert_eq!(b.tau_est, sheet_fixed(a.tau_est, 256.0) as f32 / 256.0);
            prop_assert_eq!(b.temperature, a.temperature);
            prop_assert_eq!(b.reserve, a.reserve);
        }
        let expected = LowState { motor_state: back.motor_state, crc: back.crc, ..s };
        prop_assert_eq!(back, expected);
        prop_assert_eq!(encode_state(&back), p);
    }

    #[test]
    fn decoders_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..1600)) {
        let _ = decode_low_state(&bytes);
        let _ = decode_low_cmd(&bytes);
    }

    #[test]
    fn decoders_never_panic_at_exact_length(
        state in prop::collection::vec(any::<u8>(), LOW_STATE_LEN),
        cmd in prop::collection::vec(any::<u8>(), LOW_CMD_LEN),
    ) {
        // Random bytes almost never carry a valid CRC; fix it up so the field
        // parsers themselves run on arbitrary contents (NaNs, any bit pattern).
        let mut state = state;
        let crc = crc32_words_bitwise(&state[..764]);
        state[767..].copy_from_slice(&crc.to_le_bytes());
        let s = decode_low_state(&state).unwrap();
        let mut again = [0u8; LOW_STATE_LEN];
        encode_low_state(&s, &mut again);
        // Floats are copied bit for bit and the i16-carried values (ddq, tauEst,
        // ddq_raw) come back exactly, so re-encoding reproduces every byte.
        prop_assert_eq!(&again[..], &state[..]);

        let mut cmd = cmd;
        let crc = crc32_words_bitwise(&cmd[..604]);
        cmd[606..].copy_from_slice(&crc.to_le_bytes());
        let c = decode_low_cmd(&cmd).unwrap();
        let mut again = [0u8; LOW_CMD_LEN];
        encode_low_cmd(&c, &mut again);
        prop_assert_eq!(&again[..], &cmd[..]);
    }
}

//! The Unitree A1 low-level UDP **wire** packets (unitree_legged_sdk v3.2–3.3.4):
//! the 610-byte `LowCmd` the PC sends to the motor controller and the 771-byte
//! `LowState` it answers with, as laid out in `shared/facts/unitree_a1_lowlevel_udp.md`
//! §4–§5 (not the 730/891-byte in-memory C structs of `comm.h`).
//!
//! [`LowCmd`] and [`LowState`] hold the decoded fields in SI units, like the SDK's
//! in-memory structs. The codec is faithful to the SDK library:
//! - little-endian everywhere, floats are IEEE-754 binary32 copied bit for bit;
//! - motor-command `tau`, `Kp`, `Kd` go on the wire as i16 of value × 256 / 32 / 16,
//!   truncated toward zero, **low 16 bits stored** (out-of-range values wrap, no
//!   saturation); motor-state `tauEst` is i16 × 1/256, `ddq`/`ddq_raw` are unscaled i16;
//! - the CRC ([`super::crc`]) covers ⌊N/4⌋ − 1 words and sits in the last 4 bytes.
//!
//! Because the encoder wraps like the SDK, range checking is separate:
//! [`MotorCmd::validate`] / [`LowCmd::validate`] report values that would not survive
//! the fixed-point conversion, and the drivers refuse to send such a command.
//!
//! Both directions are provided for both packets: the PC side uses [`encode_low_cmd`]
//! and [`decode_low_state`]; a simulated A1 serving the protocol from the robot side
//! uses [`decode_low_cmd`] and [`encode_low_state`]. Decoding never panics.

use super::crc::packet_crc;
use thiserror::Error;

/// `levelFlag` for low-level (joint) control.
pub const LOWLEVEL: u8 = 0xFF;
/// `levelFlag` for high-level (sport mode) control.
pub const HIGHLEVEL: u8 = 0x00;
/// Wire length of a LowCmd packet (PC → robot).
pub const LOW_CMD_LEN: usize = 610;
/// Wire length of a LowState packet (robot → PC).
pub const LOW_STATE_LEN: usize = 771;
/// Motor slots in every packet; only the first 12 ([`crate::NUM_JOINTS`]) are used.
pub const NUM_MOTOR_SLOTS: usize = 20;

/// Position sentinel: `q = POS_STOP_F` switches the motor's position loop off
/// (bits 0x4EFFD2B9).
pub const POS_STOP_F: f32 = 2.146e9;
/// Velocity sentinel: `dq = VEL_STOP_F` switches the motor's velocity loop off
/// (bits 0x467A0000).
pub const VEL_STOP_F: f32 = 16000.0;

/// Motor mode: closed-loop servo (FOC).
pub const MODE_SERVO: u8 = 0x0A;
/// Motor mode: stop / idle.
pub const MODE_IDLE: u8 = 0x00;

/// Fixed-point scale of motor-command `tau` (and motor-state `tauEst`).
pub const TAU_SCALE: f32 = 256.0;
/// Fixed-point scale of motor-command `Kp`.
pub const KP_SCALE: f32 = 32.0;
/// Fixed-point scale of motor-command `Kd`.
pub const KD_SCALE: f32 = 16.0;

/// Largest |tau| (N·m) whose wire value does not wrap (negative side: −128 exactly).
pub const TAU_MAX: f32 = i16::MAX as f32 / TAU_SCALE;
/// Largest Kp (N·m/rad) whose wire value does not wrap.
pub const KP_MAX: f32 = i16::MAX as f32 / KP_SCALE;
/// Largest Kd (N·m·s/rad) whose wire value does not wrap.
pub const KD_MAX: f32 = i16::MAX as f32 / KD_SCALE;

const MOTOR_CMD_LEN: usize = 27;
const MOTOR_STATE_LEN: usize = 32;

/// A motor-command field, for error reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CmdField {
    /// Desired angle.
    Q,
    /// Desired velocity.
    Dq,
    /// Feed-forward torque.
    Tau,
    /// Position gain.
    Kp,
    /// Velocity gain.
    Kd,
}

/// Errors of the wire codec.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum WireError {
    /// The datagram does not have the packet's exact length.
    #[error("wrong packet length: expected {expected} bytes, got {got}")]
    WrongLength {
        /// Required length.
        expected: usize,
        /// Received length.
        got: usize,
    },
    /// The CRC stored in the last 4 bytes does not match the contents.
    #[error("bad CRC: computed {computed:#010x}, stored {stored:#010x}")]
    BadCrc {
        /// CRC computed over the covered bytes.
        computed: u32,
        /// CRC found in the packet.
        stored: u32,
    },
    /// A command value is not finite, negative where it must not be, or would wrap in
    /// the fixed-point conversion.
    #[error("motor {motor}: {field:?} = {value} is outside the representable wire range")]
    OutOfRange {
        /// Motor slot 0..20.
        motor: usize,
        /// Offending field.
        field: CmdField,
        /// Offending value.
        value: f32,
    },
}

/// Convert to the SDK's fixed point: `value × scale` truncated toward zero to a 32-bit
/// integer, of which the low 16 bits are kept (wraps, no saturation).
///
/// NaN and values whose scaled magnitude reaches 2³¹ give 0: that is what the x86-64
/// library does (`cvttss2si` yields 0x8000_0000, whose low 16 bits are 0).
/// [`MotorCmd::validate`] rejects all such inputs before a driver sends them.
#[inline]
pub fn to_fixed(value: f32, scale: f32) -> i16 {
    let v = value * scale;
    if v.is_nan() || !(-2_147_483_648.0..2_147_483_648.0).contains(&v) {
        return 0;
    }
    (v as i32) as i16
}

/// Convert a fixed-point wire value back to SI units.
#[inline]
pub fn from_fixed(raw: i16, scale: f32) -> f32 {
    raw as f32 / scale
}

/// One motor command (in-memory form, SI units).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorCmd {
    /// [`MODE_SERVO`] or [`MODE_IDLE`].
    pub mode: u8,
    /// Desired joint angle (rad), or [`POS_STOP_F`].
    pub q: f32,
    /// Desired joint velocity (rad/s), or [`VEL_STOP_F`].
    pub dq: f32,
    /// Feed-forward torque (N·m); resolution 1/256 on the wire.
    pub tau: f32,
    /// Position gain (N·m/rad); resolution 1/32 on the wire.
    pub kp: f32,
    /// Velocity gain (N·m·s/rad); resolution 1/16 on the wire.
    pub kd: f32,
    /// Reserved, copied unchanged.
    pub reserve: [u32; 3],
}

impl MotorCmd {
    /// The record `UDP::InitCmdData` writes: servo mode, both loops off, no torque.
    pub const fn init() -> Self {
        Self {
            mode: MODE_SERVO,
            q: POS_STOP_F,
            dq: VEL_STOP_F,
            tau: 0.0,
            kp: 0.0,
            kd: 0.0,
            reserve: [0; 3],
        }
    }

    /// Check that the command survives the wire encoding unchanged up to resolution:
    /// `q`, `dq` finite; `tau` finite with a non-wrapping wire value; `kp`, `kd` finite,
    /// non-negative and non-wrapping. `motor` is only used in the error.
    pub fn validate(&self, motor: usize) -> Result<(), WireError> {
        let err = |field, value| WireError::OutOfRange {
            motor,
            field,
            value,
        };
        if !self.q.is_finite() {
            return Err(err(CmdField::Q, self.q));
        }
        if !self.dq.is_finite() {
            return Err(err(CmdField::Dq, self.dq));
        }
        if !fits_i16(self.tau, TAU_SCALE) {
            return Err(err(CmdField::Tau, self.tau));
        }
        if self.kp < 0.0 || !fits_i16(self.kp, KP_SCALE) {
            return Err(err(CmdField::Kp, self.kp));
        }
        if self.kd < 0.0 || !fits_i16(self.kd, KD_SCALE) {
            return Err(err(CmdField::Kd, self.kd));
        }
        Ok(())
    }
}

/// True if `value × scale`, truncated toward zero, is an i16 (no wrap).
fn fits_i16(value: f32, scale: f32) -> bool {
    let v = value * scale;
    v.is_finite() && v.trunc() >= i16::MIN as f32 && v.trunc() <= i16::MAX as f32
}

/// One foot LED colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Led {
    /// Red 0–255.
    pub r: u8,
    /// Green 0–255.
    pub g: u8,
    /// Blue 0–255.
    pub b: u8,
}

/// Decoded low-level command (PC → robot).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowCmd {
    /// [`LOWLEVEL`] for joint control.
    pub level_flag: u8,
    /// Left 0 by the SDK.
    pub comm_version: u16,
    /// Left 0 by the SDK.
    pub robot_id: u16,
    /// Serial number; left 0 by the SDK.
    pub sn: u32,
    /// Left 0 by the SDK.
    pub band_width: u8,
    /// Motor commands in SDK joint order ([`crate::JOINT_NAMES`]); slots 12..20 unused.
    pub motor_cmd: [MotorCmd; NUM_MOTOR_SLOTS],
    /// Foot LEDs.
    pub led: [Led; 4],
    /// Joystick bytes, normally zero from the PC.
    pub wireless_remote: [u8; 40],
    /// Reserved.
    pub reserve: u32,
    /// CRC: ignored by [`encode_low_cmd`] (which computes it), filled by
    /// [`decode_low_cmd`].
    pub crc: u32,
}

impl Default for LowCmd {
    /// All zero.
    fn default() -> Self {
        Self {
            level_flag: 0,
            comm_version: 0,
            robot_id: 0,
            sn: 0,
            band_width: 0,
            motor_cmd: [MotorCmd::default(); NUM_MOTOR_SLOTS],
            led: [Led::default(); 4],
            wireless_remote: [0; 40],
            reserve: 0,
            crc: 0,
        }
    }
}

impl LowCmd {
    /// The command `UDP::InitCmdData` leaves for a low-level UDP: levelFlag 0xFF, all 20
    /// motors [`MotorCmd::init`], everything else 0.
    pub fn init_cmd_data() -> Self {
        Self {
            level_flag: LOWLEVEL,
            motor_cmd: [MotorCmd::init(); NUM_MOTOR_SLOTS],
            ..Self::default()
        }
    }

    /// [`MotorCmd::validate`] for all 20 slots; the first offending one is reported.
    pub fn validate(&self) -> Result<(), WireError> {
        self.motor_cmd
            .iter()
            .enumerate()
            .try_for_each(|(i, m)| m.validate(i))
    }
}

/// Decoded IMU block of a LowState.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Imu {
    /// Orientation quaternion, order (w, x, y, z).
    pub quaternion: [f32; 4],
    /// Angular velocity (rad/s), body frame.
    pub gyroscope: [f32; 3],
    /// Acceleration (m/s²), raw.
    pub accelerometer: [f32; 3],
    /// Roll, pitch, yaw (rad).
    pub rpy: [f32; 3],
    /// Temperature (°C).
    pub temperature: i8,
}

/// One decoded motor state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorState {
    /// Current motor mode.
    pub mode: u8,
    /// Joint angle (rad).
    pub q: f32,
    /// Joint velocity (rad/s).
    pub dq: f32,
    /// Joint acceleration: an unscaled i16 on the wire (units undocumented).
    pub ddq: f32,
    /// Estimated torque (N·m); i16 × 1/256 on the wire.
    pub tau_est: f32,
    /// Raw joint angle.
    pub q_raw: f32,
    /// Raw joint velocity.
    pub dq_raw: f32,
    /// Raw acceleration: an unscaled i16 on the wire.
    pub ddq_raw: f32,
    /// Motor temperature (°C).
    pub temperature: i8,
    /// Reserved.
    pub reserve: [u32; 2],
}

/// Decoded low-level state (robot → PC).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowState {
    /// Level flag.
    pub level_flag: u8,
    /// Communication version.
    pub comm_version: u16,
    /// Robot id.
    pub robot_id: u16,
    /// Serial number.
    pub sn: u32,
    /// Band width.
    pub band_width: u8,
    /// IMU readings.
    pub imu: Imu,
    /// Motor states in SDK joint order; slots 12..20 unused.
    pub motor_state: [MotorState; NUM_MOTOR_SLOTS],
    /// Raw foot force sensors, order FR, FL, RR, RL (units undocumented).
    pub foot_force: [i16; 4],
    /// Bytes 711–718, presumably the foot force estimate; the SDK discards them.
    pub foot_force_est: [i16; 4],
    /// Motion-controller time stamp (µs).
    pub tick: u32,
    /// Joystick bytes.
    pub wireless_remote: [u8; 40],
    /// Reserved.
    pub reserve: u32,
    /// CRC: ignored by [`encode_low_state`] (which computes it), filled by
    /// [`decode_low_state`].
    pub crc: u32,
}

impl Default for LowState {
    /// All zero.
    fn default() -> Self {
        Self {
            level_flag: 0,
            comm_version: 0,
            robot_id: 0,
            sn: 0,
            band_width: 0,
            imu: Imu::default(),
            motor_state: [MotorState::default(); NUM_MOTOR_SLOTS],
            foot_force: [0; 4],
            foot_force_est: [0; 4],
            tick: 0,
            wireless_remote: [0; 40],
            reserve: 0,
            crc: 0,
        }
    }
}

/// Sequential little-endian writer over a fixed-size packet.
struct Writer<'a, const N: usize> {
    buf: &'a mut [u8; N],
    pos: usize,
}

impl<const N: usize> Writer<'_, N> {
    #[inline(always)]
    fn bytes<const K: usize>(&mut self, b: [u8; K]) {
        self.buf[self.pos..self.pos + K].copy_from_slice(&b);
        self.pos += K;
    }
    #[inline(always)]
    fn u8(&mut self, v: u8) {
        self.bytes([v]);
    }
    #[inline(always)]
    fn i8(&mut self, v: i8) {
        self.bytes(v.to_le_bytes());
    }
    #[inline(always)]
    fn u16(&mut self, v: u16) {
        self.bytes(v.to_le_bytes());
    }
    #[inline(always)]
    fn i16(&mut self, v: i16) {
        self.bytes(v.to_le_bytes());
    }
    #[inline(always)]
    fn u32(&mut self, v: u32) {
        self.bytes(v.to_le_bytes());
    }
    #[inline(always)]
    fn f32(&mut self, v: f32) {
        self.bytes(v.to_le_bytes());
    }
    /// Compute the CRC over the covered words and store it in the last 4 bytes.
    fn finish_crc(self) {
        debug_assert_eq!(self.pos, N - 4);
        let crc = packet_crc(&self.buf[..]);
        self.buf[N - 4..].copy_from_slice(&crc.to_le_bytes());
    }
}

/// Sequential little-endian reader over a fixed-size packet.
struct Reader<'a, const N: usize> {
    buf: &'a [u8; N],
    pos: usize,
}

impl<const N: usize> Reader<'_, N> {
    #[inline(always)]
    fn bytes<const K: usize>(&mut self) -> [u8; K] {
        let mut out = [0u8; K];
        out.copy_from_slice(&self.buf[self.pos..self.pos + K]);
        self.pos += K;
        out
    }
    #[inline(always)]
    fn u8(&mut self) -> u8 {
        self.bytes::<1>()[0]
    }
    #[inline(always)]
    fn i8(&mut self) -> i8 {
        i8::from_le_bytes(self.bytes())
    }
    #[inline(always)]
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.bytes())
    }
    #[inline(always)]
    fn i16(&mut self) -> i16 {
        i16::from_le_bytes(self.bytes())
    }
    #[inline(always)]
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.bytes())
    }
    #[inline(always)]
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.bytes())
    }
}

/// Check the exact length and the CRC of a received datagram.
fn check_packet<const N: usize>(bytes: &[u8]) -> Result<&[u8; N], WireError> {
    let buf: &[u8; N] = bytes.try_into().map_err(|_| WireError::WrongLength {
        expected: N,
        got: bytes.len(),
    })?;
    let computed = packet_crc(buf);
    let stored = u32::from_le_bytes([buf[N - 4], buf[N - 3], buf[N - 2], buf[N - 1]]);
    if computed != stored {
        return Err(WireError::BadCrc { computed, stored });
    }
    Ok(buf)
}

/// Write `cmd` as a 610-byte wire packet into `out`, CRC included (`cmd.crc` is
/// ignored). Faithful to the SDK: out-of-range tau/Kp/Kd wrap; call
/// [`LowCmd::validate`] first to refuse them.
pub fn encode_low_cmd(cmd: &LowCmd, out: &mut [u8; LOW_CMD_LEN]) {
    let mut w = Writer { buf: out, pos: 0 };
    w.u8(cmd.level_flag);
    w.u16(cmd.comm_version);
    w.u16(cmd.robot_id);
    w.u32(cmd.sn);
    w.u8(cmd.band_width);
    for m in &cmd.motor_cmd {
        w.u8(m.mode);
        w.f32(m.q);
        w.f32(m.dq);
        w.i16(to_fixed(m.tau, TAU_SCALE));
        w.i16(to_fixed(m.kp, KP_SCALE));
        w.i16(to_fixed(m.kd, KD_SCALE));
        for r in m.reserve {
            w.u32(r);
        }
    }
    for led in &cmd.led {
        w.bytes([led.r, led.g, led.b]);
    }
    w.bytes(cmd.wireless_remote);
    w.u32(cmd.reserve);
    w.finish_crc();
}

/// Parse a LowCmd datagram (robot side): exact length 610 and a matching CRC required.
pub fn decode_low_cmd(bytes: &[u8]) -> Result<LowCmd, WireError> {
    let buf = check_packet::<LOW_CMD_LEN>(bytes)?;
    let mut r = Reader { buf, pos: 0 };
    let mut cmd = LowCmd {
        level_flag: r.u8(),
        comm_version: r.u16(),
        robot_id: r.u16(),
        sn: r.u32(),
        band_width: r.u8(),
        ..LowCmd::default()
    };
    for m in &mut cmd.motor_cmd {
        debug_assert_eq!(r.pos % MOTOR_CMD_LEN, 10 % MOTOR_CMD_LEN);
        *m = MotorCmd {
            mode: r.u8(),
            q: r.f32(),
            dq: r.f32(),
            tau: from_fixed(r.i16(), TAU_SCALE),
            kp: from_fixed(r.i16(), KP_SCALE),
            kd: from_fixed(r.i16(), KD_SCALE),
            reserve: [r.u32(), r.u32(), r.u32()],
        };
    }
    for led in &mut cmd.led {
        let [r_, g, b] = r.bytes::<3>();
        *led = Led { r: r_, g, b };
    }
    cmd.wireless_remote = r.bytes();
    cmd.reserve = r.u32();
    cmd.crc = r.u32();
    debug_assert_eq!(r.pos, LOW_CMD_LEN);
    Ok(cmd)
}

/// Write `state` as a 771-byte wire packet into `out`, CRC included (`state.crc` is
/// ignored). `tau_est` is stored × 256, `ddq`/`ddq_raw` unscaled, with the same
/// truncate-and-wrap rule as the command gains.
pub fn encode_low_state(state: &LowState, out: &mut [u8; LOW_STATE_LEN]) {
    let mut w = Writer { buf: out, pos: 0 };
    w.u8(state.level_flag);
    w.u16(state.comm_version);
    w.u16(state.robot_id);
    w.u32(state.sn);
    w.u8(state.band_width);
    let imu = &state.imu;
    for v in imu
        .quaternion
        .iter()
        .chain(&imu.gyroscope)
        .chain(&imu.accelerometer)
        .chain(&imu.rpy)
    {
        w.f32(*v);
    }
    w.i8(imu.temperature);
    for m in &state.motor_state {
        w.u8(m.mode);
        w.f32(m.q);
        w.f32(m.dq);
        w.i16(to_fixed(m.ddq, 1.0));
        w.i16(to_fixed(m.tau_est, TAU_SCALE));
        w.f32(m.q_raw);
        w.f32(m.dq_raw);
        w.i16(to_fixed(m.ddq_raw, 1.0));
        w.i8(m.temperature);
        for r in m.reserve {
            w.u32(r);
        }
    }
    for f in state.foot_force.iter().chain(&state.foot_force_est) {
        w.i16(*f);
    }
    w.u32(state.tick);
    w.bytes(state.wireless_remote);
    w.u32(state.reserve);
    w.finish_crc();
}

/// Parse a LowState datagram (PC side): exact length 771 and a matching CRC required.
pub fn decode_low_state(bytes: &[u8]) -> Result<LowState, WireError> {
    let buf = check_packet::<LOW_STATE_LEN>(bytes)?;
    let mut r = Reader { buf, pos: 0 };
    let mut s = LowState {
        level_flag: r.u8(),
        comm_version: r.u16(),
        robot_id: r.u16(),
        sn: r.u32(),
        band_width: r.u8(),
        ..LowState::default()
    };
    for v in s.imu.quaternion.iter_mut() {
        *v = r.f32();
    }
    for v in s.imu.gyroscope.iter_mut() {
        *v = r.f32();
    }
    for v in s.imu.accelerometer.iter_mut() {
        *v = r.f32();
    }
    for v in s.imu.rpy.iter_mut() {
        *v = r.f32();
    }
    s.imu.temperature = r.i8();
    for m in &mut s.motor_state {
        debug_assert_eq!(r.pos % MOTOR_STATE_LEN, 63 % MOTOR_STATE_LEN);
        *m = MotorState {
            mode: r.u8(),
            q: r.f32(),
            dq: r.f32(),
            ddq: r.i16() as f32,
            tau_est: from_fixed(r.i16(), TAU_SCALE),
            q_raw: r.f32(),
            dq_raw: r.f32(),
            ddq_raw: r.i16() as f32,
            temperature: r.i8(),
            reserve: [r.u32(), r.u32()],
        };
    }
    for f in s.foot_force.iter_mut() {
        *f = r.i16();
    }
    for f in s.foot_force_est.iter_mut() {
        *f = r.i16();
    }
    s.tick = r.u32();
    s.wireless_remote = r.bytes();
    s.reserve = r.u32();
    s.crc = r.u32();
    debug_assert_eq!(r.pos, LOW_STATE_LEN);
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sentinel_bits() {
        assert_eq!(POS_STOP_F.to_bits(), 0x4EFF_D2B9);
        assert_eq!(VEL_STOP_F.to_bits(), 0x467A_0000);
    }

    #[test]
    fn init_cmd_data_crc() {
        let mut p = [0u8; LOW_CMD_LEN];
        encode_low_cmd(&LowCmd::init_cmd_data(), &mut p);
        assert_eq!(&p[606..], &[0x2F, 0x69, 0x59, 0x13]);
        // Record 0: mode, PosStopF, VelStopF bytes.
        assert_eq!(
            &p[10..19],
            &[0x0A, 0xB9, 0xD2, 0xFF, 0x4E, 0x00, 0x00, 0x7A, 0x46]
        );
    }

    #[test]
    fn only_level_flag_crc() {
        let cmd = LowCmd {
            level_flag: LOWLEVEL,
            ..LowCmd::default()
        };
        let mut p = [0u8; LOW_CMD_LEN];
        encode_low_cmd(&cmd, &mut p);
        assert_eq!(
            u32::from_le_bytes([p[606], p[607], p[608], p[609]]),
            0xA481_9405
        );
    }

    #[test]
    fn fixed_point_rules() {
        assert_eq!(to_fixed(20.0, KP_SCALE), 640);
        assert_eq!(to_fixed(0.5, KD_SCALE), 8);
        assert_eq!(to_fixed(0.8, KD_SCALE), 12);
        assert_eq!(from_fixed(12, KD_SCALE), 0.75);
        assert_eq!(to_fixed(-0.9 / 256.0, TAU_SCALE), 0); // toward zero
        assert_eq!(to_fixed(-1.99 / 256.0, TAU_SCALE), -1);
        assert_eq!(to_fixed(128.0, TAU_SCALE), i16::MIN); // 32768 wraps
        assert_eq!(to_fixed(1024.0, KP_SCALE), i16::MIN);
        assert_eq!(to_fixed(2048.0 + 1.0 / 16.0, KD_SCALE), i16::MIN + 1);
        assert_eq!(to_fixed(f32::NAN, TAU_SCALE), 0);
        assert_eq!(to_fixed(f32::INFINITY, TAU_SCALE), 0);
        assert_eq!(to_fixed(1e30, TAU_SCALE), 0);
    }

    #[test]
    fn validate_ranges() {
        let ok = MotorCmd {
            mode: MODE_SERVO,
            q: 0.1,
            dq: 0.0,
            tau: -128.0,
            kp: KP_MAX,
            kd: KD_MAX,
            reserve: [0; 3],
        };
        assert_eq!(ok.validate(0), Ok(()));
        assert!(MotorCmd::init().validate(0).is_ok());
        assert!(LowCmd::init_cmd_data().validate().is_ok());
        let cases = [
            (MotorCmd { tau: 128.0, ..ok }, CmdField::Tau),
            (MotorCmd { tau: -128.01, ..ok }, CmdField::Tau),
            (
                MotorCmd {
                    tau: f32::NAN,
                    ..ok
                },
                CmdField::Tau,
            ),
            (MotorCmd { kp: 1024.0, ..ok }, CmdField::Kp),
            (MotorCmd { kp: -1.0, ..ok }, CmdField::Kp),
            (MotorCmd { kd: 2048.0, ..ok }, CmdField::Kd),
            (MotorCmd { kd: -0.01, ..ok }, CmdField::Kd),
            (MotorCmd { q: f32::NAN, ..ok }, CmdField::Q),
            (
                MotorCmd {
                    dq: f32::INFINITY,
                    ..ok
                },
                CmdField::Dq,
            ),
        ];
        for (m, field) in cases {
            match m.validate(3) {
                Err(WireError::OutOfRange {
                    motor: 3, field: f, ..
                }) => assert_eq!(f, field),
                other => panic!("{m:?}: {other:?}"),
            }
        }
        let mut cmd = LowCmd::init_cmd_data();
        cmd.motor_cmd[17].kp = 5000.0;
        assert!(matches!(
            cmd.validate(),
            Err(WireError::OutOfRange {
                motor: 17,
                field: CmdField::Kp,
                ..
            })
        ));
    }
}

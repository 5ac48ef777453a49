//! Unitree A1 low-level link: the UDP wire protocol of `unitree_legged_sdk` v3.2–3.3.4
//! (`shared/facts/unitree_a1_lowlevel_udp.md`) and the drivers that speak it.
//!
//! - [`crc`]: the packet CRC (bitwise reference and table-driven fast path);
//! - [`wire`]: the 610-byte LowCmd / 771-byte LowState wire codec, both directions;
//! - [`driver`]: the [`RobotDriver`] trait, [`UdpDriver`] and [`DryRunDriver`].
//!
//! Unlike the rest of this crate, [`driver`] does I/O; [`crc`] and [`wire`] do not.

pub mod crc;
pub mod driver;
pub mod wire;

pub use driver::{
    DriverError, DriverStats, DryRunDriver, RobotDriver, UdpDriver, DEFAULT_LOCAL_ADDR,
    DEFAULT_LOCAL_PORT, DEFAULT_ROBOT_ADDR,
};
pub use wire::{
    decode_low_cmd, decode_low_state, encode_low_cmd, encode_low_state, Imu, Led, LowCmd, LowState,
    MotorCmd, MotorState, WireError, LOWLEVEL, LOW_CMD_LEN, LOW_STATE_LEN, POS_STOP_F, VEL_STOP_F,
};

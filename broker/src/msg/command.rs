//! The [`RobotCommand`] payload: an operator command to one robot's deploy process.

use super::bytes::{check_finite, put_f32s};
use super::reject::bad_shape;
use super::{DecodeError, Kind, Limits, Payload, Reader};

/// A command to one robot's deploy process (ranges are the deploy side's business; here only
/// finiteness and the stop byte are checked).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotCommand {
    /// Forward velocity, m/s.
    pub vx: f32,
    /// Lateral velocity, m/s.
    pub vy: f32,
    /// Yaw rate, rad/s.
    pub yaw_rate: f32,
    /// CPG body height h, m.
    pub h: f32,
    /// CPG swing ground clearance g_c, m.
    pub g_c: f32,
    /// Stop (go to damping) when true.
    pub stop: bool,
}

impl RobotCommand {
    /// Payload size.
    pub const WIRE_LEN: usize = 21;
}

impl Payload for RobotCommand {
    const KIND: Kind = Kind::RobotCommand;
    fn encoded_len(&self) -> usize {
        Self::WIRE_LEN
    }
    fn validate(&self, _: &Limits) -> Result<(), DecodeError> {
        check_finite(
            "robot_command",
            &[self.vx, self.vy, self.yaw_rate, self.h, self.g_c],
        )
    }
    fn write(&self, out: &mut Vec<u8>) {
        put_f32s(out, &[self.vx, self.vy, self.yaw_rate, self.h, self.g_c]);
        out.push(u8::from(self.stop));
    }
    fn read(r: &mut Reader<'_>, _: &Limits) -> Result<Self, DecodeError> {
        let vx = r.f32("robot_command.vx")?;
        let vy = r.f32("robot_command.vy")?;
        let yaw_rate = r.f32("robot_command.yaw_rate")?;
        let h = r.f32("robot_command.h")?;
        let g_c = r.f32("robot_command.g_c")?;
        let stop = match r.u8("robot_command.stop")? {
            0 => false,
            1 => true,
            v => {
                return Err(bad_shape(
                    "robot_command.stop",
                    format!("{v} is not 0 or 1"),
                ))
            }
        };
        Ok(RobotCommand {
            vx,
            vy,
            yaw_rate,
            h,
            g_c,
            stop,
        })
    }
}

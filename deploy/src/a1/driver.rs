//! Drivers that exchange A1 low-level packets: [`UdpDriver`] talks to the real robot
//! (or a simulated one) over UDP like `unitree_legged_sdk`'s `UDP` class;
//! [`DryRunDriver`] sends nothing and lets a test inject states.
//!
//! Both refuse to send a command that fails [`LowCmd::validate`] (a gain or torque that
//! would wrap in the fixed-point conversion), which the SDK would silently send.
//! Received datagrams with a wrong length or a bad CRC are counted and dropped.

use super::wire::{decode_low_state, encode_low_cmd, LowCmd, LowState, WireError, LOW_CMD_LEN};
use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use thiserror::Error;
use tracing::{debug, warn};

/// Low-level target of the A1 (motor controller): 192.168.123.10:8007.
pub const DEFAULT_ROBOT_ADDR: SocketAddr =
    SocketAddr::V4(SocketAddrV4::new(Ipv4Addr::new(192, 168, 123, 10), 8007));
/// Local UDP port the SDK binds on the PC.
pub const DEFAULT_LOCAL_PORT: u16 = 8080;
/// Default local address: any interface, port 8080.
pub const DEFAULT_LOCAL_ADDR: SocketAddr =
    SocketAddr::V4(SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, DEFAULT_LOCAL_PORT));

/// At most this many datagrams are read per [`RobotDriver::try_recv`] call, so a
/// flood cannot stall the control loop; the rest is read on the next call.
pub const MAX_DRAIN: usize = 64;

/// Receive buffer size: larger than a LowState so that over-long datagrams are seen
/// as such instead of being truncated to 771 bytes.
const RECV_BUF_LEN: usize = 2048;

/// Driver errors.
#[derive(Debug, Error)]
pub enum DriverError {
    /// The command was refused before sending (it would not survive the wire encoding).
    #[error("command refused: {0}")]
    Rejected(#[from] WireError),
    /// Socket error.
    #[error("UDP I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// The socket accepted fewer bytes than a whole packet.
    #[error("short send: {sent} of {expected} bytes")]
    ShortSend {
        /// Bytes sent.
        sent: usize,
        /// Packet length.
        expected: usize,
    },
}

/// Counters of a driver since its creation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriverStats {
    /// Commands sent (or, for [`DryRunDriver`], that would have been sent).
    pub sent: u64,
    /// Valid states received.
    pub received: u64,
    /// Datagrams dropped for a CRC mismatch.
    pub bad_crc: u64,
    /// Datagrams dropped for not being exactly
    /// [`LOW_STATE_LEN`](super::wire::LOW_STATE_LEN) bytes.
    pub wrong_length: u64,
    /// Socket errors on send or receive (including short sends).
    pub io_errors: u64,
    /// Commands refused by validation.
    pub rejected: u64,
}

/// A link to an A1 motor controller.
pub trait RobotDriver {
    /// Validate, encode and send one command.
    fn send(&mut self, cmd: &LowCmd) -> Result<(), DriverError>;
    /// Non-blocking: the newest valid state received since the last call, if any.
    /// Invalid datagrams are counted in [`DriverStats`] and skipped.
    fn try_recv(&mut self) -> Result<Option<LowState>, DriverError>;
    /// Counters so far.
    fn stats(&self) -> DriverStats;
}

/// Log the first, second, fourth, eighth … occurrence at `warn`, the others at `debug`.
fn log_dropped(count: u64, err: &WireError) {
    if count.is_power_of_two() {
        warn!(count, %err, "A1 driver dropped a datagram");
    } else {
        debug!(count, %err, "A1 driver dropped a datagram");
    }
}

/// Refuse invalid commands, counting them.
fn check_cmd(cmd: &LowCmd, stats: &mut DriverStats) -> Result<(), DriverError> {
    cmd.validate().map_err(|e| {
        stats.rejected += 1;
        if stats.rejected.is_power_of_two() {
            warn!(count = stats.rejected, %e, "A1 driver refused a command");
        }
        DriverError::Rejected(e)
    })
}

/// UDP driver: bound to a local address, `connect()`ed to the robot so only its
/// datagrams are accepted, non-blocking. No allocation per send or receive.
#[derive(Debug)]
pub struct UdpDriver {
    socket: UdpSocket,
    tx: Box<[u8; LOW_CMD_LEN]>,
    rx: Box<[u8; RECV_BUF_LEN]>,
    stats: DriverStats,
}

impl UdpDriver {
    /// Bind `local_addr`, connect to `robot_addr` and switch to non-blocking mode.
    pub fn new(robot_addr: SocketAddr, local_addr: SocketAddr) -> Result<Self, DriverError> {
        let socket = UdpSocket::bind(local_addr)?;
        socket.connect(robot_addr)?;
        socket.set_nonblocking(true)?;
        debug!(%robot_addr, local = ?socket.local_addr().ok(), "A1 UDP driver ready");
        Ok(Self {
            socket,
            tx: Box::new([0; LOW_CMD_LEN]),
            rx: Box::new([0; RECV_BUF_LEN]),
            stats: DriverStats::default(),
        })
    }

    /// [`Self::new`] with the SDK defaults ([`DEFAULT_ROBOT_ADDR`], [`DEFAULT_LOCAL_ADDR`]).
    pub fn with_defaults() -> Result<Self, DriverError> {
        Self::new(DEFAULT_ROBOT_ADDR, DEFAULT_LOCAL_ADDR)
    }

    /// The bound local address (useful with port 0).
    pub fn local_addr(&self) -> Result<SocketAddr, DriverError> {
        Ok(self.socket.local_addr()?)
    }

    /// The wire bytes of the last command sent (all zero before the first send).
    pub fn last_packet(&self) -> &[u8; LOW_CMD_LEN] {
        &self.tx
    }
}

impl RobotDriver for UdpDriver {
    fn send(&mut self, cmd: &LowCmd) -> Result<(), DriverError> {
        check_cmd(cmd, &mut self.stats)?;
        encode_low_cmd(cmd, &mut self.tx);
        match self.socket.send(&self.tx[..]) {
            Ok(n) if n == LOW_CMD_LEN => {
                self.stats.sent += 1;
                Ok(())
            }
            Ok(n) => {
                self.stats.io_errors += 1;
                Err(DriverError::ShortSend {
                    sent: n,
                    expected: LOW_CMD_LEN,
                })
            }
            Err(e) => {
                self.stats.io_errors += 1;
                debug!(%e, "A1 UDP send failed");
                Err(e.into())
            }
        }
    }

    /// Drains up to [`MAX_DRAIN`] queued datagrams and returns the newest valid one.
    /// `ConnectionRefused` (an ICMP echo of an earlier send while nobody listens) is
    /// counted in `io_errors` and otherwise ignored; any other socket error is
    /// counted and returned.
    fn try_recv(&mut self) -> Result<Option<LowState>, DriverError> {
        let mut newest = None;
        for _ in 0..MAX_DRAIN {
            match self.socket.recv(&mut self.rx[..]) {
                Ok(n) => {
                    let bytes = self.rx.get(..n).unwrap_or(&self.rx[..]);
                    match decode_low_state(bytes) {
                        Ok(state) => {
                            self.stats.received += 1;
                            newest = Some(state);
                        }
                        Err(e @ WireError::BadCrc { .. }) => {
                            self.stats.bad_crc += 1;
                            log_dropped(self.stats.bad_crc, &e);
                        }
                        Err(e) => {
                            self.stats.wrong_length += 1;
                            log_dropped(self.stats.wrong_length, &e);
                        }
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => {
                    self.stats.io_errors += 1;
                    debug!(%e, "A1 UDP peer not listening");
                }
                Err(e) => {
                    self.stats.io_errors += 1;
                    debug!(%e, "A1 UDP receive failed");
                    return Err(e.into());
                }
            }
        }
        Ok(newest)
    }

    fn stats(&self) -> DriverStats {
        self.stats
    }
}

/// Driver that sends nothing: it validates and encodes every command exactly like
/// [`UdpDriver`], counts it and keeps it for inspection. [`RobotDriver::try_recv`]
/// returns only states injected with [`DryRunDriver::inject`] (newest first, like the
/// UDP driver).
#[derive(Debug, Default)]
pub struct DryRunDriver {
    last_cmd: Option<LowCmd>,
    last_packet: Option<Box<[u8; LOW_CMD_LEN]>>,
    injected: VecDeque<LowState>,
    stats: DriverStats,
}

impl DryRunDriver {
    /// A driver with nothing sent and nothing queued.
    pub fn new() -> Self {
        Self::default()
    }

    /// The last command that passed validation.
    pub fn last_cmd(&self) -> Option<&LowCmd> {
        self.last_cmd.as_ref()
    }

    /// The wire bytes the last valid command would have had.
    pub fn last_packet(&self) -> Option<&[u8; LOW_CMD_LEN]> {
        self.last_packet.as_deref()
    }

    /// Queue a state for the next [`RobotDriver::try_recv`].
    pub fn inject(&mut self, state: LowState) {
        self.injected.push_back(state);
    }
}

impl RobotDriver for DryRunDriver {
    fn send(&mut self, cmd: &LowCmd) -> Result<(), DriverError> {
        check_cmd(cmd, &mut self.stats)?;
        let buf = self
            .last_packet
            .get_or_insert_with(|| Box::new([0; LOW_CMD_LEN]));
        encode_low_cmd(cmd, buf);
        self.last_cmd = Some(*cmd);
        self.stats.sent += 1;
        Ok(())
    }

    fn try_recv(&mut self) -> Result<Option<LowState>, DriverError> {
        self.stats.received += self.injected.len() as u64;
        let newest = self.injected.pop_back();
        self.injected.clear();
        Ok(newest)
    }

    fn stats(&self) -> DriverStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::a1::wire::{LOW_STATE_LEN, MODE_IDLE};

    #[test]
    fn default_addresses() {
        assert_eq!(DEFAULT_ROBOT_ADDR.to_string(), "192.168.123.10:8007");
        assert_eq!(DEFAULT_LOCAL_ADDR.port(), 8080);
        assert_eq!(LOW_STATE_LEN, 771);
    }

    #[test]
    fn dry_run_counts_keeps_and_refuses() {
        let mut d = DryRunDriver::new();
        assert!(d.try_recv().unwrap().is_none());
        let mut cmd = LowCmd::init_cmd_data();
        cmd.motor_cmd[0].mode = MODE_IDLE;
        d.send(&cmd).unwrap();
        d.send(&cmd).unwrap();
        assert_eq!(d.last_cmd(), Some(&cmd));
        assert_eq!(d.last_packet().unwrap()[10], MODE_IDLE);

        let mut bad = cmd;
        bad.motor_cmd[2].kd = 3000.0;
        assert!(matches!(d.send(&bad), Err(DriverError::Rejected(_))));
        assert_eq!(d.last_cmd(), Some(&cmd));

        let s1 = LowState {
            tick: 1,
            ..LowState::default()
        };
        let s2 = LowState {
            tick: 2,
            ..LowState::default()
        };
        d.inject(s1);
        d.inject(s2);
        assert_eq!(d.try_recv().unwrap().map(|s| s.tick), Some(2));
        assert!(d.try_recv().unwrap().is_none());
        let st = d.stats();
        assert_eq!((st.sent, st.rejected, st.received), (2, 1, 2));
    }
}

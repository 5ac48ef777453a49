//! `sim-a1`: a simulated Unitree A1 serving the low-level UDP protocol, so the robot
//! process (`deploy run`) can be rehearsed and tested end to end without the robot.
//!
//! ```text
//! sim-a1 [--bind 127.0.0.1:8007] [--lockstep] [--truth-every N] [--friction 0.8]
//!        [--foot-force-scale S[,S,S,S]] [--foot-force-offset O[,O,O,O]]
//! ```
//!
//! - Receives 610-byte LowCmd datagrams, answers the sender with 771-byte LowState.
//! - **Real-time mode** (default): the physics runs at 1 kHz on the wall clock under the
//!   newest command, and a LowState is sent to the last sender after every step (the A1
//!   streams state on its own clock).
//! - **`--lockstep`**: exactly one physics step per received command, answered at once —
//!   deterministic, and as fast as the client sends (tests).
//! - Before the first command the motors are idle (no torque).
//! - `footForce` is |F| in Newtons, or `offset + scale · |F|` per foot with
//!   `--foot-force-scale/--foot-force-offset` (one value for all feet or four, FR FL RR
//!   RL): the raw, uncalibrated readings of a real A1, for rehearsing `deploy calibrate`.
//! - stdout: first a line `{"ready":"<addr>"}` (the bound address, useful with port 0),
//!   then, with `--truth-every N` (N > 0), the ground truth every N steps as one JSON
//!   object per line (`actor::sim_a1::GroundTruth`: tick, t, pos, quat, vel_body,
//!   vel_world, ang_vel, contact, fallen). Every applied control line is acknowledged
//!   with `{"injected":"<what>","tick":<tick of the first LowState that carries it>}`.
//! - stdin: control lines for rehearsing faults — `silence`, `resume`, `tip <roll> [pitch]`,
//!   `qoffset <joint> <rad>`, `push <vx> <vy> <vz>`, `hang` (trunk lifted 0.2 m and held,
//!   feet free: the robot on its strap), `lower` (put down on its feet, legs under it, released), `quit`.
//!   End of input is ignored.

use actor::robot::RobotModel;
use actor::sim_a1::{Injection, SimA1, SimA1Options};
use anyhow::{Context, Result};
use clap::Parser;
use deploy::a1::{decode_low_cmd, encode_low_state, LOW_CMD_LEN, LOW_STATE_LEN};
use std::io::{BufRead, ErrorKind, Write};
use std::net::{SocketAddr, UdpSocket};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tracing::{info, warn};

#[derive(Parser)]
#[command(
    name = "sim-a1",
    about = "simulated Unitree A1 over the low-level UDP protocol"
)]
struct Args {
    /// Address to bind (the robot's 192.168.123.10:8007 on a real network).
    #[arg(long, default_value = "127.0.0.1:8007")]
    bind: SocketAddr,
    /// One physics step per received command (deterministic; tests).
    #[arg(long)]
    lockstep: bool,
    /// Print the ground truth every N steps (0 = never).
    #[arg(long, default_value_t = 0)]
    truth_every: u64,
    /// Foot friction coefficient.
    #[arg(long, default_value_t = 0.8)]
    friction: f64,
    /// Raw foot-force scale per Newton (1 or 4 values).
    #[arg(long, value_delimiter = ',', default_value = "1")]
    foot_force_scale: Vec<f64>,
    /// Raw foot-force offset (1 or 4 values).
    #[arg(long, value_delimiter = ',', default_value = "0")]
    foot_force_offset: Vec<f64>,
    /// Stop after this many seconds of sim time (0 = run until `quit`).
    #[arg(long, default_value_t = 0.0)]
    max_seconds: f64,
}

enum Control {
    Inject(Injection),
    Quit,
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let model = Arc::new(RobotModel::a1().context("loading configs/robots/a1.urdf")?);
    let per_foot = |v: &[f64], flag: &str| -> Result<[f64; 4]> {
        anyhow::ensure!(
            v.iter().all(|x| x.is_finite()),
            "--{flag}: values must be finite"
        );
        match v.len() {
            1 => Ok([v[0]; 4]),
            4 => Ok([v[0], v[1], v[2], v[3]]),
            n => anyhow::bail!("--{flag}: give 1 or 4 values, not {n}"),
        }
    };
    let opts = SimA1Options {
        foot_friction: args.friction,
        foot_force_scale: per_foot(&args.foot_force_scale, "foot-force-scale")?,
        foot_force_offset: per_foot(&args.foot_force_offset, "foot-force-offset")?,
        ..SimA1Options::default()
    };
    let mut robot = SimA1::new(model, &opts);
    let socket = UdpSocket::bind(args.bind).with_context(|| format!("binding {}", args.bind))?;
    let local = socket.local_addr()?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    writeln!(out, "{}", serde_json::json!({"ready": local.to_string()}))?;
    out.flush()?;
    info!(%local, lockstep = args.lockstep, "sim-a1 listening");

    let (ctl_tx, ctl_rx) = mpsc::channel::<Control>();
    std::thread::spawn(move || {
        for line in std::io::stdin().lock().lines() {
            let Ok(line) = line else { break };
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            let msg = if line == "quit" {
                Control::Quit
            } else {
                match Injection::parse(line) {
                    Ok(i) => Control::Inject(i),
                    Err(e) => {
                        warn!(%e, "ignored control line");
                        continue;
                    }
                }
            };
            if ctl_tx.send(msg).is_err() {
                break;
            }
        }
    });

    if args.lockstep {
        socket.set_read_timeout(Some(Duration::from_millis(20)))?;
    } else {
        socket.set_nonblocking(true)?;
    }
    let mut rx = [0u8; 2048];
    let mut tx = [0u8; LOW_STATE_LEN];
    let mut peer: Option<SocketAddr> = None;
    let (mut bad, mut steps_since_truth) = (0u64, 0u64);
    let period = Duration::from_secs_f64(robot.sim.dt());
    let mut next = Instant::now() + period;
    loop {
        for c in ctl_rx.try_iter() {
            match c {
                Control::Quit => {
                    info!(steps = robot.sim.steps, "quit");
                    return Ok(());
                }
                Control::Inject(i) => {
                    info!(?i, t = robot.time(), "injection");
                    robot.inject(i);
                    // Acknowledge with the tick of the next LowState that carries it.
                    let tick = robot.tick().wrapping_add(1000);
                    writeln!(
                        out,
                        "{}",
                        serde_json::json!({"injected": format!("{i:?}"), "tick": tick})
                    )?;
                    out.flush()?;
                }
            }
        }
        if args.max_seconds > 0.0 && robot.time() >= args.max_seconds {
            info!(steps = robot.sim.steps, "max_seconds reached");
            return Ok(());
        }
        // Receive: lockstep waits for one command, real time drains what is queued.
        let mut got = false;
        loop {
            match socket.recv_from(&mut rx) {
                Ok((n, from)) => match decode_low_cmd(&rx[..n]) {
                    Ok(cmd) if n == LOW_CMD_LEN => {
                        robot.set_command(&cmd);
                        peer = Some(from);
                        got = true;
                        if args.lockstep {
                            break;
                        }
                    }
                    _ => {
                        bad += 1;
                        if bad.is_power_of_two() {
                            warn!(bad, n, "dropped an invalid LowCmd datagram");
                        }
                    }
                },
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => break,
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => continue,
                Err(e) => return Err(e).context("receiving LowCmd"),
            }
        }
        if args.lockstep && !got {
            continue;
        }
        if !args.lockstep {
            let now = Instant::now();
            if next > now {
                std::thread::sleep(next - now);
            }
            next += period;
            if Instant::now() > next + 50 * period {
                next = Instant::now() + period; // fell far behind: do not try to catch up
            }
        }
        robot.step();
        let state = robot.low_state();
        if let (Some(p), true) = (peer, robot.replying()) {
            encode_low_state(&state, &mut tx);
            if let Err(e) = socket.send_to(&tx, p) {
                if e.kind() != ErrorKind::WouldBlock {
                    warn!(%e, "sending LowState failed");
                }
            }
        }
        if args.truth_every > 0 {
            steps_since_truth += 1;
            if steps_since_truth >= args.truth_every {
                steps_since_truth = 0;
                serde_json::to_writer(&mut out, &robot.truth())?;
                writeln!(out)?;
                out.flush()?;
            }
        }
    }
}

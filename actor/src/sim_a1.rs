//! A simulated Unitree A1 behind the low-level wire protocol: the rapier A1 of [`crate::sim`]
//! driven by decoded [`LowCmd`]s through the motor boards' law and read back as
//! [`LowState`]s, so the robot process can be rehearsed and tested without the robot.
//!
//! Motor law per joint (unitree_actuator_sdk `motor_msg_A1B1.h`):
//! `τ = Kp(q_des − q) + Kd(dq_des − dq) + tau_ff`, clamped to ±33.5 N·m; mode other than
//! servo (0x0A) → no torque; `q = PosStopF` removes the position term and
//! `dq = VelStopF` the velocity term.
//!
//! LowState as the A1 fills it: IMU quaternion (w, x, y, z, body → world), gyroscope (body
//! rate), accelerometer (specific force in the body frame: `Rᵀ(a + g ẑ)`, so +9.81 on z at
//! rest; `a` from the finite difference of the trunk-origin velocity), rpy, joint q/dq and
//! tauEst (the applied torque), foot forces (norm of the ground force in **newtons**,
//! rounded to i16 — the real sensor's raw unit is undocumented), tick in µs of sim time.
//!
//! Fault injection for rehearsals and tests ([`SimA1::inject`]): stop replying, tip the
//! trunk, offset a joint encoder, push.

use crate::robot::RobotModel;
use crate::sim::{BasePose, Sim, SimConfig};
use deploy::a1::wire::{MODE_SERVO, NUM_MOTOR_SLOTS};
use deploy::a1::{LowCmd, LowState, MotorCmd, LOWLEVEL, POS_STOP_F, VEL_STOP_F};
use deploy::kinematics::LegKinematics;
use deploy::model::{LegGeometry, NOMINAL_JOINT_POS, TORQUE_LIMIT};
use deploy::{NUM_JOINTS, NUM_LEGS};
use serde::Serialize;
use std::sync::Arc;

/// One fault / disturbance the simulated robot can be told to apply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Injection {
    /// Stop sending LowState (the robot keeps simulating).
    Silence,
    /// Send LowState again.
    Resume,
    /// Teleport the trunk to this roll and pitch (rad), joints unchanged.
    Tip {
        /// Roll (rad).
        roll: f64,
        /// Pitch (rad).
        pitch: f64,
    },
    /// Add an offset (rad) to the reported angle of one joint (an encoder fault).
    JointOffset {
        /// Joint index (SDK order).
        joint: usize,
        /// Offset (rad).
        offset: f64,
    },
    /// Change the velocity of every link (world frame, m/s).
    Push([f64; 3]),
    /// Lift the trunk 0.2 m and hold it there, feet free (the robot hung on a strap).
    Hang,
    /// Put the hung robot down on its feet as a person would, legs guided under the
    /// trunk: upright, joints at the spawn pose, the lowest foot on the ground, free.
    Lower,
}

impl Injection {
    /// Parse a control line: `silence`, `resume`, `tip <roll> [pitch]`,
    /// `qoffset <joint> <rad>`, `push <vx> <vy> <vz>`, `hang`, `lower`.
    pub fn parse(line: &str) -> Result<Self, String> {
        let mut it = line.split_whitespace();
        let word = it.next().ok_or("empty line")?;
        let nums: Vec<f64> = it
            .map(|s| {
                s.parse::<f64>()
                    .map_err(|e| format!("bad number {s:?}: {e}"))
            })
            .collect::<Result<_, _>>()?;
        let finite = nums.iter().all(|v| v.is_finite());
        if !finite {
            return Err("numbers must be finite".into());
        }
        match (word, nums.as_slice()) {
            ("silence", []) => Ok(Self::Silence),
            ("resume", []) => Ok(Self::Resume),
            ("tip", [roll]) => Ok(Self::Tip {
                roll: *roll,
                pitch: 0.0,
            }),
            ("tip", [roll, pitch]) => Ok(Self::Tip {
                roll: *roll,
                pitch: *pitch,
            }),
            ("qoffset", [j, off]) if *j >= 0.0 && (*j as usize) < NUM_JOINTS => {
                Ok(Self::JointOffset {
                    joint: *j as usize,
                    offset: *off,
                })
            }
            ("push", [x, y, z]) => Ok(Self::Push([*x, *y, *z])),
            ("hang", []) => Ok(Self::Hang),
            ("lower", []) => Ok(Self::Lower),
            _ => Err(format!(
                "unknown control {line:?} (silence | resume | tip <roll> [pitch] | \
                 qoffset <joint 0-11> <rad> | push <vx> <vy> <vz> | hang | lower)"
            )),
        }
    }
}

/// Ground truth of one step (one JSON line of `sim-a1 --truth-every`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GroundTruth {
    /// LowState tick of this step (µs of sim time).
    pub tick: u32,
    /// Sim time (s).
    pub t: f64,
    /// Trunk origin position (m).
    pub pos: [f64; 3],
    /// Orientation (w, x, y, z), body → world.
    pub quat: [f64; 4],
    /// Trunk-origin velocity in the body frame (m/s).
    pub vel_body: [f64; 3],
    /// Trunk-origin velocity in the world frame (m/s).
    pub vel_world: [f64; 3],
    /// Body angular velocity (rad/s).
    pub ang_vel: [f64; 3],
    /// Foot contact per leg.
    pub contact: [bool; NUM_LEGS],
    /// Trunk or thigh on the ground (a fall).
    pub fallen: bool,
}

/// Options of the simulated robot.
#[derive(Debug, Clone, PartialEq)]
pub struct SimA1Options {
    /// Joint angles at spawn (the trunk is placed so the lowest foot touches the ground).
    pub spawn_q: [f64; NUM_JOINTS],
    /// Foot friction coefficient.
    pub foot_friction: f64,
    /// Physics settings (dt 1 ms by default).
    pub sim: SimConfig,
    /// `footForce` reported as `offset + scale · |F|` per foot (FR, FL, RR, RL), like the
    /// A1's uncalibrated sensors; scale 1, offset 0 (the default) report Newtons.
    pub foot_force_scale: [f64; NUM_LEGS],
    /// See `foot_force_scale`.
    pub foot_force_offset: [f64; NUM_LEGS],
}

impl Default for SimA1Options {
    fn default() -> Self {
        Self {
            spawn_q: NOMINAL_JOINT_POS,
            foot_friction: 0.8,
            sim: SimConfig::default(),
            foot_force_scale: [1.0; NUM_LEGS],
            foot_force_offset: [0.0; NUM_LEGS],
        }
    }
}

/// The motor board's law for one joint (N·m, clamped to ±[`TORQUE_LIMIT`]).
pub fn motor_torque(m: &MotorCmd, q: f64, dq: f64) -> f64 {
    if m.mode != MODE_SERVO {
        return 0.0;
    }
    let mut tau = m.tau as f64;
    if m.q < POS_STOP_F * 0.99 {
        tau += m.kp as f64 * (m.q as f64 - q);
    }
    if m.dq < VEL_STOP_F * 0.99 {
        tau += m.kd as f64 * (m.dq as f64 - dq);
    }
    if tau.is_finite() {
        tau.clamp(-TORQUE_LIMIT, TORQUE_LIMIT)
    } else {
        0.0
    }
}

/// Vector rotation by a (w, x, y, z) quaternion and its inverse, and the ZYX roll / pitch
/// / yaw conversions (re-exported from [`deploy::rotation`]).
pub use deploy::rotation::{quat_from_rpy, quat_rotate, quat_rotate_inv, rpy_from_quat};

/// The simulated A1.
pub struct SimA1 {
    /// The physics (one robot).
    pub sim: Sim,
    cmd: LowCmd,
    tau: [f64; NUM_JOINTS],
    q_offset: [f64; NUM_JOINTS],
    prev_vel_world: Option<[f64; 3]>,
    silent: bool,
    foot_force_scale: [f64; NUM_LEGS],
    foot_force_offset: [f64; NUM_LEGS],
    spawn_q: [f64; NUM_JOINTS],
    /// Commands applied so far.
    pub commands: u64,
}

impl SimA1 {
    /// A simulated A1 standing still on its feet at `opts.spawn_q`, motors idle.
    pub fn new(model: Arc<RobotModel>, opts: &SimA1Options) -> Self {
        let mut sim = Sim::new(model, opts.sim.clone(), 1);
        sim.set_foot_friction(0, [opts.foot_friction; NUM_LEGS]);
        let kin = LegKinematics::new(LegGeometry::a1());
        let q = opts.spawn_q;
        let lowest = (0..NUM_LEGS)
            .map(|l| kin.fk_trunk(l, [q[3 * l], q[3 * l + 1], q[3 * l + 2]])[2])
            .fold(f64::INFINITY, f64::min);
        let r = kin.geom.foot_radius;
        sim.reset_robot(0, &BasePose::upright(-lowest + r + 0.002), &q, &[0.0; 12]);
        let mut cmd = LowCmd::init_cmd_data();
        for m in cmd.motor_cmd.iter_mut() {
            m.mode = 0;
        }
        Self {
            sim,
            cmd,
            tau: [0.0; NUM_JOINTS],
            q_offset: [0.0; NUM_JOINTS],
            prev_vel_world: None,
            silent: false,
            foot_force_scale: opts.foot_force_scale,
            foot_force_offset: opts.foot_force_offset,
            spawn_q: opts.spawn_q,
            commands: 0,
        }
    }

    /// Store a command; it drives the motors from the next [`Self::step`] on.
    pub fn set_command(&mut self, cmd: &LowCmd) {
        self.cmd = *cmd;
        self.commands += 1;
    }

    /// False while [`Injection::Silence`] is active.
    pub fn replying(&self) -> bool {
        !self.silent
    }

    /// Apply a fault / disturbance.
    pub fn inject(&mut self, inj: Injection) {
        match inj {
            Injection::Silence => self.silent = true,
            Injection::Resume => self.silent = false,
            Injection::Tip { roll, pitch } => {
                let s = self.sim.robot_state(0);
                let yaw = rpy_from_quat(s.base_quat)[2];
                let pose = BasePose {
                    pos: s.base_pos,
                    quat: quat_from_rpy(roll, pitch, yaw),
                };
                self.sim.reset_robot(0, &pose, &s.joint_pos, &s.joint_vel);
                self.prev_vel_world = None;
            }
            Injection::JointOffset { joint, offset } => self.q_offset[joint] = offset,
            Injection::Push(dv) => self.sim.push(0, dv),
            Injection::Hang => {
                let s = self.sim.robot_state(0);
                let mut pos = s.base_pos;
                pos[2] += 0.2;
                let pose = BasePose {
                    pos,
                    quat: s.base_quat,
                };
                self.sim
                    .reset_robot(0, &pose, &s.joint_pos, &[0.0; NUM_JOINTS]);
                self.sim.set_base_fixed(0, true);
                self.prev_vel_world = None;
            }
            Injection::Lower => {
                let s = self.sim.robot_state(0);
                let kin = LegKinematics::new(LegGeometry::a1());
                let q = self.spawn_q;
                let lowest = (0..NUM_LEGS)
                    .map(|l| kin.fk_trunk(l, [q[3 * l], q[3 * l + 1], q[3 * l + 2]])[2])
                    .fold(f64::INFINITY, f64::min);
                let yaw = rpy_from_quat(s.base_quat)[2];
                let pose = BasePose {
                    pos: [
                        s.base_pos[0],
                        s.base_pos[1],
                        -lowest + kin.geom.foot_radius + 0.002,
                    ],
                    quat: quat_from_rpy(0.0, 0.0, yaw),
                };
                self.sim.set_base_fixed(0, false);
                self.sim.reset_robot(0, &pose, &q, &[0.0; NUM_JOINTS]);
                self.prev_vel_world = None;
            }
        }
    }

    /// One physics step (1 ms by default) under the current command.
    pub fn step(&mut self) {
        let (q, dq) = self.sim.joint_state(0);
        for j in 0..NUM_JOINTS {
            self.tau[j] = motor_torque(&self.cmd.motor_cmd[j], q[j] + self.q_offset[j], dq[j]);
        }
        self.sim.set_joint_torques(0, &self.tau);
        self.sim.step();
    }

    /// Sim time (s).
    pub fn time(&self) -> f64 {
        self.sim.steps as f64 * self.sim.dt()
    }

    /// Tick in µs of sim time (wraps like the robot's u32).
    pub fn tick(&self) -> u32 {
        (self.sim.steps as f64 * self.sim.dt() * 1e6).round() as u64 as u32
    }

    /// The LowState of the current step (also advances the accelerometer's difference).
    pub fn low_state(&mut self) -> LowState {
        let s = self.sim.robot_state(0);
        let v_world = quat_rotate(s.base_quat, s.base_lin_vel);
        let dt = self.sim.dt();
        let acc_world = match self.prev_vel_world {
            Some(p) => [
                (v_world[0] - p[0]) / dt,
                (v_world[1] - p[1]) / dt,
                (v_world[2] - p[2]) / dt,
            ],
            None => [0.0; 3],
        };
        self.prev_vel_world = Some(v_world);
        let g = self.sim.config.gravity;
        let f_body = quat_rotate_inv(s.base_quat, [acc_world[0], acc_world[1], acc_world[2] + g]);
        let rpy = rpy_from_quat(s.base_quat);
        let mut st = LowState {
            level_flag: LOWLEVEL,
            tick: self.tick(),
            ..LowState::default()
        };
        st.imu.quaternion = s.base_quat.map(|v| v as f32);
        st.imu.gyroscope = s.base_ang_vel.map(|v| v as f32);
        st.imu.accelerometer = f_body.map(|v| v as f32);
        st.imu.rpy = rpy.map(|v| v as f32);
        st.imu.temperature = 40;
        for j in 0..NUM_JOINTS.min(NUM_MOTOR_SLOTS) {
            let m = &mut st.motor_state[j];
            m.mode = self.cmd.motor_cmd[j].mode;
            m.q = (s.joint_pos[j] + self.q_offset[j]) as f32;
            m.dq = s.joint_vel[j] as f32;
            m.tau_est = self.tau[j] as f32;
            m.q_raw = m.q;
            m.dq_raw = m.dq;
            m.temperature = 35;
        }
        for leg in 0..NUM_LEGS {
            let f = s.foot_force[leg];
            let n = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
            let raw = (self.foot_force_offset[leg] + self.foot_force_scale[leg] * n)
                .round()
                .clamp(0.0, i16::MAX as f64) as i16;
            st.foot_force[leg] = raw;
            st.foot_force_est[leg] = raw;
        }
        st
    }

    /// Ground truth of the current step.
    pub fn truth(&self) -> GroundTruth {
        let s = self.sim.robot_state(0);
        GroundTruth {
            tick: self.tick(),
            t: self.time(),
            pos: s.base_pos,
            quat: s.base_quat,
            vel_body: s.base_lin_vel,
            vel_world: quat_rotate(s.base_quat, s.base_lin_vel),
            ang_vel: s.base_ang_vel,
            contact: s.foot_contact,
            fallen: s.trunk_contact || s.thigh_contact.iter().any(|c| *c),
        }
    }

    /// Torques applied at the last step (N·m).
    pub fn applied_torques(&self) -> &[f64; NUM_JOINTS] {
        &self.tau
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motor_law_and_sentinels() {
        let mut m = MotorCmd::init();
        assert_eq!(motor_torque(&m, 0.3, 1.0), 0.0, "PosStopF/VelStopF, no ff");
        m.q = 0.5;
        m.dq = 0.0;
        m.kp = 100.0;
        m.kd = 2.0;
        m.tau = 1.0;
        let t = motor_torque(&m, 0.45, 0.5);
        assert!((t - (100.0 * 0.05 - 2.0 * 0.5 + 1.0)).abs() < 1e-5);
        m.q = 2.0;
        assert_eq!(motor_torque(&m, 0.0, 0.0), TORQUE_LIMIT);
        m.mode = 0;
        assert_eq!(motor_torque(&m, 0.0, 0.0), 0.0);
    }

    #[test]
    fn quaternion_helpers() {
        let q = quat_from_rpy(0.3, -0.2, 1.0);
        let rpy = rpy_from_quat(q);
        assert!((rpy[0] - 0.3).abs() < 1e-12 && (rpy[1] + 0.2).abs() < 1e-12);
        let v = [0.1, 0.2, 0.3];
        let back = quat_rotate_inv(q, quat_rotate(q, v));
        assert!(back.iter().zip(v).all(|(a, b)| (a - b).abs() < 1e-12));
    }

    #[test]
    fn parse_controls() {
        assert_eq!(Injection::parse("silence"), Ok(Injection::Silence));
        assert_eq!(
            Injection::parse("tip 1.0"),
            Ok(Injection::Tip {
                roll: 1.0,
                pitch: 0.0
            })
        );
        assert!(Injection::parse("qoffset 12 1").is_err());
        assert!(Injection::parse("tip nan").is_err());
        assert!(Injection::parse("fly").is_err());
    }
}

//! The controller tick shared by the simulated actors and the robot.
//!
//! At the policy rate (100 Hz) [`Controller::apply_action`] maps the network output to
//! CPG setpoints (or, for the Joint-PD baseline, directly to joint targets). At the
//! physics / PD rate (1 kHz) [`Controller::tick`] integrates the oscillators, maps them to
//! foot targets in the hip frames, solves the leg IK and clamps the joint targets to the
//! URDF limits. [`Controller::torques`] is the joint PD the simulator applies; on the robot
//! the motor boards run the same law from (q_d, Kp, Kd).
//!
//! A tick does not allocate. h and g_c may be changed between any two ticks
//! ([`Controller::set_height`], [`Controller::set_clearance`]).

use crate::action::{CpgActionMap, JointPdActionMap, NUM_ACTIONS};
use crate::coupled::CoupledCpg;
use crate::cpg::{Cpg, CpgState};
use crate::foot::{foot_target, FootParams};
use crate::kinematics::LegKinematics;
use crate::model::{joint_limits, LegGeometry};
use crate::pd::{pd_torques, PdGains};
use crate::state::RobotState;
use crate::{NUM_JOINTS, NUM_LEGS};
use serde::{Deserialize, Serialize};

/// Which action space the network drives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionMapping {
    /// CPG-RL: μ, ω, ψ per leg.
    Cpg(CpgActionMap),
    /// Joint-PD baseline: offsets from the nominal pose.
    JointPd(JointPdActionMap),
}

impl ActionMapping {
    /// Short name used in configs and policy files ("cpg" | "joint_pd").
    pub fn name(&self) -> &'static str {
        match self {
            ActionMapping::Cpg(_) => "cpg",
            ActionMapping::JointPd(_) => "joint_pd",
        }
    }
}

/// Everything that parameterizes the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    /// Oscillator convergence factor a.
    pub a: f64,
    /// Foot-mapping parameters (d_step, h, g_c, g_p).
    pub foot: FootParams,
    /// PD gains and torque limit.
    pub gains: PdGains,
    /// Leg geometry.
    pub geom: LegGeometry,
    /// Action space.
    pub mapping: ActionMapping,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            a: crate::cpg::DEFAULT_A,
            foot: FootParams::DEFAULT,
            gains: PdGains::PAPER,
            geom: LegGeometry::a1(),
            mapping: ActionMapping::Cpg(CpgActionMap::PAPER),
        }
    }
}

/// Counters of everything the controller had to correct.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControllerStats {
    /// Actions containing NaN/Inf (replaced by 0).
    pub nonfinite_actions: u64,
    /// Foot targets the IK had to clamp.
    pub ik_clamped: u64,
    /// Joint targets clamped to the joint limits.
    pub joint_clamped: u64,
}

/// Where the oscillator state comes from.
#[derive(Debug, Clone)]
pub enum Oscillators {
    /// The policy-driven uncoupled CPG-RL oscillators.
    Policy(Cpg),
    /// The open-loop coupled network (scripted gaits).
    Coupled(CoupledCpg),
}

/// The controller.
#[derive(Debug, Clone)]
pub struct Controller {
    /// Configuration (foot parameters may change at runtime).
    pub config: ControllerConfig,
    /// Oscillators.
    pub osc: Oscillators,
    kin: LegKinematics,
    q_des: [f64; NUM_JOINTS],
    last_action: [f32; NUM_ACTIONS],
    /// Correction counters.
    pub stats: ControllerStats,
}

impl Controller {
    /// A controller driven by the policy.
    pub fn new(config: ControllerConfig) -> Self {
        let mut c = Self {
            config,
            osc: Oscillators::Policy(Cpg::new(config.a)),
            kin: LegKinematics::new(config.geom),
            q_des: crate::model::NOMINAL_JOINT_POS,
            last_action: [0.0; NUM_ACTIONS],
            stats: ControllerStats::default(),
        };
        if let ActionMapping::JointPd(m) = config.mapping {
            c.q_des = m.nominal;
        } else {
            c.update_cpg_targets();
        }
        c
    }

    /// A controller driven by the open-loop coupled network (no policy).
    pub fn open_loop(config: ControllerConfig, net: CoupledCpg) -> Self {
        let mut c = Self::new(config);
        c.osc = Oscillators::Coupled(net);
        c.update_cpg_targets();
        c
    }

    /// Leg kinematics in use.
    pub fn kinematics(&self) -> &LegKinematics {
        &self.kin
    }

    /// Oscillator state.
    pub fn cpg_state(&self) -> &CpgState {
        match &self.osc {
            Oscillators::Policy(c) => &c.state,
            Oscillators::Coupled(c) => &c.state,
        }
    }

    /// Mutable access to the policy oscillators (None in open-loop mode).
    pub fn cpg_mut(&mut self) -> Option<&mut Cpg> {
        match &mut self.osc {
            Oscillators::Policy(c) => Some(c),
            Oscillators::Coupled(_) => None,
        }
    }

    /// Previous network output after clipping (an observation term).
    pub fn last_action(&self) -> &[f32; NUM_ACTIONS] {
        &self.last_action
    }

    /// Current joint targets.
    pub fn q_des(&self) -> &[f64; NUM_JOINTS] {
        &self.q_des
    }

    /// Set the body height h (m) for the following ticks.
    pub fn set_height(&mut self, h: f64) {
        if h.is_finite() && h > 0.0 {
            self.config.foot.h = h;
        }
    }

    /// Set the swing ground clearance g_c (m) for the following ticks.
    pub fn set_clearance(&mut self, g_c: f64) {
        if g_c.is_finite() && g_c >= 0.0 {
            self.config.foot.g_c = g_c;
        }
    }

    /// Reset the counters and the last action (episode start).
    pub fn reset_episode(&mut self) {
        self.last_action = [0.0; NUM_ACTIONS];
        self.stats = ControllerStats::default();
        if let ActionMapping::JointPd(m) = self.config.mapping {
            self.q_des = m.nominal;
        } else {
            self.update_cpg_targets();
        }
    }

    /// Apply a network output (policy rate).
    pub fn apply_action(&mut self, u: &[f32; NUM_ACTIONS]) {
        let clip = match self.config.mapping {
            ActionMapping::Cpg(m) => m.clip,
            ActionMapping::JointPd(m) => m.clip,
        } as f32;
        for (la, ui) in self.last_action.iter_mut().zip(u) {
            *la = if ui.is_finite() {
                ui.clamp(-clip, clip)
            } else {
                0.0
            };
        }
        match self.config.mapping {
            ActionMapping::Cpg(m) => {
                let (sp, bad) = m.map(u);
                self.stats.nonfinite_actions += bad as u64;
                if let Oscillators::Policy(c) = &mut self.osc {
                    c.set_setpoints(sp);
                }
            }
            ActionMapping::JointPd(m) => {
                let (q, bad) = m.map(u);
                self.stats.nonfinite_actions += bad as u64;
                self.q_des = q;
                self.clamp_joint_targets();
            }
        }
    }

    /// One controller tick (physics / PD rate): integrate the oscillators by `dt` and
    /// recompute the joint targets. Returns the targets.
    #[inline]
    pub fn tick(&mut self, dt: f64) -> &[f64; NUM_JOINTS] {
        if let ActionMapping::JointPd(_) = self.config.mapping {
            return &self.q_des;
        }
        match &mut self.osc {
            Oscillators::Policy(c) => c.step(dt),
            Oscillators::Coupled(c) => c.step(dt),
        }
        self.update_cpg_targets();
        &self.q_des
    }

    /// Joint PD torques for the current targets and a measured state.
    #[inline]
    pub fn torques(&self, state: &RobotState) -> [f64; NUM_JOINTS] {
        pd_torques(
            &self.q_des,
            &state.joint_pos,
            &state.joint_vel,
            &self.config.gains,
        )
    }

    fn update_cpg_targets(&mut self) {
        let s = *self.cpg_state();
        let p = self.config.foot;
        for leg in 0..NUM_LEGS {
            let target = foot_target(
                leg,
                s.r[leg],
                s.theta[leg],
                s.phi[leg],
                &p,
                self.kin.geom.l_hip,
            );
            match self.kin.ik(leg, target) {
                Ok(sol) => {
                    self.stats.ik_clamped += sol.clamped as u64;
                    self.q_des[3 * leg..3 * leg + 3].copy_from_slice(&sol.q);
                }
                // Non-finite target: keep the previous joint targets of this leg.
                Err(_) => self.stats.ik_clamped += 1,
            }
        }
        self.clamp_joint_targets();
    }

    fn clamp_joint_targets(&mut self) {
        for j in 0..NUM_JOINTS {
            let (lo, hi) = joint_limits(j);
            let q = self.q_des[j];
            if !(lo..=hi).contains(&q) {
                self.q_des[j] = if q.is_nan() {
                    crate::model::NOMINAL_JOINT_POS[j]
                } else {
                    q.clamp(lo, hi)
                };
                self.stats.joint_clamped += 1;
            }
        }
    }
}

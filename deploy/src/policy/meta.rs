//! The policy file's JSON metadata ([`PolicyMeta`] and its parts): what the network's
//! inputs and outputs mean, the CPG and control parameters, and their validation.

use super::{PolicyError, FORMAT, FORMAT_VERSION};
use crate::action::{CpgActionMap, JointPdActionMap};
use crate::foot::FootParams;
use crate::model::{JOINT_NAMES, NOMINAL_JOINT_POS, TORQUE_LIMIT};
use crate::obs::{ObsError, ObsLayout, ObsTermSpec};
use crate::pd::PdGains;
use crate::NUM_JOINTS;
use serde::{Deserialize, Serialize};

/// Action space of a policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionSpace {
    /// CPG-RL: `[μ×4, ω×4, ψ×4]`.
    Cpg,
    /// Joint-PD baseline: 12 joint offsets.
    JointPd,
}

/// Hidden-layer activation (only ELU with α = 1 is defined).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// ELU, α = 1.
    Elu,
}

/// Action mapping. `cpg` uses `mu`, `omega_hz`, `psi_hz`; `joint_pd` uses `scale`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionMeta {
    /// Network output clip (applied first).
    pub clip: f64,
    /// μ range (cpg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu: Option<[f64; 2]>,
    /// ω range in Hz (cpg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub omega_hz: Option<[f64; 2]>,
    /// ψ range in Hz (cpg).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub psi_hz: Option<[f64; 2]>,
    /// Joint offset scale in rad per unit action (joint_pd).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
}

impl ActionMeta {
    /// The paper's CPG mapping.
    pub fn cpg_paper() -> Self {
        let m = CpgActionMap::PAPER;
        Self {
            clip: m.clip,
            mu: Some(m.mu),
            omega_hz: Some(m.omega_hz),
            psi_hz: Some(m.psi_hz),
            scale: None,
        }
    }

    /// legged_gym's Joint-PD mapping (scale 0.25).
    pub fn joint_pd_paper() -> Self {
        Self {
            clip: JointPdActionMap::PAPER.clip,
            mu: None,
            omega_hz: None,
            psi_hz: None,
            scale: Some(JointPdActionMap::PAPER.scale),
        }
    }
}

/// CPG and foot-mapping parameters (deploy defaults; `h`, `g_c` user-changeable).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CpgMeta {
    /// Amplitude convergence gain a.
    pub a: f64,
    /// Step-length scale d_step (m).
    pub d_step: f64,
    /// Body height h (m).
    pub h: f64,
    /// Swing ground clearance g_c (m).
    pub g_c: f64,
    /// Stance ground penetration g_p (m).
    pub g_p: f64,
}

impl Default for CpgMeta {
    fn default() -> Self {
        let f = FootParams::DEFAULT;
        Self {
            a: 150.0,
            d_step: f.d_step,
            h: f.h,
            g_c: f.g_c,
            g_p: f.g_p,
        }
    }
}

/// Control rates and PD gains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlMeta {
    /// Policy rate (Hz).
    pub policy_hz: u32,
    /// CPG / IK / PD rate (Hz).
    pub pd_hz: u32,
    /// Position gain.
    pub kp: f64,
    /// Velocity gain.
    pub kd: f64,
    /// Torque limit (N·m).
    pub torque_limit: f64,
}

impl Default for ControlMeta {
    fn default() -> Self {
        Self {
            policy_hz: 100,
            pd_hz: 1000,
            kp: PdGains::PAPER.kp,
            kd: PdGains::PAPER.kd,
            torque_limit: TORQUE_LIMIT,
        }
    }
}

/// The policy file's JSON metadata, exactly as in `policy_format.md`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyMeta {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Robot name (`"a1"`).
    pub robot: String,
    /// Action space.
    pub action_space: ActionSpace,
    /// Hidden activation.
    pub activation: Activation,
    /// Clip after normalization.
    pub obs_clip: f32,
    /// Observation layout, in order.
    pub observation: Vec<ObsTermSpec>,
    /// Action mapping.
    pub action: ActionMeta,
    /// CPG parameters.
    pub cpg: CpgMeta,
    /// Control parameters.
    pub control: ControlMeta,
    /// Joint names in SDK order.
    pub joint_order: Vec<String>,
    /// Nominal joint positions, SDK order.
    pub nominal_joint_pos: [f64; NUM_JOINTS],
    /// Monotone policy version assigned by the learner.
    pub policy_version: u64,
    /// SHA-256 of the tensors ([`policy`](super) module doc); filled in by
    /// [`PolicyFile::to_bytes`](super::PolicyFile::to_bytes).
    pub sha256_of_tensors: String,
    /// Environment steps the policy was trained on.
    pub trained_env_steps: u64,
    /// `Some(false)`: written by a run stopped before its iteration or time budget (a
    /// signal, a preemption): usable, but not the run's final policy (`--resume` finishes
    /// it). Absent: a run that reached its budget. See [`PolicyMeta::is_final`].
    #[serde(rename = "final", default, skip_serializing_if = "Option::is_none")]
    pub final_policy: Option<bool>,
    /// What the policy was trained for: command box, h and g_c ranges, randomization.
    /// Absent in files written before the key existed: unknown ([`TrainedFor`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trained_for: Option<TrainedFor>,
}

/// The conditions a policy was trained under (`"trained_for"` in the metadata): the
/// robot process clamps operator commands, h and g_c to these boxes, and refuses command
/// feedback on an axis whose range is a single value (`deploy::command::CommandLimits`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainedFor {
    /// vx* range (m/s), 0 included when the run drew vx* = 0 on purpose (`zero_prob`).
    pub vx: [f64; 2],
    /// vy* range (m/s), likewise.
    pub vy: [f64; 2],
    /// ωz* range (rad/s), likewise.
    pub yaw_rate: [f64; 2],
    /// Body height h range sampled per episode (m).
    pub h: [f64; 2],
    /// Swing clearance g_c range sampled per episode (m).
    pub g_c: [f64; 2],
    /// Domain randomization (None: trained without).
    pub randomization: Option<TrainedRandomization>,
    /// Noise added to the observations in training (the environment adds none today).
    pub observation_noise: bool,
    /// Stationary σ of the ψ drift disturbance in training (Hz; None: none).
    pub psi_drift_hz: Option<f64>,
}

/// Domain randomization ranges of a training run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainedRandomization {
    /// Foot–ground friction coefficient range.
    pub friction: [f64; 2],
    /// Limb mass scale range.
    pub limb_mass_scale: [f64; 2],
    /// Added trunk mass range (kg).
    pub added_base_mass_kg: [f64; 2],
    /// Largest push velocity (m/s; 0: no pushes).
    pub push_max_mps: f64,
}

impl TrainedFor {
    /// The ranges that must be ordered intervals of finite numbers, by key.
    pub fn ranges(&self) -> [(&'static str, [f64; 2]); 5] {
        [
            ("vx", self.vx),
            ("vy", self.vy),
            ("yaw_rate", self.yaw_rate),
            ("h", self.h),
            ("g_c", self.g_c),
        ]
    }

    fn validate(&self) -> Result<(), String> {
        for (name, [lo, hi]) in self.ranges() {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(format!(
                    "trained_for.{name}: [{lo}, {hi}] is not a finite [lo ≤ hi]"
                ));
            }
        }
        if self.h[0] <= 0.0 || self.g_c[0] < 0.0 {
            return Err("trained_for: h must be > 0 and g_c ≥ 0".into());
        }
        if let Some(r) = &self.randomization {
            let ok = [r.friction, r.limb_mass_scale, r.added_base_mass_kg]
                .iter()
                .all(|[lo, hi]| lo.is_finite() && hi.is_finite() && lo <= hi)
                && r.push_max_mps.is_finite();
            if !ok {
                return Err("trained_for.randomization: ranges must be finite [lo ≤ hi]".into());
            }
        }
        if self.psi_drift_hz.is_some_and(|s| !s.is_finite() || s < 0.0) {
            return Err("trained_for.psi_drift_hz must be finite and ≥ 0".into());
        }
        Ok(())
    }
}

impl PolicyMeta {
    /// A1 metadata with the paper's defaults for `action_space` and `observation`;
    /// version, env steps and sha start at zero / empty.
    pub fn a1(action_space: ActionSpace, observation: Vec<ObsTermSpec>) -> Self {
        Self {
            format: FORMAT.to_string(),
            format_version: FORMAT_VERSION,
            robot: "a1".to_string(),
            action_space,
            activation: Activation::Elu,
            obs_clip: 100.0,
            observation,
            action: match action_space {
                ActionSpace::Cpg => ActionMeta::cpg_paper(),
                ActionSpace::JointPd => ActionMeta::joint_pd_paper(),
            },
            cpg: CpgMeta::default(),
            control: ControlMeta::default(),
            joint_order: JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
            nominal_joint_pos: NOMINAL_JOINT_POS,
            policy_version: 0,
            sha256_of_tensors: String::new(),
            trained_env_steps: 0,
            final_policy: None,
            trained_for: None,
        }
    }

    /// False only for a policy written by an interrupted run (`"final": false`).
    pub fn is_final(&self) -> bool {
        self.final_policy != Some(false)
    }

    /// The validated observation layout.
    pub fn obs_layout(&self) -> Result<ObsLayout, ObsError> {
        ObsLayout::new(self.observation.clone())
    }

    /// The CPG action map (`None` for joint_pd or incomplete ranges).
    pub fn cpg_action_map(&self) -> Option<CpgActionMap> {
        match self.action_space {
            ActionSpace::Cpg => Some(CpgActionMap {
                clip: self.action.clip,
                mu: self.action.mu?,
                omega_hz: self.action.omega_hz?,
                psi_hz: self.action.psi_hz?,
            }),
            ActionSpace::JointPd => None,
        }
    }

    /// The Joint-PD action map (`None` for cpg or a missing scale).
    pub fn joint_pd_action_map(&self) -> Option<JointPdActionMap> {
        match self.action_space {
            ActionSpace::JointPd => Some(JointPdActionMap {
                clip: self.action.clip,
                scale: self.action.scale?,
                nominal: self.nominal_joint_pos,
            }),
            ActionSpace::Cpg => None,
        }
    }

    /// Foot-mapping parameters.
    pub fn foot_params(&self) -> FootParams {
        FootParams {
            d_step: self.cpg.d_step,
            h: self.cpg.h,
            g_c: self.cpg.g_c,
            g_p: self.cpg.g_p,
        }
    }

    /// PD gains.
    pub fn pd_gains(&self) -> PdGains {
        PdGains {
            kp: self.control.kp,
            kd: self.control.kd,
            torque_limit: self.control.torque_limit,
        }
    }

    /// Check every value (not the tensors). Returns the observation layout.
    pub fn validate(&self) -> Result<ObsLayout, PolicyError> {
        if self.format != FORMAT {
            return Err(PolicyError::UnknownFormat(self.format.clone()));
        }
        if self.format_version != FORMAT_VERSION {
            return Err(PolicyError::UnknownFormatVersion(
                self.format_version as u64,
            ));
        }
        if self.robot != "a1" {
            return Err(PolicyError::UnknownRobot(self.robot.clone()));
        }
        let bad = |field: &str, why: &str| PolicyError::InvalidValue {
            field: field.to_string(),
            reason: why.to_string(),
        };
        if !(self.obs_clip.is_finite() && self.obs_clip > 0.0) {
            return Err(bad("obs_clip", "must be finite and > 0"));
        }
        let layout = self.obs_layout()?;
        let a = &self.action;
        if !(a.clip.is_finite() && a.clip > 0.0) {
            return Err(bad("action.clip", "must be finite and > 0"));
        }
        let range_ok = |r: Option<[f64; 2]>| r.is_some_and(|r| r.iter().all(|v| v.is_finite()));
        match self.action_space {
            ActionSpace::Cpg => {
                for (name, r) in [("mu", a.mu), ("omega_hz", a.omega_hz), ("psi_hz", a.psi_hz)] {
                    if !range_ok(r) {
                        return Err(bad(
                            &format!("action.{name}"),
                            "required finite [lo, hi] for action_space cpg",
                        ));
                    }
                }
                if a.scale.is_some() {
                    return Err(bad("action.scale", "does not apply to action_space cpg"));
                }
            }
            ActionSpace::JointPd => {
                if !a.scale.is_some_and(|s| s.is_finite()) {
                    return Err(bad(
                        "action.scale",
                        "required finite number for action_space joint_pd",
                    ));
                }
                if a.mu.is_some() || a.omega_hz.is_some() || a.psi_hz.is_some() {
                    return Err(bad(
                        "action",
                        "mu / omega_hz / psi_hz do not apply to action_space joint_pd",
                    ));
                }
            }
        }
        let c = &self.cpg;
        if ![c.a, c.d_step, c.h, c.g_c, c.g_p]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
            || c.h <= 0.0
            || c.a <= 0.0
        {
            return Err(bad("cpg", "values must be finite, ≥ 0, a > 0 and h > 0"));
        }
        let k = &self.control;
        if k.policy_hz == 0 || k.pd_hz == 0 {
            return Err(bad("control", "rates must be > 0"));
        }
        if ![k.kp, k.kd, k.torque_limit]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
        {
            return Err(bad(
                "control",
                "gains and torque limit must be finite and ≥ 0",
            ));
        }
        if self.joint_order.len() != NUM_JOINTS
            || self
                .joint_order
                .iter()
                .zip(JOINT_NAMES)
                .any(|(a, b)| a != b)
        {
            return Err(PolicyError::JointOrder(self.joint_order.clone()));
        }
        if !self.nominal_joint_pos.iter().all(|v| v.is_finite()) {
            return Err(bad("nominal_joint_pos", "must be finite"));
        }
        if let Some(t) = &self.trained_for {
            t.validate().map_err(|why| bad("trained_for", &why))?;
        }
        Ok(layout)
    }
}

/// Parse the metadata JSON: format and version first (so a newer file is reported as
/// such rather than as having unknown keys), then the strict struct.
pub(super) fn parse_meta(json: &str) -> Result<PolicyMeta, PolicyError> {
    let v: serde_json::Value =
        serde_json::from_str(json).map_err(|e| PolicyError::MetadataNotJson(e.to_string()))?;
    let obj = v
        .as_object()
        .ok_or_else(|| PolicyError::MetadataNotJson("top level is not an object".into()))?;
    match obj.get("format").and_then(|f| f.as_str()) {
        Some(FORMAT) => {}
        other => {
            return Err(PolicyError::UnknownFormat(
                other.map_or_else(|| "<missing>".to_string(), str::to_string),
            ))
        }
    }
    match obj.get("format_version").and_then(|f| f.as_u64()) {
        Some(v) if v == FORMAT_VERSION as u64 => {}
        other => return Err(PolicyError::UnknownFormatVersion(other.unwrap_or(0))),
    }
    serde_json::from_value::<PolicyMeta>(v).map_err(|e| {
        let msg = e.to_string();
        if msg.starts_with("unknown field") {
            PolicyError::UnknownKey(msg)
        } else {
            PolicyError::InvalidMetadata(msg)
        }
    })
}

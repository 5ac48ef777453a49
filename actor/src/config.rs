//! Environment configuration: every number an environment is built from, loaded from TOML
//! with unknown keys refused and ranges validated. Defaults are the paper's (and, where
//! the paper is silent, the public values in `shared/facts/cpg_rl_public_values.md`).
//! The observation layouts a config describes ([`obs_layout`], [`policy_layout`],
//! [`critic_only_terms`], [`row_layout`]) are derived here from the config alone, so
//! validation needs nothing from the environment; the environment module re-exports them.

use crate::reward::RewardConfig;
use crate::sim::SimConfig;
use deploy::obs::{ObsLayout, ObsSpace, ObsTerm, ObsTermSpec};
use deploy::pd::PdGains;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use thiserror::Error;

/// Configuration errors.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// TOML syntax or an unknown / mistyped key.
    #[error("config parse error: {0}")]
    Parse(#[from] toml::de::Error),
    /// Reading the file failed.
    #[error("reading config {path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A value is out of its valid range.
    #[error("invalid config value `{key}`: {why}")]
    Invalid {
        /// Dotted key.
        key: &'static str,
        /// Explanation.
        why: String,
    },
}

/// A closed interval [lo, hi] sampled uniformly.
pub type Range = [f64; 2];

/// Action space of the environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionSpaceKind {
    /// CPG-RL (μ, ω, ψ per leg).
    Cpg,
    /// Joint-PD baseline (offsets from the nominal pose).
    JointPd,
}

/// Velocity commands, resampled every `resample_s` seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommandConfig {
    /// vx* range (m/s).
    pub vx: Range,
    /// vy* range (m/s).
    pub vy: Range,
    /// ωz* range (rad/s).
    pub yaw_rate: Range,
    /// Resampling period (s).
    pub resample_s: f64,
    /// Widen the ranges over the first policy versions (none: the full ranges from the
    /// start).
    pub curriculum: Option<CommandCurriculum>,
    /// Probability that vx*, vy*, ωz* (each on its own) is drawn as exactly 0 instead of
    /// from its range. The uniform box almost never asks for a pure turn or a pure
    /// sidestep; with 0.5 on each axis an eighth of the commands are each of "only
    /// vx*", "only vy*", "only ωz*", "vx* and vy*", … (the shape of the paper's
    /// Table II). legged_gym zeroes small commands for the same reason. [0, 0, 0] (the
    /// default) draws no extra random number, so existing seeds replay unchanged.
    pub zero_prob: [f64; 3],
    /// Outer integral loop on the command the policy sees (`deploy::feedback`; not in
    /// the paper, off by default): the reward still scores the drawn command, the
    /// observation carries command + trim. Used by `eval --command-feedback`.
    pub feedback: Option<deploy::feedback::FeedbackConfig>,
}

/// A command curriculum on the policy version (Isaac Lab's `modify_command_ranges` on a
/// schedule; legged_gym widens vx* on tracking success instead): at version 0 commands
/// are drawn from these ranges, which move linearly to [`CommandConfig`]'s own ranges
/// at version `iterations`, then stay there. The version is the learner's update count,
/// so a resumed run and every actor of a cluster see the same ranges.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandCurriculum {
    /// vx* range at version 0 (m/s).
    pub vx: Range,
    /// vy* range at version 0 (m/s).
    pub vy: Range,
    /// ωz* range at version 0 (rad/s).
    pub yaw_rate: Range,
    /// Policy versions until the full ranges.
    pub iterations: u64,
}

impl CommandConfig {
    /// The paper's forward task: vx* ∈ [0.2, 1].
    pub const FORWARD: Self = Self {
        vx: [0.2, 1.0],
        vy: [0.0, 0.0],
        yaw_rate: [0.0, 0.0],
        resample_s: 5.0,
        curriculum: None,
        zero_prob: [0.0; 3],
        feedback: None,
    };
    /// The paper's omnidirectional task: vx*, vy* ∈ [−1, 1] m/s, ωz* ∈ [−1, 1] rad/s.
    pub const OMNI: Self = Self {
        vx: [-1.0, 1.0],
        vy: [-1.0, 1.0],
        yaw_rate: [-1.0, 1.0],
        resample_s: 5.0,
        curriculum: None,
        zero_prob: [0.0; 3],
        feedback: None,
    };
    /// The minimal-observation task: vx* = 0.5 only.
    pub const FIXED_HALF: Self = Self {
        vx: [0.5, 0.5],
        vy: [0.0, 0.0],
        yaw_rate: [0.0, 0.0],
        resample_s: 5.0,
        curriculum: None,
        zero_prob: [0.0; 3],
        feedback: None,
    };

    /// The (vx*, vy*, ωz*) ranges at policy version `version`.
    pub fn ranges_at(&self, version: u64) -> [Range; 3] {
        let full = [self.vx, self.vy, self.yaw_rate];
        let Some(c) = self.curriculum else {
            return full;
        };
        let t = (version as f64 / c.iterations.max(1) as f64).min(1.0);
        let start = [c.vx, c.vy, c.yaw_rate];
        std::array::from_fn(|k| {
            [
                start[k][0] + t * (full[k][0] - start[k][0]),
                start[k][1] + t * (full[k][1] - start[k][1]),
            ]
        })
    }
}

impl Default for CommandConfig {
    fn default() -> Self {
        Self::FORWARD
    }
}

/// How the oscillator phases start an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitPhase {
    /// One leg's phase uniform in [0, 2π), the others at trot offsets from it.
    Trot,
    /// Every leg's phase independent and uniform in [0, 2π).
    Random,
}

/// CPG and foot-mapping parameters, sampled per episode where given as ranges.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CpgConfig {
    /// Convergence factor a.
    pub a: f64,
    /// Step-length scale d_step (m).
    pub d_step: f64,
    /// Body height h range (m).
    pub h: Range,
    /// Swing clearance g_c range (m).
    pub g_c: Range,
    /// Stance penetration g_p range (m).
    pub g_p: Range,
    /// Minimum h − g_c (m), enforced by resampling g_c.
    pub min_h_minus_g_c: f64,
    /// Probability that an episode runs at the nominal foot mapping `nominal_h_g_c`
    /// instead of h and g_c drawn from their ranges (0, the default, draws nothing extra:
    /// the episode sequence is the one without this key). The policy does not observe h
    /// and g_c, so with uniform draws it learns their average; a share of episodes at
    /// the robot's default setting asks for accuracy there.
    pub nominal_prob: f64,
    /// The nominal (h, g_c) (m), inside the h and g_c ranges: the robot process's
    /// defaults, h 0.30 and g_c 0.07.
    pub nominal_h_g_c: [f64; 2],
    /// Initial amplitude range.
    pub init_r: Range,
    /// Initial phases.
    pub init_phase: InitPhase,
    /// Initial orientation φ range (rad), drawn for each leg.
    pub init_phi: Range,
    /// A common initial orientation offset (rad), drawn once per episode and added to
    /// every leg's φ: the robot starts stepping in a random direction. For the
    /// omnidirectional task, so the critic sees V over φ and the policy has to steer φ;
    /// [0, 0] (the default) draws nothing.
    pub init_phi_common: Range,
    /// A slow random drift added to every leg's ψ (training only, none by default).
    pub psi_drift: Option<PsiDrift>,
}

/// An Ornstein–Uhlenbeck disturbance on the orientation frequency ψ, one per robot and
/// common to its four legs: `d ← d·e^(−Δt/τ) + σ·√(1 − e^(−2Δt/τ))·N(0, 1)` per policy
/// step, started from its stationary law N(0, σ²) at every reset, and added to each
/// leg's ψ setpoint after the action mapping. It turns the robot's stepping direction φ
/// slowly and unpredictably, like a push turns its velocity: the policy has to hold φ
/// with feedback, and the critic sees states with φ away from straight ahead — which a
/// policy's own white ψ noise (it integrates to ≈ 0.005 rad per step) never shows it.
/// For the omnidirectional task (`docs/results.md`, result 3). An environment-side
/// disturbance, not exploration noise, so PPO's likelihood ratios stay exact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PsiDrift {
    /// Stationary standard deviation σ of the disturbance (Hz).
    pub sigma_hz: f64,
    /// Correlation time τ (s).
    pub tau_s: f64,
}

impl PsiDrift {
    /// The per-step decay e^(−Δt/τ) and innovation scale σ·√(1 − e^(−2Δt/τ)) for a
    /// policy period `dt`.
    pub fn coefficients(&self, dt: f64) -> (f64, f64) {
        let decay = (-dt / self.tau_s).exp();
        (decay, self.sigma_hz * (1.0 - decay * decay).sqrt())
    }
}

impl CpgConfig {
    /// The ψ disturbance when it is configured with σ > 0 (`None` means no drift is
    /// drawn at all, so such configs keep their random streams).
    pub fn active_psi_drift(&self) -> Option<PsiDrift> {
        self.psi_drift.filter(|d| d.sigma_hz > 0.0)
    }
}

impl Default for CpgConfig {
    fn default() -> Self {
        Self {
            a: 150.0,
            d_step: 0.15,
            h: [0.22, 0.32],
            g_c: [0.07, 0.12],
            g_p: [0.0, 0.02],
            min_h_minus_g_c: 0.07,
            nominal_prob: 0.0,
            nominal_h_g_c: [0.30, 0.07],
            init_r: [1.0, 2.0],
            init_phase: InitPhase::Trot,
            init_phi: [-std::f64::consts::PI / 12.0, std::f64::consts::PI / 12.0],
            init_phi_common: [0.0, 0.0],
            psi_drift: None,
        }
    }
}

/// Domain randomization (constant within an episode except the pushes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomizationConfig {
    /// Master switch.
    pub enabled: bool,
    /// Foot–ground friction coefficient range.
    pub friction: Range,
    /// Limb mass scale range (±20 %).
    pub limb_mass_scale: Range,
    /// Added trunk mass range (kg).
    pub added_base_mass: Range,
    /// Push period (s); 0 disables pushes.
    pub push_interval_s: f64,
    /// Largest push velocity (m/s), in a random horizontal direction.
    pub push_max: f64,
}

impl Default for RandomizationConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            friction: [0.3, 1.0],
            limb_mass_scale: [0.8, 1.2],
            added_base_mass: [0.0, 5.0],
            push_interval_s: 15.0,
            push_max: 0.5,
        }
    }
}

/// Everything an environment is built from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// URDF of the robot (relative paths resolve against the workspace root).
    pub urdf: PathBuf,
    /// Physics settings.
    pub sim: SimConfig,
    /// Physics steps per policy step (10: 1 kHz physics, 100 Hz policy).
    pub decimation: usize,
    /// Action space.
    pub action_space: ActionSpaceKind,
    /// Observation space (what the policy sees, and what is exported and deployed).
    pub obs: ObsSpace,
    /// Asymmetric actor-critic (legged_gym's privileged observations, Isaac Lab's
    /// "critic" observation group): the critic also sees this preset's terms that `obs`
    /// lacks, appended after the policy's terms in every observation row. Training only:
    /// the policy file keeps `obs`, the robot never builds the extra terms. `None`: the
    /// critic sees what the policy sees (the paper).
    pub critic_obs: Option<ObsSpace>,
    /// Terms appended to the `obs` preset (policy and critic both see them; the policy
    /// file lists them, so the robot builds them too), e.g. `["cpg_phi_sin",
    /// "cpg_phi_cos"]`: φ without the preset's jump at ±π. Empty: the preset alone.
    pub obs_extra: Vec<ObsTerm>,
    /// Episode length (s).
    pub episode_s: f64,
    /// Time constant (s) of a first-order low-pass of the velocities the tracking terms
    /// score (vx, vy, ωz; started at 0 each episode). 0, the default and the paper: the
    /// instantaneous velocity, whose within-stride sway the exp kernel weighs as much
    /// as an offset of the mean.
    pub track_filter_s: f64,
    /// Commands.
    pub command: CommandConfig,
    /// Oscillators and foot mapping.
    pub cpg: CpgConfig,
    /// PD gains.
    pub gains: PdGains,
    /// Joint-PD action scale (rad).
    pub joint_pd_scale: f64,
    /// Randomization.
    pub randomization: RandomizationConfig,
    /// Added load on the trunk for evaluation (kg), on top of any randomization.
    pub eval_load_kg: f64,
    /// Reward.
    pub reward: RewardConfig,
    /// Foot friction when randomization is off.
    pub friction: f64,
    /// Spawn height of the trunk above the nominal standing height (m).
    pub spawn_clearance: f64,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            urdf: PathBuf::from("configs/robots/a1.urdf"),
            sim: SimConfig::default(),
            decimation: 10,
            action_space: ActionSpaceKind::Cpg,
            obs: ObsSpace::Full,
            critic_obs: None,
            obs_extra: Vec::new(),
            episode_s: 20.0,
            track_filter_s: 0.0,
            command: CommandConfig::FORWARD,
            cpg: CpgConfig::default(),
            gains: PdGains::PAPER,
            joint_pd_scale: 0.25,
            randomization: RandomizationConfig::default(),
            eval_load_kg: 0.0,
            reward: RewardConfig::default(),
            friction: 0.8,
            spawn_clearance: 0.01,
        }
    }
}

/// The observation layout of an environment: the preset, minus the CPG terms for the
/// Joint-PD baseline (it has no oscillators).
pub fn obs_layout(obs: ObsSpace, action: ActionSpaceKind) -> ObsLayout {
    let terms: Vec<ObsTermSpec> = obs
        .terms()
        .into_iter()
        .filter(|t| action == ActionSpaceKind::Cpg || !t.is_cpg())
        .map(ObsTermSpec::new)
        .collect();
    ObsLayout::new(terms).expect("preset-derived layouts are valid")
}

/// The policy's observation layout for a config: the `obs` preset ([`obs_layout`])
/// followed by the config's `obs_extra` terms (default scaling). This is what the
/// policy file records and the robot rebuilds.
pub fn policy_layout(cfg: &EnvConfig) -> ObsLayout {
    let mut terms = obs_layout(cfg.obs, cfg.action_space).terms().to_vec();
    terms.extend(cfg.obs_extra.iter().map(|t| ObsTermSpec::new(*t)));
    ObsLayout::new(terms).expect("validated configs give valid layouts")
}

/// The terms of the `critic_obs` preset that the policy's layout ([`policy_layout`])
/// lacks, in the critic preset's order (the privileged part of an asymmetric
/// actor-critic's observation row); none without `critic_obs`.
pub fn critic_only_terms(cfg: &EnvConfig) -> Vec<ObsTermSpec> {
    let Some(critic) = cfg.critic_obs else {
        return Vec::new();
    };
    let policy = policy_layout(cfg);
    obs_layout(critic, cfg.action_space)
        .terms()
        .iter()
        .filter(|t| !policy.contains(t.name))
        .cloned()
        .collect()
}

/// The layout of an environment's observation row: the policy's terms
/// ([`policy_layout`]) followed by the critic-only terms ([`critic_only_terms`]), if
/// any. The policy reads the first `policy_layout(cfg).dim()` values of a row, the
/// critic all of them.
pub fn row_layout(cfg: &EnvConfig) -> ObsLayout {
    let mut terms = policy_layout(cfg).terms().to_vec();
    terms.extend(critic_only_terms(cfg));
    ObsLayout::new(terms).expect("validated configs give valid layouts")
}

fn check_range(key: &'static str, r: Range, lo: f64, hi: f64) -> Result<(), ConfigError> {
    if !(r[0].is_finite() && r[1].is_finite()) || r[0] > r[1] || r[0] < lo || r[1] > hi {
        return Err(ConfigError::Invalid {
            key,
            why: format!("range {r:?} must be finite, ordered and within [{lo}, {hi}]"),
        });
    }
    Ok(())
}

fn check(key: &'static str, ok: bool, why: impl Into<String>) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            key,
            why: why.into(),
        })
    }
}

impl EnvConfig {
    /// Parse and validate TOML.
    pub fn from_toml_str(s: &str) -> Result<Self, ConfigError> {
        let c: Self = toml::from_str(s)?;
        c.validate()?;
        Ok(c)
    }

    /// Read, parse and validate a TOML file.
    pub fn from_file(path: impl Into<PathBuf>) -> Result<Self, ConfigError> {
        let path = path.into();
        let s = std::fs::read_to_string(&path).map_err(|source| ConfigError::Io {
            path: path.clone(),
            source,
        })?;
        Self::from_toml_str(&s)
    }

    /// Policy period (s).
    pub fn policy_dt(&self) -> f64 {
        self.sim.dt * self.decimation as f64
    }

    /// Episode length in policy steps.
    pub fn max_episode_steps(&self) -> u64 {
        (self.episode_s / self.policy_dt()).round() as u64
    }

    /// Check every value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let preset = obs_layout(self.obs, self.action_space);
        for (i, t) in self.obs_extra.iter().enumerate() {
            check(
                "obs_extra",
                !preset.contains(*t) && !self.obs_extra[..i].contains(t),
                format!("{t:?} is already in the observation"),
            )?;
            check(
                "obs_extra",
                self.action_space == ActionSpaceKind::Cpg || !t.is_cpg(),
                format!("{t:?}: the Joint-PD baseline has no oscillators"),
            )?;
        }
        if let Some(c) = self.critic_obs {
            check(
                "critic_obs",
                !critic_only_terms(self).is_empty(),
                format!(
                    "{c:?} adds no term to obs = {:?}: leave critic_obs out",
                    self.obs
                ),
            )?;
        }
        check(
            "sim.dt",
            self.sim.dt.is_finite() && self.sim.dt > 0.0 && self.sim.dt <= 0.01,
            "must be in (0, 0.01] s",
        )?;
        check(
            "decimation",
            (1..=100).contains(&self.decimation),
            "must be in 1..=100",
        )?;
        check(
            "episode_s",
            self.episode_s.is_finite() && self.episode_s > 0.0,
            "must be positive",
        )?;
        check(
            "command.resample_s",
            self.command.resample_s.is_finite() && self.command.resample_s > 0.0,
            "must be positive",
        )?;
        check_range("command.vx", self.command.vx, -3.0, 3.0)?;
        check_range("command.vy", self.command.vy, -3.0, 3.0)?;
        check_range("command.yaw_rate", self.command.yaw_rate, -3.0, 3.0)?;
        check(
            "command.zero_prob",
            self.command
                .zero_prob
                .iter()
                .all(|p| p.is_finite() && (0.0..=1.0).contains(p)),
            format!(
                "{:?}: each probability must be in [0, 1]",
                self.command.zero_prob
            ),
        )?;
        if let Some(f) = self.command.feedback {
            f.validate().map_err(|e| ConfigError::Invalid {
                key: "command.feedback",
                why: e.0,
            })?;
        }
        if let Some(c) = self.command.curriculum {
            check_range("command.curriculum.vx", c.vx, -3.0, 3.0)?;
            check_range("command.curriculum.vy", c.vy, -3.0, 3.0)?;
            check_range("command.curriculum.yaw_rate", c.yaw_rate, -3.0, 3.0)?;
            check(
                "command.curriculum.iterations",
                c.iterations >= 1,
                "must be at least 1",
            )?;
        }
        check_range("cpg.h", self.cpg.h, 0.1, 0.38)?;
        check_range("cpg.g_c", self.cpg.g_c, 0.0, 0.2)?;
        check_range("cpg.g_p", self.cpg.g_p, 0.0, 0.05)?;
        check_range("cpg.init_r", self.cpg.init_r, 1.0, 2.0)?;
        check_range(
            "cpg.init_phi",
            self.cpg.init_phi,
            -std::f64::consts::PI,
            std::f64::consts::PI,
        )?;
        check_range(
            "cpg.init_phi_common",
            self.cpg.init_phi_common,
            -std::f64::consts::PI,
            std::f64::consts::PI,
        )?;
        let sigma = self.reward.sigma();
        check(
            "reward.sigma",
            sigma.is_finite() && sigma > 0.0,
            format!("{sigma}: the tracking kernel exp(−x²/σ) needs a finite σ > 0"),
        )?;
        if let Some(d) = self.cpg.psi_drift {
            check(
                "cpg.psi_drift.sigma_hz",
                d.sigma_hz.is_finite() && (0.0..=1.5).contains(&d.sigma_hz),
                "must be in [0, 1.5] Hz (ψ's own range)",
            )?;
            check(
                "cpg.psi_drift.tau_s",
                d.tau_s.is_finite() && d.tau_s > 0.0 && d.tau_s <= 1000.0,
                "must be in (0, 1000] s",
            )?;
        }
        check(
            "cpg.a",
            self.cpg.a.is_finite() && self.cpg.a > 0.0,
            "must be positive",
        )?;
        check(
            "cpg.d_step",
            self.cpg.d_step.is_finite() && (0.0..=0.3).contains(&self.cpg.d_step),
            "must be in [0, 0.3] m",
        )?;
        check(
            "cpg.min_h_minus_g_c",
            self.cpg.h[0] - self.cpg.g_c[0] >= self.cpg.min_h_minus_g_c - 1e-12,
            "the smallest h minus the smallest g_c is below the guard; no sample could satisfy it",
        )?;
        check(
            "track_filter_s",
            self.track_filter_s.is_finite() && (0.0..=10.0).contains(&self.track_filter_s),
            "must be in [0, 10] s",
        )?;
        check(
            "cpg.nominal_prob",
            (0.0..=1.0).contains(&self.cpg.nominal_prob),
            "must be in [0, 1]",
        )?;
        if self.cpg.nominal_prob > 0.0 {
            let [h, g_c] = self.cpg.nominal_h_g_c;
            let inside = |v: f64, r: Range| v.is_finite() && r[0] <= v && v <= r[1];
            check(
                "cpg.nominal_h_g_c",
                inside(h, self.cpg.h)
                    && inside(g_c, self.cpg.g_c)
                    && h - g_c >= self.cpg.min_h_minus_g_c - 1e-12,
                "must lie inside the h and g_c ranges with h − g_c ≥ min_h_minus_g_c",
            )?;
        }
        check(
            "gains",
            self.gains.kp >= 0.0 && self.gains.kd >= 0.0 && self.gains.torque_limit > 0.0,
            "kp, kd ≥ 0 and torque_limit > 0",
        )?;
        check(
            "joint_pd_scale",
            self.joint_pd_scale.is_finite() && self.joint_pd_scale > 0.0,
            "must be positive",
        )?;
        let r = &self.randomization;
        check_range("randomization.friction", r.friction, 0.0, 3.0)?;
        check_range("randomization.limb_mass_scale", r.limb_mass_scale, 0.1, 3.0)?;
        check_range(
            "randomization.added_base_mass",
            r.added_base_mass,
            0.0,
            50.0,
        )?;
        check(
            "randomization.push_interval_s",
            r.push_interval_s.is_finite() && r.push_interval_s >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            "randomization.push_max",
            r.push_max.is_finite() && r.push_max >= 0.0,
            "must be ≥ 0",
        )?;
        check(
            "eval_load_kg",
            self.eval_load_kg.is_finite() && (0.0..=100.0).contains(&self.eval_load_kg),
            "must be in [0, 100] kg",
        )?;
        check(
            "friction",
            self.friction.is_finite() && self.friction > 0.0,
            "must be positive",
        )?;
        check(
            "spawn_clearance",
            self.spawn_clearance.is_finite() && (0.0..=0.5).contains(&self.spawn_clearance),
            "must be in [0, 0.5] m",
        )?;
        if self.obs != ObsSpace::Full && self.action_space == ActionSpaceKind::JointPd {
            tracing::warn!(
                "Joint-PD with a non-full observation: the policy cannot see the joint state"
            );
        }
        Ok(())
    }
}

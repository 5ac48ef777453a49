//! What to evaluate ([`EvalSpec`], on-the-fly [`Change`]s) and the environment config for it.

use super::EvalError;
use actor::config::{ActionSpaceKind, EnvConfig};
use actor::env::obs_layout;
use deploy::obs::{ObsSpace, ObsTerm, ObsTermSpec};
use deploy::policy::{ActionSpace, PolicyError, PolicyFile};
use serde::Serialize;

/// Which on-the-fly parameter a [`Change`] sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Param {
    /// Body height h.
    H,
    /// Swing ground clearance g_c.
    GC,
}

/// Set `param` to `value` at time `t_s` (the user's command while walking).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Change {
    /// Time (s).
    pub t_s: f64,
    /// Parameter.
    pub param: Param,
    /// Value (m).
    pub value: f64,
}

/// What to evaluate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalSpec {
    /// Command (vx, vy, ωz), body frame.
    pub command: [f64; 3],
    /// Load added to the trunk (kg).
    pub load_kg: f64,
    /// Body height h (m); None keeps the config's range.
    pub h: Option<f64>,
    /// Swing clearance g_c (m); None keeps the config's range.
    pub g_c: Option<f64>,
    /// Number of seeds (one environment each).
    pub seeds: usize,
    /// Base seed.
    pub seed: u64,
    /// Episode duration (s).
    pub duration_s: f64,
    /// Start of the measurement window (s).
    pub measure_from_s: f64,
    /// On-the-fly parameter changes.
    pub schedule: Vec<Change>,
    /// Keep the training randomization (friction, masses, pushes) on.
    pub randomize: bool,
    /// Record environment 0 for the MCAP file and plots.
    pub record: bool,
    /// Gaussian noise added to the network output (the training exploration): empty or
    /// all 0 = deterministic, as deployed; one value for every action, or one per action
    /// (μ ×4, ω ×4, ψ ×4, the learner's per-action std).
    pub action_std: Vec<f64>,
    /// Score the reward's velocity-tracking terms against this command instead of
    /// `command` (the policy still sees `command`): what the training reward would pay
    /// for this gait if `reward_command` had been asked for. None = `command`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reward_command: Option<[f64; 3]>,
    /// The outer integral loop on the command (`deploy::feedback`, not in the paper):
    /// the policy sees command + trim, the figures and the reward are against
    /// `command`. None = the base config's `command.feedback` (normally off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feedback: Option<deploy::feedback::FeedbackConfig>,
}

impl Default for EvalSpec {
    fn default() -> Self {
        Self {
            command: [0.5, 0.0, 0.0],
            load_kg: 0.0,
            h: Some(0.30),
            g_c: Some(0.07),
            seeds: 10,
            seed: 1000,
            duration_s: 20.0,
            measure_from_s: 5.0,
            schedule: Vec::new(),
            randomize: false,
            record: false,
            action_std: Vec::new(),
            reward_command: None,
            feedback: None,
        }
    }
}

/// Which preset a policy's observation layout is, and the terms it appends to it (the
/// training config's `obs_extra`): the layout must be a preset, with the default
/// scaling, followed by zero or more further terms with the default scaling.
pub fn obs_space_of(
    policy: &PolicyFile,
) -> Result<(ObsSpace, Vec<ObsTerm>, ActionSpaceKind), EvalError> {
    let action = match policy.meta.action_space {
        ActionSpace::Cpg => ActionSpaceKind::Cpg,
        ActionSpace::JointPd => ActionSpaceKind::JointPd,
    };
    let want = policy.meta.obs_layout().map_err(PolicyError::from)?;
    // no preset is a prefix of another, so at most one matches
    for o in ObsSpace::ALL {
        let preset = obs_layout(o, action);
        let n = preset.terms().len();
        if want.terms().len() < n || want.terms()[..n] != preset.terms()[..] {
            continue;
        }
        let extra = &want.terms()[n..];
        if extra.iter().all(|t| *t == ObsTermSpec::new(t.name)) {
            return Ok((o, extra.iter().map(|t| t.name).collect(), action));
        }
    }
    Err(EvalError::Config(
        "the policy's observation layout is none of full/medium/minimal/minimal_no_contact \
         (optionally followed by obs_extra terms)"
            .into(),
    ))
}

/// The environment config for a policy and a spec, from a base config (the training
/// run's `env` section or the defaults).
pub fn env_config_for(
    policy: &PolicyFile,
    base: &EnvConfig,
    spec: &EvalSpec,
) -> Result<EnvConfig, EvalError> {
    let (obs, obs_extra, action) = obs_space_of(policy)?;
    let mut cfg = base.clone();
    cfg.obs = obs;
    cfg.obs_extra = obs_extra;
    // A training config's critic-only terms: an evaluation has no critic.
    cfg.critic_obs = None;
    // Nor a training aid's random start direction: robots start stepping straight ahead.
    cfg.cpg.init_phi_common = [0.0, 0.0];
    // Nor the training disturbance on ψ.
    cfg.cpg.psi_drift = None;
    cfg.action_space = action;
    cfg.command.vx = [spec.command[0]; 2];
    cfg.command.vy = [spec.command[1]; 2];
    cfg.command.yaw_rate = [spec.command[2]; 2];
    // The command is fixed: a training curriculum's start ranges and zeroed components
    // do not apply.
    cfg.command.curriculum = None;
    cfg.command.zero_prob = [0.0; 3];
    if spec.feedback.is_some() {
        cfg.command.feedback = spec.feedback;
    }
    cfg.command.resample_s = spec.duration_s + 10.0;
    cfg.episode_s = spec.duration_s + 10.0;
    cfg.eval_load_kg = spec.load_kg;
    cfg.randomization.enabled = spec.randomize;
    if spec.h.is_some() || spec.g_c.is_some() {
        // The setting asked for, in every episode.
        cfg.cpg.nominal_prob = 0.0;
    }
    if let Some(h) = spec.h {
        cfg.cpg.h = [h; 2];
    }
    if let Some(g) = spec.g_c {
        cfg.cpg.g_c = [g; 2];
    }
    if policy.meta.action_space == ActionSpace::Cpg {
        let d = policy.meta.foot_params().d_step;
        if (d - cfg.cpg.d_step).abs() > 1e-9 {
            return Err(EvalError::Config(format!(
                "policy d_step {d} differs from the environment's {}",
                cfg.cpg.d_step
            )));
        }
    }
    cfg.validate()
        .map_err(|e| EvalError::Config(e.to_string()))?;
    if let Some(c) = spec
        .schedule
        .iter()
        .find(|c| !(c.t_s.is_finite() && c.t_s >= 0.0 && c.value.is_finite() && c.value > 0.0))
    {
        return Err(EvalError::Config(format!(
            "change {:?} = {} at t = {} s: need a finite time ≥ 0 and a finite value > 0",
            c.param, c.value, c.t_s
        )));
    }
    if spec.seeds == 0 || !(spec.duration_s > spec.measure_from_s && spec.measure_from_s >= 0.0) {
        return Err(EvalError::Config(
            "need seeds ≥ 1 and 0 ≤ measure_from_s < duration_s".into(),
        ));
    }
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::zero_policy;

    #[test]
    fn obs_space_is_recognised() {
        for o in ObsSpace::ALL {
            let layout = obs_layout(o, ActionSpaceKind::Cpg);
            let meta = deploy::policy::PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
            let p = zero_policy(meta, layout.dim());
            assert_eq!(obs_space_of(&p).expect("known").0, o);
        }
        // a preset followed by obs_extra terms: both recovered
        let mut terms = obs_layout(ObsSpace::Full, ActionSpaceKind::Cpg)
            .terms()
            .to_vec();
        terms.push(ObsTermSpec::new(ObsTerm::CpgPhiSin));
        terms.push(ObsTermSpec::new(ObsTerm::CpgPhiCos));
        let dim = terms.iter().map(|t| t.dim).sum();
        let p = zero_policy(
            deploy::policy::PolicyMeta::a1(ActionSpace::Cpg, terms.clone()),
            dim,
        );
        let (o, extra, _) = obs_space_of(&p).expect("full + extras");
        assert_eq!(o, ObsSpace::Full);
        assert_eq!(extra, vec![ObsTerm::CpgPhiSin, ObsTerm::CpgPhiCos]);
        let e = env_config_for(&p, &EnvConfig::default(), &EvalSpec::default()).unwrap();
        assert_eq!(actor::env::policy_layout(&e).terms(), &terms[..]);
        // a preset's term in the wrong place is none of the layouts
        terms.swap(0, 1);
        let p = zero_policy(deploy::policy::PolicyMeta::a1(ActionSpace::Cpg, terms), dim);
        assert!(obs_space_of(&p).is_err());
    }
}

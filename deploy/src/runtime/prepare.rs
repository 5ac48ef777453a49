//! A verified policy turned into a controller and an inference network for the robot.

use super::RuntimeError;
use crate::command::{CommandLimits, VELOCITY_AXES};
use crate::controller::{ActionMapping, Controller, ControllerConfig};
use crate::cpg::CpgSetpoints;
use crate::feedback::FeedbackConfig;
use crate::model::LegGeometry;
use crate::obs::ObsLayout;
use crate::policy::{Mlp, PolicyFile};
use crate::NUM_JOINTS;

/// The inference half of a policy (moved to the policy thread).
pub(super) struct WorkerPolicy {
    pub(super) mlp: Mlp,
    pub(super) layout: ObsLayout,
    pub(super) nominal: [f64; NUM_JOINTS],
    pub(super) obs: Vec<f32>,
    /// The command box in use with this policy (set when it is offered).
    pub(super) limits: CommandLimits,
}

impl std::fmt::Debug for WorkerPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorkerPolicy")
            .field("obs_dim", &self.obs.len())
            .finish()
    }
}

/// A verified policy made ready for the robot off the real-time threads
/// ([`prepare_policy`]); see the [runtime module doc](crate::runtime) for when it is
/// installed.
#[derive(Debug)]
pub struct PreparedPolicy {
    pub(super) version: u64,
    pub(super) sha256: String,
    pub(super) pd_hz: u32,
    pub(super) policy_hz: u32,
    pub(super) controller: Controller,
    pub(super) kp: f64,
    pub(super) kd: f64,
    pub(super) stand_to: [f64; NUM_JOINTS],
    pub(super) policy_period_s: f64,
    pub(super) torque_limit: f64,
    /// The file's trained command box (None: the file does not say).
    pub(super) trained: Option<CommandLimits>,
    pub(super) worker: Box<WorkerPolicy>,
}

impl PreparedPolicy {
    /// The file's policy version.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// The file's SHA-256 of its tensors (hex).
    pub fn sha256(&self) -> &str {
        &self.sha256
    }
}

/// Check a (verified) policy for use on the robot and build its controller and network.
pub fn prepare_policy(policy: &PolicyFile) -> Result<PreparedPolicy, RuntimeError> {
    let layout = policy.meta.validate()?;
    let mlp = Mlp::new(policy)?;
    let ctl = &policy.meta.control;
    if ctl.pd_hz < ctl.policy_hz || ctl.pd_hz == 0 || ctl.policy_hz == 0 {
        return Err(RuntimeError::Config(format!(
            "pd_hz {} must be ≥ policy_hz {} > 0",
            ctl.pd_hz, ctl.policy_hz
        )));
    }
    if ctl.kp > crate::a1::wire::KP_MAX as f64 || ctl.kd > crate::a1::wire::KD_MAX as f64 {
        return Err(RuntimeError::Config("gains exceed the wire range".into()));
    }
    let config = controller_config(policy)?;
    let nominal = policy.meta.nominal_joint_pos;
    Ok(PreparedPolicy {
        version: policy.meta.policy_version,
        sha256: policy.meta.sha256_of_tensors.clone(),
        pd_hz: ctl.pd_hz,
        policy_hz: ctl.policy_hz,
        controller: Controller::new(config),
        kp: ctl.kp,
        kd: ctl.kd,
        stand_to: standing_pose(&config, &nominal),
        policy_period_s: 1.0 / ctl.policy_hz as f64,
        torque_limit: ctl.torque_limit,
        trained: CommandLimits::trained(&policy.meta),
        worker: Box::new(WorkerPolicy {
            mlp,
            obs: vec![0.0; layout.dim()],
            layout,
            nominal,
            limits: CommandLimits::default(),
        }),
    })
}

/// The limits a policy runs with: its trained box within the runtime's `base` box, or
/// `base` when the file does not say (logged). Command feedback on a velocity axis the
/// policy was trained at a single value is refused: the trim would ask it for a command
/// it never saw (a yaw trim on a forward-only policy slows it down).
pub fn effective_limits(
    base: &CommandLimits,
    trained: Option<&CommandLimits>,
    feedback: Option<&FeedbackConfig>,
) -> Result<CommandLimits, RuntimeError> {
    let Some(t) = trained else {
        tracing::warn!(
            ?base,
            "the policy file does not say what it was trained for (no trained_for): commands are clamped to the runtime's defaults"
        );
        return Ok(*base);
    };
    if let Some(f) = feedback {
        let fixed = t.fixed_axes();
        let ranges = [t.vx, t.vy, t.yaw_rate];
        for i in 0..3 {
            if fixed[i] && f.k_i[i] > 0.0 {
                return Err(RuntimeError::Config(format!(
                    "command feedback on {}: the policy was trained with {}* fixed at {} and cannot follow a trim there; set its gain to 0 (e.g. --command-feedback {})",
                    VELOCITY_AXES[i],
                    VELOCITY_AXES[i],
                    ranges[i][0],
                    (0..3)
                        .map(|j| if fixed[j] { "0".to_string() } else { f.k_i[j].to_string() })
                        .collect::<Vec<_>>()
                        .join(",")
                )));
            }
        }
    }
    Ok(base.intersect(t))
}

fn standing_pose(config: &ControllerConfig, nominal: &[f64; NUM_JOINTS]) -> [f64; NUM_JOINTS] {
    match config.mapping {
        ActionMapping::JointPd(_) => *nominal,
        ActionMapping::Cpg(_) => {
            let mut c = Controller::new(*config);
            if let Some(cpg) = c.cpg_mut() {
                cpg.set_setpoints(CpgSetpoints::STAND);
            }
            *c.tick(0.0)
        }
    }
}

/// Controller configuration from a policy file.
pub fn controller_config(p: &PolicyFile) -> Result<ControllerConfig, RuntimeError> {
    let m = &p.meta;
    let mapping = match (m.cpg_action_map(), m.joint_pd_action_map()) {
        (Some(c), _) => ActionMapping::Cpg(c),
        (None, Some(j)) => ActionMapping::JointPd(j),
        _ => {
            return Err(RuntimeError::Config(
                "policy has no usable action map".into(),
            ))
        }
    };
    Ok(ControllerConfig {
        a: m.cpg.a,
        foot: m.foot_params(),
        gains: m.pd_gains(),
        geom: LegGeometry::a1(),
        mapping,
    })
}

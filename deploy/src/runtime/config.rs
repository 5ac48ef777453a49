//! The runtime's own settings (everything else comes from the policy file).

use super::RealtimeRequest;
use crate::command::CommandLimits;
use crate::estimator::EstimatorConfig;
use crate::feedback::FeedbackConfig;
use crate::safety::SafetyConfig;

/// Runtime settings (everything else comes from the policy file).
#[derive(Debug, Clone)]
pub struct RuntimeConfig {
    /// Safety limits (rates and torque limit are overwritten from the policy file).
    pub safety: SafetyConfig,
    /// Estimator tunables.
    pub estimator: EstimatorConfig,
    /// Command clamp ranges.
    pub limits: CommandLimits,
    /// Raw `footForce` → Newtons and contact booleans: the robot's calibration, or the raw
    /// values taken as Newtons (`sim-a1`).
    pub contacts: crate::calibration::ContactSensing,
    /// Stand up as soon as a state arrives and start the policy when the ramp is done.
    pub autostart: bool,
    /// End the run after this long (None: until quit).
    pub max_seconds: Option<f64>,
    /// Largest rate of change of h and g_c (m/s): a commanded change is ramped, because
    /// a step in h is a step in every joint target (10 cm ≈ 0.5 rad at the knee, which
    /// trips the torque check and jolts the robot).
    pub foot_rate: f64,
    /// Outer integral loop on the velocity command ([`crate::feedback`], not in the
    /// paper; None = off): the policy thread feeds the network command + trim, with the
    /// estimator's velocity and the gyroscope's yaw rate as the measurement, reset
    /// whenever the robot is not walking, the result clamped to `limits`.
    pub feedback: Option<FeedbackConfig>,
    /// Real-time mode of the 1 kHz and policy threads ([`super::realtime`]; None = normal
    /// mode). Refused by the OS → normal mode, reported in [`super::RunReport::realtime`].
    pub realtime: Option<RealtimeRequest>,
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        Self {
            safety: SafetyConfig::default(),
            estimator: EstimatorConfig::default(),
            limits: CommandLimits::default(),
            contacts: crate::calibration::ContactSensing::default(),
            autostart: false,
            max_seconds: None,
            foot_rate: 0.1,
            feedback: None,
            realtime: None,
        }
    }
}

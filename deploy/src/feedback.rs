//! Command feedback: an optional outer integral loop around the policy's velocity
//! tracking. Not in the paper — a deployment-side addition, off unless configured.
//!
//! A trained policy tracks its command with a static bias (e.g. the shipped omni policy
//! turns at 0.48 rad/s when asked for 0.6, and side-steps with a small vx and ωz drift):
//! the paper's reward, exp(−e²/0.25), pays almost nothing for the last 0.1 of error, so
//! PPO leaves it (docs/results.md, result 3). The bias is static and the response is
//! monotonic (asked 0.7 / 0.8 rad/s it turns at 0.56 / 0.63), so the classical answer is
//! integral action on the command: the policy sees
//!
//! `c_policy = c + b`,  `ḃ = k_i ⊙ (c − v)`,  `|b_k| ≤ b_max,k`,
//!
//! where `c` is the operator's (vx*, vy*, ωz*) and `v` the measured body-frame (vx, vy,
//! ωz) — the estimator's velocity and the gyroscope on the robot, the simulator's state in
//! training and evaluation. The trim `b` is reset when the operator's command jumps (any
//! component by more than `reset_on_change`), because the bias belongs to one command;
//! the caller also resets it whenever the policy is not walking. Clamping `b` is the
//! anti-windup (a fall or a command the robot cannot reach does not wind it up beyond
//! `b_max`), and `c + b` is clamped to ±`c_max` (the trained command box; the robot
//! process also clamps it to its [`crate::command::CommandLimits`]).
//!
//! Use it only on axes the policy was trained to follow: a yaw trim fed to a policy
//! trained with ωz* = 0 is an input it never saw (docs/results.md, the robot stack).
//!
//! Pure arithmetic, no I/O, no allocation: [`CommandFeedback::update`] once per policy
//! step.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Gains and limits of the loop (module doc). TOML: `[env.command.feedback]` in a
/// training / evaluation config, `--command-feedback` on `eval` and `deploy`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FeedbackConfig {
    /// Integral gain per component (vx, vy, ωz), 1/s: the trim's rate per unit of error.
    pub k_i: [f64; 3],
    /// Largest |trim| per component (m/s, m/s, rad/s).
    pub b_max: [f64; 3],
    /// A jump of the operator's command by more than this (any component) resets the
    /// trim.
    pub reset_on_change: f64,
    /// The command the policy sees is clamped to ±c_max per axis (the paper's
    /// omnidirectional box, [−1, 1]³, by default): the trim never asks for more than
    /// the policy was trained on.
    pub c_max: [f64; 3],
}

impl Default for FeedbackConfig {
    /// k_i 1/s on every axis (the trim settles in a few seconds, far slower than a gait
    /// cycle, so the stride's velocity ripple averages out), |b| ≤ 0.3, reset on a jump
    /// of 0.05.
    fn default() -> Self {
        Self {
            k_i: [1.0; 3],
            b_max: [0.3; 3],
            reset_on_change: 0.05,
            c_max: [1.0; 3],
        }
    }
}

/// A configuration the loop cannot run with.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("command feedback: {0}")]
pub struct FeedbackError(pub String);

impl FeedbackConfig {
    /// The same gain on vx and vy (`k_lin`) and on ωz (`k_yaw`), the default limits.
    pub fn with_gains(k_lin: f64, k_yaw: f64) -> Self {
        Self {
            k_i: [k_lin, k_lin, k_yaw],
            ..Self::default()
        }
    }

    /// Parse the command-line form `K_VX,K_VY,K_YAW[,B_MAX]` (1/s per axis, and one
    /// limit for every axis), validated: `0,0,1` is a yaw-rate loop alone.
    pub fn parse(s: &str) -> Result<Self, FeedbackError> {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| FeedbackError(format!("{s:?}: {e}")))?;
        let mut f = match v.as_slice() {
            [kx, ky, kw] | [kx, ky, kw, _] => Self {
                k_i: [*kx, *ky, *kw],
                ..Self::default()
            },
            _ => {
                return Err(FeedbackError(format!(
                    "{s:?}: expected K_VX,K_VY,K_YAW[,B_MAX]"
                )))
            }
        };
        if let [_, _, _, b] = v.as_slice() {
            f.b_max = [*b; 3];
        }
        f.validate()?;
        Ok(f)
    }

    /// Gains and limits finite and ≥ 0, the reset threshold > 0.
    pub fn validate(&self) -> Result<(), FeedbackError> {
        for (name, v) in [
            ("k_i", self.k_i),
            ("b_max", self.b_max),
            ("c_max", self.c_max),
        ] {
            if v.iter().any(|x| !x.is_finite() || *x < 0.0) {
                return Err(FeedbackError(format!(
                    "{name} must be finite and >= 0, got {v:?}"
                )));
            }
        }
        if !(self.reset_on_change.is_finite() && self.reset_on_change > 0.0) {
            return Err(FeedbackError(format!(
                "reset_on_change must be finite and > 0, got {}",
                self.reset_on_change
            )));
        }
        Ok(())
    }
}

/// The loop's state: the trim `b` and the command it belongs to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandFeedback {
    /// Gains and limits.
    pub config: FeedbackConfig,
    b: [f64; 3],
    last_command: Option<[f64; 3]>,
}

impl CommandFeedback {
    /// A loop with zero trim.
    pub fn new(config: FeedbackConfig) -> Self {
        Self {
            config,
            b: [0.0; 3],
            last_command: None,
        }
    }

    /// Forget the trim (new episode, not walking, fall).
    pub fn reset(&mut self) {
        self.b = [0.0; 3];
        self.last_command = None;
    }

    /// The current trim `b` (vx, vy, ωz).
    pub fn trim(&self) -> [f64; 3] {
        self.b
    }

    /// The command the policy sees with the current trim (clamped to ±c_max), without
    /// integrating.
    pub fn policy_command(&self, command: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|k| {
            let m = self.config.c_max[k];
            (command[k] + self.b[k]).clamp(-m, m)
        })
    }

    /// One policy step of `dt` seconds: reset on a command jump, integrate the error
    /// `command − measured` (non-finite measurements are skipped, so a bad sample
    /// cannot poison the trim), and return the command the policy sees.
    pub fn update(&mut self, command: [f64; 3], measured: [f64; 3], dt: f64) -> [f64; 3] {
        if let Some(last) = self.last_command {
            let jump = (0..3).any(|k| (command[k] - last[k]).abs() > self.config.reset_on_change);
            if jump {
                self.b = [0.0; 3];
            }
        }
        self.last_command = Some(command);
        if dt.is_finite() && dt > 0.0 && measured.iter().all(|m| m.is_finite()) {
            for k in 0..3 {
                let lim = self.config.b_max[k];
                self.b[k] = (self.b[k] + self.config.k_i[k] * (command[k] - measured[k]) * dt)
                    .clamp(-lim, lim);
            }
        }
        self.policy_command(command)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A static plant with gain g and bias d per axis: v = g·c_policy + d. The integral
    /// loop's fixed point is v = c whatever g > 0 and d (while |b| stays below b_max),
    /// approached as (1 − k_i·g·dt)^n.
    #[test]
    fn integral_action_removes_a_static_bias() {
        let cfg = FeedbackConfig::with_gains(1.0, 1.0);
        let mut f = CommandFeedback::new(cfg);
        let g = [0.9, 0.95, 0.8];
        let d = [-0.02, 0.03, 0.0];
        let c = [0.5, 0.0, 0.6];
        let dt = 0.01;
        let mut p = c;
        for n in 0..5000 {
            let v: [f64; 3] = std::array::from_fn(|k| g[k] * p[k] + d[k]);
            p = f.update(c, v, dt);
            if n == 0 {
                // First step: b = k_i·(c − v)·dt exactly.
                for k in 0..3 {
                    let v0 = g[k] * c[k] + d[k];
                    assert!((f.trim()[k] - (c[k] - v0) * dt).abs() < 1e-15);
                }
            }
        }
        for k in 0..3 {
            let v = g[k] * p[k] + d[k];
            assert!((v - c[k]).abs() < 1e-9, "axis {k}: v {v} for {}", c[k]);
            // The closed-form trim: b = (c − d)/g − c.
            let b = (c[k] - d[k]) / g[k] - c[k];
            assert!((f.trim()[k] - b).abs() < 1e-8, "axis {k}: b {:?}", f.trim());
        }
    }

    #[test]
    fn trim_is_clamped_and_reset_on_a_command_jump() {
        let cfg = FeedbackConfig {
            k_i: [1.0, 1.0, 2.0],
            b_max: [0.1, 0.1, 0.2],
            reset_on_change: 0.05,
            c_max: [1.0, 1.0, 0.7],
        };
        let mut f = CommandFeedback::new(cfg);
        // A robot that does not move: the trim winds up to its limit, no further.
        for _ in 0..1000 {
            f.update([0.5, -0.5, 0.6], [0.0; 3], 0.01);
        }
        assert_eq!(f.trim(), [0.1, -0.1, 0.2]);
        // ωz* 0.6 + 0.2 is clamped to c_max 0.7.
        assert_eq!(f.policy_command([0.5, -0.5, 0.6]), [0.6, -0.6, 0.7]);
        // A small command change keeps it; a jump resets and integrates afresh.
        f.update([0.52, -0.5, 0.6], [0.0; 3], 0.01);
        assert_eq!(f.trim(), [0.1, -0.1, 0.2]);
        let p = f.update([0.52, -0.5, 0.0], [0.52, -0.5, 0.0], 0.01);
        assert_eq!(f.trim(), [0.0; 3]);
        assert_eq!(p, [0.52, -0.5, 0.0]);
        // Non-finite measurements and dt are skipped.
        f.update([0.52, -0.5, 0.0], [f64::NAN, 0.0, 0.0], 0.01);
        f.update([0.52, -0.5, 0.0], [0.0; 3], f64::NAN);
        assert_eq!(f.trim(), [0.0; 3]);
        f.reset();
        assert_eq!(f.trim(), [0.0; 3]);
    }

    #[test]
    fn zero_gain_is_the_identity() {
        let mut f = CommandFeedback::new(FeedbackConfig::with_gains(0.0, 0.0));
        for _ in 0..100 {
            assert_eq!(
                f.update([0.3, 0.1, -0.2], [0.0, 0.5, 1.0], 0.01),
                [0.3, 0.1, -0.2]
            );
        }
    }

    #[test]
    fn validation_refuses_bad_values() {
        assert!(FeedbackConfig::default().validate().is_ok());
        for bad in [
            FeedbackConfig {
                k_i: [-1.0, 0.0, 0.0],
                ..Default::default()
            },
            FeedbackConfig {
                b_max: [f64::NAN, 0.0, 0.0],
                ..Default::default()
            },
            FeedbackConfig {
                reset_on_change: 0.0,
                ..Default::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
        assert_eq!(
            FeedbackConfig::parse("0.5, 0.5, 2").unwrap(),
            FeedbackConfig::with_gains(0.5, 2.0)
        );
        assert_eq!(FeedbackConfig::parse("1,0,1").unwrap().k_i, [1.0, 0.0, 1.0]);
        assert_eq!(FeedbackConfig::parse("1,1,1,0.2").unwrap().b_max, [0.2; 3]);
        for bad in ["1", "1,1", "1,x,1", "1,1,1,1,1", "-1,1,1", "1,1,1,nan"] {
            assert!(FeedbackConfig::parse(bad).is_err(), "{bad}");
        }
        let err = toml_like_unknown_key();
        assert!(err.contains("unknown field"), "{err}");
    }

    /// Unknown keys are refused (serde's deny_unknown_fields; checked through JSON, the
    /// serde format this crate already depends on).
    fn toml_like_unknown_key() -> String {
        serde_json::from_str::<FeedbackConfig>(r#"{"k_i":[1,1,1],"gain":2}"#)
            .unwrap_err()
            .to_string()
    }
}

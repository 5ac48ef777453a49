//! Foot-contact calibration: the A1's `footForce` is a raw, per-foot, uncalibrated
//! reading, while the policies and the estimator were built against a simulator that
//! reports Newtons. A [`ContactCalibration`] maps each foot's raw value to a Newton
//! estimate and to the contact boolean the observation carries.
//!
//! Two readings per foot, taken by `deploy calibrate`: `offset`, with the robot hung (or
//! lying, legs folded) in Passive, and `loaded`, while it stands on all four feet, where
//! each foot carries about a quarter of the robot's weight ([`standing_foot_load_n`]).
//! Then
//!
//! `F_i = (raw_i − offset_i) · standing_load_n / (loaded_i − offset_i)` (N),
//! contact ⇔ `raw_i > threshold_i`,
//!
//! with `threshold_i` by default the raw value of the runtime's Newton threshold
//! ([`ContactCalibration::from_readings`]), so contacts and estimator see what they saw in
//! simulation. The file (TOML, unknown keys refused) is stored per robot next to its keys
//! and checked at start-up ([`ContactCalibration::load`]): its robot id must match, each
//! threshold must lie strictly between the foot's offset and loaded reading, and the two
//! readings must be at least [`MIN_SPAN`] apart.
//!
//! [`ContactSensing`] is what the runtime runs with: a calibration, or — for rehearsals
//! against `sim-a1`, which reports Newtons — the raw values taken as Newtons.

use crate::model::A1_MASS_KG;
use crate::NUM_LEGS;
use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// The file's `format` value.
pub const FORMAT: &str = "cpgrl-contact-calibration";
/// The file's `format_version`.
pub const FORMAT_VERSION: u32 = 1;
/// Smallest raw difference between a foot's loaded and unloaded readings: below it the
/// sensor did not see the load (a broken foot sensor or a robot that was not standing).
pub const MIN_SPAN: f64 = 3.0;
/// Foot force above which a foot is in contact, in Newtons (the simulator's threshold).
pub const CONTACT_THRESHOLD_N: f64 = 20.0;

/// A quarter of the A1's weight (N): what each foot carries when it stands still.
pub fn standing_foot_load_n() -> f64 {
    A1_MASS_KG * 9.81 / NUM_LEGS as f64
}

/// A calibration file that cannot be used.
#[derive(Debug, Error)]
pub enum CalibrationError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Not TOML of the calibration format (or an unknown key).
    #[error("{path}: not a contact calibration: {why}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message.
        why: String,
    },
    /// Made for another robot.
    #[error("{path}: calibration of robot {found:?}, this is robot {expected:?}")]
    OtherRobot {
        /// The file.
        path: String,
        /// Its robot id.
        found: String,
        /// `--robot-id`.
        expected: String,
    },
    /// A value out of range.
    #[error("contact calibration: {0}")]
    Invalid(String),
}

/// Per-foot raw readings and thresholds (legs in SDK order FR, FL, RR, RL).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContactCalibration {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`FORMAT_VERSION`].
    pub format_version: u32,
    /// The robot this was measured on (`deploy run --robot-id`).
    pub robot_id: String,
    /// Raw reading unloaded (hung or lying, Passive).
    pub offset: [f64; NUM_LEGS],
    /// Raw reading standing on four feet.
    pub loaded: [f64; NUM_LEGS],
    /// Contact when the raw reading is above this.
    pub threshold: [f64; NUM_LEGS],
    /// The load (N) per foot that `loaded` corresponds to.
    pub standing_load_n: f64,
    /// Standard deviation of the unloaded readings (raw; informative).
    #[serde(default)]
    pub offset_std: [f64; NUM_LEGS],
}

impl ContactCalibration {
    /// From the two readings: thresholds at the raw value of `threshold_n` Newtons.
    pub fn from_readings(
        robot_id: &str,
        offset: [f64; NUM_LEGS],
        offset_std: [f64; NUM_LEGS],
        loaded: [f64; NUM_LEGS],
        threshold_n: f64,
    ) -> Result<Self, CalibrationError> {
        let standing_load_n = standing_foot_load_n();
        if !(threshold_n > 0.0 && threshold_n < standing_load_n) {
            return Err(CalibrationError::Invalid(format!(
                "threshold {threshold_n} N must lie in (0, {standing_load_n:.1}) N"
            )));
        }
        let threshold = std::array::from_fn(|i| {
            offset[i] + threshold_n / standing_load_n * (loaded[i] - offset[i])
        });
        let c = Self {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            robot_id: robot_id.into(),
            offset,
            loaded,
            threshold,
            standing_load_n,
            offset_std,
        };
        c.validate()?;
        Ok(c)
    }

    /// Every value usable (module doc).
    pub fn validate(&self) -> Result<(), CalibrationError> {
        let bad = |s: String| Err(CalibrationError::Invalid(s));
        if self.format != FORMAT || self.format_version != FORMAT_VERSION {
            return bad(format!(
                "format {:?} version {} (expected {FORMAT:?} version {FORMAT_VERSION})",
                self.format, self.format_version
            ));
        }
        if !(self.standing_load_n.is_finite() && self.standing_load_n > 0.0) {
            return bad(format!(
                "standing_load_n {} must be > 0",
                self.standing_load_n
            ));
        }
        for (i, leg) in crate::LEG_NAMES.iter().enumerate() {
            let (o, l, t) = (self.offset[i], self.loaded[i], self.threshold[i]);
            if !(o.is_finite() && l.is_finite() && t.is_finite()) {
                return bad(format!("foot {leg}: values must be finite"));
            }
            if l - o < MIN_SPAN {
                return bad(format!(
                    "foot {leg}: loaded reading {l} is not at least {MIN_SPAN} above the unloaded {o} (was the robot standing? is the sensor alive?)"
                ));
            }
            if !(o < t && t < l) {
                return bad(format!(
                    "foot {leg}: threshold {t} is not between the unloaded reading {o} and the loaded {l}"
                ));
            }
        }
        Ok(())
    }

    /// Read and check a file made for `robot_id`.
    pub fn load(path: &Path, robot_id: &str) -> Result<Self, CalibrationError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Io {
            path: p.clone(),
            source,
        })?;
        let c: Self = toml::from_str(&text).map_err(|e| CalibrationError::Parse {
            path: p.clone(),
            why: e.message().to_string(),
        })?;
        if c.robot_id != robot_id {
            return Err(CalibrationError::OtherRobot {
                path: p,
                found: c.robot_id,
                expected: robot_id.into(),
            });
        }
        c.validate()?;
        Ok(c)
    }

    /// Write the file atomically (temporary file, fsync, rename).
    pub fn write_atomic(&self, path: &Path) -> Result<(), CalibrationError> {
        let text = toml::to_string(self).map_err(|e| CalibrationError::Invalid(e.to_string()))?;
        crate::policy::write_atomic_bytes(path, text.as_bytes()).map_err(|source| {
            CalibrationError::Io {
                path: path.display().to_string(),
                source,
            }
        })
    }

    /// Newton estimate of each foot's force.
    #[inline]
    pub fn newtons(&self, raw: [f64; NUM_LEGS]) -> [f64; NUM_LEGS] {
        std::array::from_fn(|i| {
            (raw[i] - self.offset[i]) * self.standing_load_n / (self.loaded[i] - self.offset[i])
        })
    }
}

/// How the runtime turns `footForce` into forces and contacts.
#[derive(Debug, Clone, PartialEq)]
pub enum ContactSensing {
    /// A robot's calibration.
    Calibrated(ContactCalibration),
    /// The raw values taken as Newtons, contact above `threshold_n` (`sim-a1`, which
    /// reports Newtons; `deploy run --uncalibrated`).
    Uncalibrated {
        /// Contact threshold (N).
        threshold_n: f64,
    },
}

impl Default for ContactSensing {
    fn default() -> Self {
        Self::Uncalibrated {
            threshold_n: CONTACT_THRESHOLD_N,
        }
    }
}

impl ContactSensing {
    /// Forces (N) and contact booleans from the raw readings.
    #[inline]
    pub fn sense(&self, raw: [f64; NUM_LEGS]) -> ([f64; NUM_LEGS], [bool; NUM_LEGS]) {
        match self {
            Self::Calibrated(c) => (
                c.newtons(raw),
                std::array::from_fn(|i| raw[i] > c.threshold[i]),
            ),
            Self::Uncalibrated { threshold_n } => (raw, raw.map(|f| f > *threshold_n)),
        }
    }

    /// `"calibrated"` or `"uncalibrated"` (the run's JSON).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Calibrated(_) => "calibrated",
            Self::Uncalibrated { .. } => "uncalibrated",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cal() -> ContactCalibration {
        ContactCalibration::from_readings(
            "a1",
            [10.0, 20.0, 30.0, 40.0],
            [0.5; 4],
            [19.0, 29.0, 39.0, 49.0],
            CONTACT_THRESHOLD_N,
        )
        .unwrap()
    }

    #[test]
    fn newtons_are_linear_through_both_readings() {
        let c = cal();
        let w = standing_foot_load_n();
        let f0 = c.newtons(c.offset);
        let f1 = c.newtons(c.loaded);
        for i in 0..4 {
            assert!(f0[i].abs() < 1e-12);
            assert!((f1[i] - w).abs() < 1e-9);
        }
        // Simulated sensor: raw = offset + 0.3 F  →  F back exactly.
        let raw = [
            10.0 + 0.3 * 50.0,
            20.0,
            30.0 + 0.3 * 7.0,
            40.0 + 0.3 * 100.0,
        ];
        let c = ContactCalibration::from_readings(
            "a1",
            [10.0, 20.0, 30.0, 40.0],
            [0.0; 4],
            [10.0, 20.0, 30.0, 40.0].map(|o| o + 0.3 * w),
            CONTACT_THRESHOLD_N,
        )
        .unwrap();
        let f = c.newtons(raw);
        for (got, want) in f.iter().zip([50.0, 0.0, 7.0, 100.0]) {
            assert!((got - want).abs() < 1e-9, "{got} vs {want}");
        }
        let (_, contact) = ContactSensing::Calibrated(c).sense(raw);
        assert_eq!(contact, [true, false, false, true]);
    }

    #[test]
    fn threshold_is_the_raw_value_of_the_newton_threshold() {
        let c = cal();
        let t_n = c.newtons(c.threshold);
        for v in t_n {
            assert!((v - CONTACT_THRESHOLD_N).abs() < 1e-9);
        }
    }

    #[test]
    fn bad_files_are_refused_with_the_reason() {
        let dir = std::env::temp_dir().join(format!("cpgrl-cal-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a1.contacts.toml");
        let c = cal();
        c.write_atomic(&path).unwrap();
        assert_eq!(ContactCalibration::load(&path, "a1").unwrap(), c);
        let e = ContactCalibration::load(&path, "a1-2").unwrap_err();
        assert!(matches!(e, CalibrationError::OtherRobot { .. }), "{e}");
        assert!(e.to_string().contains("\"a1-2\""), "{e}");

        let mut t = c.clone();
        t.threshold[2] = 5.0; // below the offset 30
        std::fs::write(&path, toml::to_string(&t).unwrap()).unwrap();
        let e = ContactCalibration::load(&path, "a1")
            .unwrap_err()
            .to_string();
        assert!(e.contains("foot RR") && e.contains("not between"), "{e}");

        let mut t = c.clone();
        t.loaded[0] = t.offset[0] + 1.0;
        t.threshold[0] = t.offset[0] + 0.5;
        std::fs::write(&path, toml::to_string(&t).unwrap()).unwrap();
        let e = ContactCalibration::load(&path, "a1")
            .unwrap_err()
            .to_string();
        assert!(e.contains("foot FR") && e.contains("standing"), "{e}");

        let text = toml::to_string(&c).unwrap() + "extra = 1\n";
        std::fs::write(&path, text).unwrap();
        let e = ContactCalibration::load(&path, "a1")
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field"), "{e}");

        let e = ContactCalibration::load(&dir.join("missing.toml"), "a1").unwrap_err();
        assert!(matches!(e, CalibrationError::Io { .. }));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn uncalibrated_sensing_is_the_simulator_threshold() {
        let (f, c) = ContactSensing::default().sense([0.0, 19.9, 20.1, 80.0]);
        assert_eq!(f, [0.0, 19.9, 20.1, 80.0]);
        assert_eq!(c, [false, false, true, true]);
    }
}

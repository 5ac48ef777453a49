//! Base linear-velocity estimator: a linear Kalman filter fusing the IMU acceleration
//! (prediction) with the leg-kinematics velocity of the feet in contact (measurement), as
//! legged-robot estimators do (e.g. Bloesch et al. 2012, MIT Cheetah's linear KF).
//!
//! State: the trunk-origin velocity in the world frame `v`, one variance per axis.
//! - **Predict** (every tick): `v ← v + (R f − g ẑ)·dt`, `P ← P + q_a²·dt`, where `f` is
//!   the accelerometer's specific force (body frame) and `R` the IMU orientation (body →
//!   world), so gravity is removed with the measured attitude.
//! - **Update** (per stance foot, contact force > threshold): the foot's *contact point*
//!   is assumed still, so the base moves at `v_body = v_roll − (J(q)·q̇ + ω × p_foot)`
//!   (`p_foot` the foot sphere's centre from
//!   [`crate::kinematics::LegKinematics::fk_trunk`], J the leg Jacobian; hip frames are
//!   parallel to the trunk); measurement `z = R v_body` with noise `σ_leg²`, `H = I`.
//!   `v_roll = ω_calf × (r_foot n)` is the centre's velocity over a sphere rolling
//!   without slip (n the ground normal in the body frame, `R⁻¹ ẑ`; ω_calf the calf link's
//!   angular velocity, `ω + q̇₁ x̂ + (q̇₂ + q̇₃) R_x(q₁) ŷ`): the stance calf pitches
//!   forward as the body passes over the foot, so the sphere rolls and its centre moves
//!   at ≈ ω_y·r_foot — taken as still, that reads 0.03–0.05 m/s low while walking
//!   (`EstimatorConfig::rolling_contact`, measured in `actor/tests/robot_estimator.rs`).
//!
//! With `H = I` and isotropic noises the covariance stays diagonal, so the filter is three
//! scalar filters — no matrices, no allocation. Output: `v` in the body and world frames,
//! plus a position (x, y integrated; z from the stance-leg kinematics) for visualisation.

use nalgebra::{UnitQuaternion, Vector3};

use crate::kinematics::LegKinematics;
use crate::model::LegGeometry;
use crate::rotation::unit_quat;
use crate::{NUM_JOINTS, NUM_LEGS};

/// Tunables.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorConfig {
    /// Accelerometer process noise (m/s² per √s of integration).
    pub accel_noise: f64,
    /// Leg-kinematics velocity noise per stance foot (m/s).
    pub leg_noise: f64,
    /// Foot force above which a foot counts as stance (LowState raw units).
    pub contact_threshold: f64,
    /// Gravity (m/s²).
    pub gravity: f64,
    /// Correct the stance-leg velocity for the rolling foot sphere (module doc); false:
    /// the sphere's centre is taken as still.
    pub rolling_contact: bool,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            // Chosen on the simulated A1's open-loop trot (actor/tests/robot_estimator.rs):
            // the leg measurement is the noisier one (impacts, slip at touchdown).
            accel_noise: 0.5,
            leg_noise: 0.3,
            contact_threshold: 20.0,
            gravity: 9.81,
            rolling_contact: true,
        }
    }
}

/// Estimate of one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimate {
    /// Base velocity, body frame (m/s).
    pub v_body: [f64; 3],
    /// Base velocity, world frame (m/s).
    pub v_world: [f64; 3],
    /// Base position (m): x, y integrated from v, z from the stance legs.
    pub pos: [f64; 3],
    /// Feet used in the update.
    pub stance: u8,
    /// Variance of v per axis.
    pub var: [f64; 3],
}

/// IMU and joint inputs of one tick.
#[derive(Debug, Clone, Copy)]
pub struct EstimatorInput<'a> {
    /// Orientation (w, x, y, z), body → world.
    pub quat: [f64; 4],
    /// Gyroscope (body, rad/s).
    pub gyro: [f64; 3],
    /// Accelerometer (specific force, body, m/s²).
    pub accel: [f64; 3],
    /// Joint angles.
    pub q: &'a [f64; NUM_JOINTS],
    /// Joint velocities.
    pub dq: &'a [f64; NUM_JOINTS],
    /// Foot forces (raw).
    pub foot_force: [f64; NUM_LEGS],
}

/// Rotation of a vector by a (w, x, y, z) quaternion and by its inverse (re-exported from
/// [`crate::rotation`]).
pub use crate::rotation::{quat_rotate, quat_rotate_inv};

/// The filter.
#[derive(Debug, Clone)]
pub struct Estimator {
    /// Tunables.
    pub config: EstimatorConfig,
    kin: LegKinematics,
    v: [f64; 3],
    var: [f64; 3],
    pos: [f64; 3],
}

impl Estimator {
    /// At rest, with a large initial variance.
    pub fn new(config: EstimatorConfig, geom: LegGeometry) -> Self {
        Self {
            config,
            kin: LegKinematics::new(geom),
            v: [0.0; 3],
            var: [1.0; 3],
            pos: [0.0; 3],
        }
    }

    /// Back to rest.
    pub fn reset(&mut self) {
        self.v = [0.0; 3];
        self.var = [1.0; 3];
        self.pos = [0.0; 3];
    }

    /// One tick of `dt` seconds. Non-finite inputs leave the estimate unchanged.
    pub fn update(&mut self, dt: f64, inp: &EstimatorInput<'_>) -> Estimate {
        let c = self.config;
        let finite = inp
            .quat
            .iter()
            .chain(&inp.gyro)
            .chain(&inp.accel)
            .chain(inp.q)
            .chain(inp.dq)
            .all(|v| v.is_finite())
            && dt.is_finite()
            && dt > 0.0;
        if !finite {
            return self.estimate(0);
        }
        let n = (inp.quat.iter().map(|v| v * v).sum::<f64>()).sqrt();
        let rot = if n > 1e-6 {
            unit_quat(inp.quat.map(|v| v / n))
        } else {
            UnitQuaternion::identity()
        };
        let gyro = Vector3::from(inp.gyro);
        // Predict.
        let a = rot * Vector3::from(inp.accel);
        let acc = [a.x, a.y, a.z - c.gravity];
        for k in 0..3 {
            self.v[k] += acc[k] * dt;
            self.var[k] += c.accel_noise * c.accel_noise * dt;
        }
        // Update with each stance foot.
        let r2 = c.leg_noise * c.leg_noise;
        let mut stance = 0u8;
        let mut z_sum = 0.0;
        // r_foot·n: the foot sphere's centre above its contact point, body frame.
        let r_n = rot.inverse_transform_vector(&Vector3::new(0.0, 0.0, self.kin.geom.foot_radius));
        for leg in 0..NUM_LEGS {
            let loaded = inp.foot_force[leg] > c.contact_threshold; // false for NaN
            if !loaded {
                continue;
            }
            let ql = [inp.q[3 * leg], inp.q[3 * leg + 1], inp.q[3 * leg + 2]];
            let dql = [inp.dq[3 * leg], inp.dq[3 * leg + 1], inp.dq[3 * leg + 2]];
            let p = Vector3::from(self.kin.fk_trunk(leg, ql));
            let jv = Vector3::from(self.kin.foot_velocity(leg, ql, dql));
            let mut vb = -(jv + gyro.cross(&p));
            if c.rolling_contact {
                let (s1, c1) = ql[0].sin_cos();
                let w23 = dql[1] + dql[2];
                let w_calf = gyro + Vector3::new(dql[0], w23 * c1, w23 * s1);
                vb += w_calf.cross(&r_n);
            }
            let z = rot * vb;
            for k in 0..3 {
                let gain = self.var[k] / (self.var[k] + r2);
                self.v[k] += gain * (z[k] - self.v[k]);
                self.var[k] *= 1.0 - gain;
            }
            let pw = rot * p;
            z_sum += -pw.z + self.kin.geom.foot_radius;
            stance += 1;
        }
        self.pos[0] += self.v[0] * dt;
        self.pos[1] += self.v[1] * dt;
        if stance > 0 {
            self.pos[2] = z_sum / stance as f64;
        }
        let mut e = self.estimate(stance);
        e.v_body = rot.inverse_transform_vector(&Vector3::from(self.v)).into();
        e
    }

    fn estimate(&self, stance: u8) -> Estimate {
        Estimate {
            v_body: self.v,
            v_world: self.v,
            pos: self.pos,
            stance,
            var: self.var,
        }
    }
}

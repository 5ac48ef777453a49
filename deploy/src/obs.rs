//! Observations: a vocabulary of named terms (the names are part of the policy-file
//! contract, `shared/design/policy_format.md`) and ordered layouts of them. Each term has
//! a dimension, a per-dimension scale and offset: `obs = (raw − offset)·scale`.
//! A policy file carries its own layout, so the actor, the evaluator and the robot all
//! rebuild exactly the vector the policy was trained on.
//!
//! The paper's three spaces are presets:
//! - **full**: command, base velocities, projected gravity, joint state, contacts, last
//!   action and all CPG states (r, ṙ, θ as sin/cos, θ̇, φ, φ̇);
//! - **medium**: full without joint state and last action;
//! - **minimal**: contact booleans and CPG states r, ṙ, θ (sin/cos), θ̇ only.
//!
//! θ is given as (sin θ, cos θ) in the presets: the raw phase jumps from 2π to 0 every
//! cycle, which a network sees as a discontinuity; `cpg_theta` stays available.
//! φ is raw in the presets (the paper's), wrapped to [−π, π]: it jumps at ±π, exactly
//! where walking backwards (φ = π) lives. `cpg_phi_sin` / `cpg_phi_cos` are the
//! continuous alternative, added to a preset by the env's `obs_extra`.
//! `cpg_h_gc` (not in the paper, whose policy does not observe them) is the foot
//! mapping's body height h and swing clearance g_c — the user's setpoints, known on the
//! robot — so a policy can compensate for them.

use crate::cpg::CpgState;
use crate::state::RobotState;
use crate::{NUM_JOINTS, NUM_LEGS};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use thiserror::Error;

/// The observation vocabulary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObsTerm {
    /// Commanded vx, vy (m/s) and yaw rate (rad/s), body frame.
    Command,
    /// Base linear velocity, body frame (m/s).
    BaseLinVel,
    /// Base angular velocity, body frame (rad/s).
    BaseAngVel,
    /// Unit gravity direction in the body frame.
    ProjectedGravity,
    /// Joint angle minus nominal (rad).
    JointPos,
    /// Joint velocity (rad/s).
    JointVel,
    /// 1.0 if the foot touches the ground.
    FootContact,
    /// Previous network output after clipping.
    LastAction,
    /// Oscillator amplitude r.
    CpgR,
    /// Amplitude rate ṙ.
    CpgRDot,
    /// Phase θ in [0, 2π).
    CpgTheta,
    /// sin θ.
    CpgThetaSin,
    /// cos θ.
    CpgThetaCos,
    /// Phase rate θ̇ (rad/s).
    CpgThetaDot,
    /// Orientation φ (rad).
    CpgPhi,
    /// Orientation rate φ̇ (rad/s).
    CpgPhiDot,
    /// sin φ (not in the presets; add with the env's `obs_extra`).
    CpgPhiSin,
    /// cos φ (not in the presets; add with the env's `obs_extra`).
    CpgPhiCos,
    /// The foot mapping's body height h and swing clearance g_c (m), the user's
    /// setpoints (not in the presets; add with the env's `obs_extra`).
    CpgHGc,
}

impl ObsTerm {
    /// Every term, in vocabulary order.
    pub const ALL: [ObsTerm; 19] = [
        ObsTerm::Command,
        ObsTerm::BaseLinVel,
        ObsTerm::BaseAngVel,
        ObsTerm::ProjectedGravity,
        ObsTerm::JointPos,
        ObsTerm::JointVel,
        ObsTerm::FootContact,
        ObsTerm::LastAction,
        ObsTerm::CpgR,
        ObsTerm::CpgRDot,
        ObsTerm::CpgTheta,
        ObsTerm::CpgThetaSin,
        ObsTerm::CpgThetaCos,
        ObsTerm::CpgThetaDot,
        ObsTerm::CpgPhi,
        ObsTerm::CpgPhiDot,
        ObsTerm::CpgPhiSin,
        ObsTerm::CpgPhiCos,
        ObsTerm::CpgHGc,
    ];

    /// Whether the term reads the oscillators (absent from the Joint-PD baseline's layouts).
    pub const fn is_cpg(self) -> bool {
        matches!(
            self,
            ObsTerm::CpgR
                | ObsTerm::CpgRDot
                | ObsTerm::CpgTheta
                | ObsTerm::CpgThetaSin
                | ObsTerm::CpgThetaCos
                | ObsTerm::CpgThetaDot
                | ObsTerm::CpgPhi
                | ObsTerm::CpgPhiDot
                | ObsTerm::CpgPhiSin
                | ObsTerm::CpgPhiCos
                | ObsTerm::CpgHGc
        )
    }

    /// Dimension of the term.
    pub const fn dim(self) -> usize {
        match self {
            ObsTerm::Command
            | ObsTerm::BaseLinVel
            | ObsTerm::BaseAngVel
            | ObsTerm::ProjectedGravity => 3,
            ObsTerm::JointPos | ObsTerm::JointVel | ObsTerm::LastAction => NUM_JOINTS,
            ObsTerm::CpgHGc => 2,
            _ => NUM_LEGS,
        }
    }

    /// Default (scale, offset) used by the presets, chosen so typical values are O(1).
    pub fn default_scaling(self) -> (PerDim, PerDim) {
        use PerDim::Scalar as S;
        let two_pi = 2.0 * PI as f32;
        match self {
            ObsTerm::Command => (PerDim::Vector(vec![2.0, 2.0, 0.25]), S(0.0)),
            ObsTerm::BaseLinVel => (S(2.0), S(0.0)),
            ObsTerm::BaseAngVel => (S(0.25), S(0.0)),
            ObsTerm::JointVel => (S(0.05), S(0.0)),
            ObsTerm::CpgR => (S(2.0), S(1.5)),
            ObsTerm::CpgRDot => (S(0.05), S(0.0)),
            ObsTerm::CpgTheta => (S(1.0 / PI as f32), S(PI as f32)),
            ObsTerm::CpgThetaDot => (S(2.0 / (two_pi * 4.5)), S(0.5 * two_pi * 4.5)),
            ObsTerm::CpgPhi => (S(1.0 / PI as f32), S(0.0)),
            ObsTerm::CpgPhiDot => (S(1.0 / (two_pi * 1.5)), S(0.0)),
            // Centred on the training ranges h ∈ [0.22, 0.32], g_c ∈ [0.07, 0.12].
            ObsTerm::CpgHGc => (
                PerDim::Vector(vec![10.0, 20.0]),
                PerDim::Vector(vec![0.27, 0.095]),
            ),
            _ => (S(1.0), S(0.0)),
        }
    }
}

/// A per-dimension number given either once for all dimensions or per dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PerDim {
    /// One value for every dimension.
    Scalar(f32),
    /// One value per dimension.
    Vector(Vec<f32>),
}

impl PerDim {
    /// The value for dimension `i`.
    pub fn get(&self, i: usize) -> f32 {
        match self {
            PerDim::Scalar(v) => *v,
            PerDim::Vector(v) => v[i],
        }
    }
    fn len_ok(&self, dim: usize) -> bool {
        match self {
            PerDim::Scalar(v) => v.is_finite(),
            PerDim::Vector(v) => v.len() == dim && v.iter().all(|x| x.is_finite()),
        }
    }
}

/// One entry of an observation layout (the policy file stores a list of these).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObsTermSpec {
    /// Term name.
    pub name: ObsTerm,
    /// Dimension (must equal the term's dimension).
    pub dim: usize,
    /// Scale applied after subtracting the offset.
    pub scale: PerDim,
    /// Offset subtracted from the raw value.
    pub offset: PerDim,
}

impl ObsTermSpec {
    /// A term with the default scaling.
    pub fn new(name: ObsTerm) -> Self {
        let (scale, offset) = name.default_scaling();
        Self {
            name,
            dim: name.dim(),
            scale,
            offset,
        }
    }
}

/// Errors in an observation layout.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ObsError {
    /// A term's declared dimension differs from the vocabulary's.
    #[error("observation term {name:?} has dim {got}, expected {expected}")]
    WrongDim {
        /// Term.
        name: ObsTerm,
        /// Declared.
        got: usize,
        /// Vocabulary.
        expected: usize,
    },
    /// A scale or offset has the wrong length or a non-finite value.
    #[error("observation term {0:?} has a scale/offset of the wrong length or non-finite")]
    BadScaling(ObsTerm),
    /// The layout has no terms.
    #[error("observation layout is empty")]
    Empty,
    /// The output buffer has the wrong size.
    #[error("observation buffer has length {got}, layout needs {expected}")]
    BufferSize {
        /// Given.
        got: usize,
        /// Needed.
        expected: usize,
    },
}

/// The paper's observation spaces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObsSpace {
    /// Everything.
    Full,
    /// No joint state, no last action.
    Medium,
    /// Contacts and CPG states only.
    Minimal,
    /// The minimal space without the contact booleans: CPG states only. The paper's
    /// ablation (a policy that only sees its own oscillators does not learn to walk).
    MinimalNoContact,
}

impl ObsSpace {
    /// Every preset, in declaration order.
    pub const ALL: [ObsSpace; 4] = [
        ObsSpace::Full,
        ObsSpace::Medium,
        ObsSpace::Minimal,
        ObsSpace::MinimalNoContact,
    ];
}

impl ObsSpace {
    /// The ordered terms of the preset.
    pub fn terms(self) -> Vec<ObsTerm> {
        use ObsTerm::*;
        let base = [Command, BaseLinVel, BaseAngVel, ProjectedGravity];
        let cpg = [CpgR, CpgRDot, CpgThetaSin, CpgThetaCos, CpgThetaDot];
        let phase = [CpgPhi, CpgPhiDot];
        match self {
            ObsSpace::Full => [
                &base[..],
                &[JointPos, JointVel, FootContact, LastAction],
                &cpg,
                &phase,
            ]
            .concat(),
            ObsSpace::Medium => [&base[..], &[FootContact], &cpg, &phase].concat(),
            ObsSpace::Minimal => [&[FootContact][..], &cpg].concat(),
            ObsSpace::MinimalNoContact => cpg.to_vec(),
        }
    }

    /// The preset as a validated layout with default scaling.
    pub fn layout(self) -> ObsLayout {
        ObsLayout::new(self.terms().into_iter().map(ObsTermSpec::new).collect())
            .expect("preset layouts are valid")
    }
}

/// Everything the observation builder reads.
#[derive(Debug, Clone, Copy)]
pub struct ObsInput<'a> {
    /// Robot state.
    pub robot: &'a RobotState,
    /// Oscillator state.
    pub cpg: &'a CpgState,
    /// Velocity command (vx, vy, yaw rate), body frame.
    pub command: [f64; 3],
    /// Previous network output after clipping.
    pub last_action: &'a [f32; 12],
    /// Nominal joint positions (subtracted from joint_pos).
    pub nominal_joint_pos: &'a [f64; NUM_JOINTS],
    /// The foot mapping's body height h and swing clearance g_c (m).
    pub foot_h_gc: [f64; 2],
}

/// A validated, ordered observation layout with its flattened scale and offset.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsLayout {
    terms: Vec<ObsTermSpec>,
    scale: Vec<f32>,
    offset: Vec<f32>,
}

impl ObsLayout {
    /// Validate a list of terms.
    pub fn new(terms: Vec<ObsTermSpec>) -> Result<Self, ObsError> {
        if terms.is_empty() {
            return Err(ObsError::Empty);
        }
        let mut scale = Vec::new();
        let mut offset = Vec::new();
        for t in &terms {
            if t.dim != t.name.dim() {
                return Err(ObsError::WrongDim {
                    name: t.name,
                    got: t.dim,
                    expected: t.name.dim(),
                });
            }
            if !t.scale.len_ok(t.dim) || !t.offset.len_ok(t.dim) {
                return Err(ObsError::BadScaling(t.name));
            }
            for i in 0..t.dim {
                scale.push(t.scale.get(i));
                offset.push(t.offset.get(i));
            }
        }
        Ok(Self {
            terms,
            scale,
            offset,
        })
    }

    /// The terms in order.
    pub fn terms(&self) -> &[ObsTermSpec] {
        &self.terms
    }

    /// Total dimension.
    pub fn dim(&self) -> usize {
        self.scale.len()
    }

    /// True when the layout contains `term`.
    pub fn contains(&self, term: ObsTerm) -> bool {
        self.terms.iter().any(|t| t.name == term)
    }

    /// Write the observation into `out` (length [`Self::dim`]). Does not allocate.
    pub fn build(&self, inp: &ObsInput<'_>, out: &mut [f32]) -> Result<(), ObsError> {
        if out.len() != self.dim() {
            return Err(ObsError::BufferSize {
                got: out.len(),
                expected: self.dim(),
            });
        }
        let mut k = 0;
        for t in &self.terms {
            let dst = &mut out[k..k + t.dim];
            write_raw(t.name, inp, dst);
            k += t.dim;
        }
        for ((o, s), off) in out.iter_mut().zip(&self.scale).zip(&self.offset) {
            *o = (*o - off) * s;
        }
        Ok(())
    }
}

/// Write `f` of each per-leg (or per-joint) value, as `f32`.
fn put_map(dst: &mut [f32], src: &[f64], f: impl Fn(f64) -> f64) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = f(*s) as f32;
    }
}

fn write_raw(term: ObsTerm, inp: &ObsInput<'_>, dst: &mut [f32]) {
    let r = inp.robot;
    let c = inp.cpg;
    let put = |dst: &mut [f32], src: &[f64]| put_map(dst, src, |v| v);
    match term {
        ObsTerm::Command => put(dst, &inp.command),
        ObsTerm::BaseLinVel => put(dst, &r.base_lin_vel),
        ObsTerm::BaseAngVel => put(dst, &r.base_ang_vel),
        ObsTerm::ProjectedGravity => put(dst, &r.projected_gravity()),
        ObsTerm::JointPos => {
            for (j, d) in dst.iter_mut().enumerate() {
                *d = (r.joint_pos[j] - inp.nominal_joint_pos[j]) as f32;
            }
        }
        ObsTerm::JointVel => put(dst, &r.joint_vel),
        ObsTerm::FootContact => {
            for (d, c) in dst.iter_mut().zip(&r.foot_contact) {
                *d = if *c { 1.0 } else { 0.0 };
            }
        }
        ObsTerm::LastAction => dst.copy_from_slice(inp.last_action),
        ObsTerm::CpgR => put(dst, &c.r),
        ObsTerm::CpgRDot => put(dst, &c.r_dot),
        ObsTerm::CpgTheta => put(dst, &c.theta),
        ObsTerm::CpgThetaSin => put_map(dst, &c.theta, f64::sin),
        ObsTerm::CpgThetaCos => put_map(dst, &c.theta, f64::cos),
        ObsTerm::CpgThetaDot => put(dst, &c.theta_dot),
        ObsTerm::CpgPhi => put(dst, &c.phi),
        ObsTerm::CpgPhiDot => put(dst, &c.phi_dot),
        ObsTerm::CpgPhiSin => put_map(dst, &c.phi, f64::sin),
        ObsTerm::CpgPhiCos => put_map(dst, &c.phi, f64::cos),
        ObsTerm::CpgHGc => put(dst, &inp.foot_h_gc),
    }
}

//! Rewards as tables of named terms (mujoco_playground's scales keyed by term name,
//! legged_gym's `_reward_<name>` functions): each [`Term`] ties the name it is logged under
//! to its weight in the config and its term function, so a name and its slot in the term
//! array cannot drift apart. One convention for every weight: it is signed (a penalty has
//! a negative weight), and the reward is Σₖ weightₖ · termₖ · dt, each product taken in
//! that order, with every weighted term logged separately.
//!
//! **Paper reward** (CPG-RL §III, each term × dt = 0.01):
//! `0.75·f(vx* − vx) + 0.75·f(vy* − vy) + 0.5·f(ωz* − ωz) − 2·vz² − 0.05·‖ω_xy‖²
//!  − 0.001·|τ·(q̇ᵗ − q̇ᵗ⁻¹)|`, with `f(x) = exp(−‖x‖²/0.25)`. Its config keys keep the
//! paper's way of writing the penalties, as magnitudes (`lin_vel_z = 2.0` is the paper's
//! `− 2·vz²`); loading negates them into signed weights.
//!
//! **Special reward** (legged_gym's A1 flat-terrain reward, for the Joint-PD baseline):
//! tracking lin 1.0 / ang 0.5 (σ 0.25), lin_vel_z −2, ang_vel_xy −0.05, torques −2e−4,
//! dof_acc −2.5e−7, feet_air_time 1.0, collision −1, action_rate −0.01,
//! dof_pos_limits −10, orientation 0, base_height 0 (target 0.25); total clipped at 0
//! ("only positive rewards"). Each term × dt; its config keys are the signed weights.

use deploy::model::joint_limits;
use deploy::{NUM_JOINTS, NUM_LEGS};
use serde::{Deserialize, Serialize};

/// Everything a reward term may read, for one environment at one policy step.
#[derive(Debug, Clone, Copy)]
pub struct RewardInput<'a> {
    /// Command (vx, vy, yaw rate), body frame.
    pub command: [f64; 3],
    /// Base linear velocity, body frame.
    pub lin_vel: [f64; 3],
    /// Base angular velocity, body frame.
    pub ang_vel: [f64; 3],
    /// Gravity direction in the body frame.
    pub projected_gravity: [f64; 3],
    /// Trunk height above the ground (m).
    pub base_height: f64,
    /// Joint torques applied at the last physics step.
    pub torque: &'a [f64; NUM_JOINTS],
    /// Joint velocities now.
    pub joint_vel: &'a [f64; NUM_JOINTS],
    /// Joint velocities at the previous policy step.
    pub prev_joint_vel: &'a [f64; NUM_JOINTS],
    /// Joint positions now.
    pub joint_pos: &'a [f64; NUM_JOINTS],
    /// Action now (clipped network output).
    pub action: &'a [f32; 12],
    /// Action at the previous policy step.
    pub prev_action: &'a [f32; 12],
    /// Number of thigh/calf (non-foot, non-trunk) ground contacts.
    pub collisions: usize,
    /// Feet that touched down during this policy step.
    pub first_contact: [bool; NUM_LEGS],
    /// Air time of each foot before the touch-down (s).
    pub air_time: [f64; NUM_LEGS],
    /// Policy period (s).
    pub dt: f64,
}

/// `f(x) = exp(−x²/σ)` — the paper's tracking kernel with σ = 0.25.
#[inline]
pub fn kernel(err_sq: f64, sigma: f64) -> f64 {
    (-err_sq / sigma).exp()
}

/// Tracking of the forward velocity: f(vx* − vx).
pub fn track_lin_vel_x(s: &RewardInput, sigma: f64) -> f64 {
    kernel((s.command[0] - s.lin_vel[0]).powi(2), sigma)
}
/// Tracking of the lateral velocity: f(vy* − vy).
pub fn track_lin_vel_y(s: &RewardInput, sigma: f64) -> f64 {
    kernel((s.command[1] - s.lin_vel[1]).powi(2), sigma)
}
/// Tracking of the planar velocity: f(‖v*_xy − v_xy‖) (legged_gym).
pub fn track_lin_vel_xy(s: &RewardInput, sigma: f64) -> f64 {
    kernel(
        (s.command[0] - s.lin_vel[0]).powi(2) + (s.command[1] - s.lin_vel[1]).powi(2),
        sigma,
    )
}
/// Tracking of the yaw rate: f(ωz* − ωz).
pub fn track_ang_vel_z(s: &RewardInput, sigma: f64) -> f64 {
    kernel((s.command[2] - s.ang_vel[2]).powi(2), sigma)
}
/// Vertical velocity squared, vz².
pub fn lin_vel_z(s: &RewardInput) -> f64 {
    s.lin_vel[2].powi(2)
}
/// Roll and pitch rate squared, ‖ω_xy‖².
pub fn ang_vel_xy(s: &RewardInput) -> f64 {
    s.ang_vel[0].powi(2) + s.ang_vel[1].powi(2)
}
/// The paper's work term |τ·(q̇ᵗ − q̇ᵗ⁻¹)|.
pub fn work(s: &RewardInput) -> f64 {
    let mut acc = 0.0;
    for j in 0..NUM_JOINTS {
        acc += s.torque[j] * (s.joint_vel[j] - s.prev_joint_vel[j]);
    }
    acc.abs()
}
/// Σ τ².
pub fn torques(s: &RewardInput) -> f64 {
    s.torque.iter().map(|t| t * t).sum()
}
/// Σ q̈² from the policy-step difference of joint velocities.
pub fn dof_acc(s: &RewardInput) -> f64 {
    (0..NUM_JOINTS)
        .map(|j| ((s.joint_vel[j] - s.prev_joint_vel[j]) / s.dt).powi(2))
        .sum()
}
/// legged_gym's feet air time: Σ over touch-downs of (air_time − 0.5), only while the
/// planar command is above 0.1 m/s.
pub fn feet_air_time(s: &RewardInput) -> f64 {
    if (s.command[0].powi(2) + s.command[1].powi(2)).sqrt() <= 0.1 {
        return 0.0;
    }
    (0..NUM_LEGS)
        .filter(|&l| s.first_contact[l])
        .map(|l| s.air_time[l] - 0.5)
        .sum()
}
/// Number of thigh/calf ground contacts.
pub fn collision(s: &RewardInput) -> f64 {
    s.collisions as f64
}
/// Σ (aᵗ⁻¹ − aᵗ)².
pub fn action_rate(s: &RewardInput) -> f64 {
    s.action
        .iter()
        .zip(s.prev_action)
        .map(|(a, b)| ((a - b) as f64).powi(2))
        .sum()
}
/// Distance outside the soft joint limits (90 % of the URDF range), summed.
pub fn dof_pos_limits(s: &RewardInput) -> f64 {
    let mut acc = 0.0;
    for j in 0..NUM_JOINTS {
        let (lo, hi) = joint_limits(j);
        let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo) * 0.9);
        let (slo, shi) = (mid - half, mid + half);
        let q = s.joint_pos[j];
        acc += (slo - q).max(0.0) + (q - shi).max(0.0);
    }
    acc
}
/// Tilt: ‖g_xy‖² of the projected gravity.
pub fn orientation(s: &RewardInput) -> f64 {
    s.projected_gravity[0].powi(2) + s.projected_gravity[1].powi(2)
}
/// (height − target)².
pub fn base_height(s: &RewardInput, target: f64) -> f64 {
    (s.base_height - target).powi(2)
}

/// The paper's weights, signed (the penalties negative). Serialized with the penalties as
/// the paper writes them, as positive magnitudes (`lin_vel_z = 2.0`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "PaperRewardFile", into = "PaperRewardFile")]
pub struct PaperReward {
    /// Weight of f(vx* − vx).
    pub track_lin_vel_x: f64,
    /// Weight of f(vy* − vy).
    pub track_lin_vel_y: f64,
    /// Weight of f(ωz* − ωz).
    pub track_ang_vel_z: f64,
    /// Weight of vz² (negative: a penalty; the config key holds its magnitude).
    pub lin_vel_z: f64,
    /// Weight of ‖ω_xy‖² (negative: a penalty; the config key holds its magnitude).
    pub ang_vel_xy: f64,
    /// Weight of |τ·Δq̇| (negative: a penalty; the config key holds its magnitude).
    pub work: f64,
    /// Kernel width σ of f.
    pub sigma: f64,
}

impl Default for PaperReward {
    fn default() -> Self {
        Self {
            track_lin_vel_x: 0.75,
            track_lin_vel_y: 0.75,
            track_ang_vel_z: 0.5,
            lin_vel_z: -2.0,
            ang_vel_xy: -0.05,
            work: -0.001,
            sigma: 0.25,
        }
    }
}

/// The paper reward as configs (`[env.reward]`, the run spec's JSON) write it: the
/// paper's numbers, its penalties as positive magnitudes (`lin_vel_z = 2.0` for
/// `− 2·vz²`). Converting to [`PaperReward`] negates the penalties (exactly, so the
/// signed weights are the bits the paper's `−w` gives).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct PaperRewardFile {
    track_lin_vel_x: f64,
    track_lin_vel_y: f64,
    track_ang_vel_z: f64,
    lin_vel_z: f64,
    ang_vel_xy: f64,
    work: f64,
    sigma: f64,
}

impl Default for PaperRewardFile {
    fn default() -> Self {
        PaperReward::default().into()
    }
}

impl From<PaperRewardFile> for PaperReward {
    fn from(f: PaperRewardFile) -> Self {
        Self {
            track_lin_vel_x: f.track_lin_vel_x,
            track_lin_vel_y: f.track_lin_vel_y,
            track_ang_vel_z: f.track_ang_vel_z,
            lin_vel_z: -f.lin_vel_z,
            ang_vel_xy: -f.ang_vel_xy,
            work: -f.work,
            sigma: f.sigma,
        }
    }
}

impl From<PaperReward> for PaperRewardFile {
    fn from(w: PaperReward) -> Self {
        Self {
            track_lin_vel_x: w.track_lin_vel_x,
            track_lin_vel_y: w.track_lin_vel_y,
            track_ang_vel_z: w.track_ang_vel_z,
            lin_vel_z: -w.lin_vel_z,
            ang_vel_xy: -w.ang_vel_xy,
            work: -w.work,
            sigma: w.sigma,
        }
    }
}

/// legged_gym's A1 "special" reward weights (signed, as legged_gym writes them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpecialReward {
    /// f(‖v*_xy − v_xy‖).
    pub track_lin_vel_xy: f64,
    /// f(ωz* − ωz).
    pub track_ang_vel_z: f64,
    /// vz².
    pub lin_vel_z: f64,
    /// ‖ω_xy‖².
    pub ang_vel_xy: f64,
    /// Σ τ².
    pub torques: f64,
    /// Σ q̈².
    pub dof_acc: f64,
    /// Feet air time.
    pub feet_air_time: f64,
    /// Thigh/calf contacts.
    pub collision: f64,
    /// Action rate.
    pub action_rate: f64,
    /// Soft joint limits.
    pub dof_pos_limits: f64,
    /// Tilt.
    pub orientation: f64,
    /// Base height error.
    pub base_height: f64,
    /// Base height target (m).
    pub base_height_target: f64,
    /// Kernel width σ.
    pub sigma: f64,
    /// Clip the total at 0 (legged_gym `only_positive_rewards`).
    pub only_positive: bool,
}

impl Default for SpecialReward {
    fn default() -> Self {
        Self {
            track_lin_vel_xy: 1.0,
            track_ang_vel_z: 0.5,
            lin_vel_z: -2.0,
            ang_vel_xy: -0.05,
            torques: -2e-4,
            dof_acc: -2.5e-7,
            feet_air_time: 1.0,
            collision: -1.0,
            action_rate: -0.01,
            dof_pos_limits: -10.0,
            orientation: 0.0,
            base_height: 0.0,
            base_height_target: 0.25,
            sigma: 0.25,
            only_positive: true,
        }
    }
}

/// One reward term of a reward whose weights are `W`: the name it is logged under, its
/// signed weight in `W` and its unweighted value. Its weighted value is
/// [`Term::weighted`].
pub struct Term<W> {
    /// Logged name (metrics.csv, the wire's term-sum names).
    pub name: &'static str,
    /// The term's signed weight in the config (negative for a penalty).
    pub weight: fn(&W) -> f64,
    /// The unweighted term (it may read parameters from the config, e.g. σ).
    pub value: fn(&RewardInput<'_>, &W) -> f64,
    /// A velocity-tracking term, re-scored by [`RewardConfig::retrack`].
    pub tracking: bool,
}

impl<W> Term<W> {
    /// weight · term · dt, multiplied in that order.
    #[inline]
    pub fn weighted(&self, w: &W, s: &RewardInput<'_>) -> f64 {
        (self.weight)(w) * (self.value)(s, w) * s.dt
    }
}

/// The paper reward's terms, in the order they are logged.
pub const PAPER_TABLE: [Term<PaperReward>; 6] = [
    Term {
        name: "track_lin_vel_x",
        weight: |w| w.track_lin_vel_x,
        value: |s, w| track_lin_vel_x(s, w.sigma),
        tracking: true,
    },
    Term {
        name: "track_lin_vel_y",
        weight: |w| w.track_lin_vel_y,
        value: |s, w| track_lin_vel_y(s, w.sigma),
        tracking: true,
    },
    Term {
        name: "track_ang_vel_z",
        weight: |w| w.track_ang_vel_z,
        value: |s, w| track_ang_vel_z(s, w.sigma),
        tracking: true,
    },
    Term {
        name: "lin_vel_z",
        weight: |w| w.lin_vel_z,
        value: |s, _| lin_vel_z(s),
        tracking: false,
    },
    Term {
        name: "ang_vel_xy",
        weight: |w| w.ang_vel_xy,
        value: |s, _| ang_vel_xy(s),
        tracking: false,
    },
    Term {
        name: "work",
        weight: |w| w.work,
        value: |s, _| work(s),
        tracking: false,
    },
];

/// The special reward's terms, in the order they are logged.
pub const SPECIAL_TABLE: [Term<SpecialReward>; 12] = [
    Term {
        name: "track_lin_vel_xy",
        weight: |w| w.track_lin_vel_xy,
        value: |s, w| track_lin_vel_xy(s, w.sigma),
        tracking: true,
    },
    Term {
        name: "track_ang_vel_z",
        weight: |w| w.track_ang_vel_z,
        value: |s, w| track_ang_vel_z(s, w.sigma),
        tracking: true,
    },
    Term {
        name: "lin_vel_z",
        weight: |w| w.lin_vel_z,
        value: |s, _| lin_vel_z(s),
        tracking: false,
    },
    Term {
        name: "ang_vel_xy",
        weight: |w| w.ang_vel_xy,
        value: |s, _| ang_vel_xy(s),
        tracking: false,
    },
    Term {
        name: "torques",
        weight: |w| w.torques,
        value: |s, _| torques(s),
        tracking: false,
    },
    Term {
        name: "dof_acc",
        weight: |w| w.dof_acc,
        value: |s, _| dof_acc(s),
        tracking: false,
    },
    Term {
        name: "feet_air_time",
        weight: |w| w.feet_air_time,
        value: |s, _| feet_air_time(s),
        tracking: false,
    },
    Term {
        name: "collision",
        weight: |w| w.collision,
        value: |s, _| collision(s),
        tracking: false,
    },
    Term {
        name: "action_rate",
        weight: |w| w.action_rate,
        value: |s, _| action_rate(s),
        tracking: false,
    },
    Term {
        name: "dof_pos_limits",
        weight: |w| w.dof_pos_limits,
        value: |s, _| dof_pos_limits(s),
        tracking: false,
    },
    Term {
        name: "orientation",
        weight: |w| w.orientation,
        value: |s, _| orientation(s),
        tracking: false,
    },
    Term {
        name: "base_height",
        weight: |w| w.base_height,
        value: |s, w| base_height(s, w.base_height_target),
        tracking: false,
    },
];

/// The names of a table's terms, in its order.
const fn names<W, const N: usize>(table: &[Term<W>; N]) -> [&'static str; N] {
    let mut out = [""; N];
    let mut k = 0;
    while k < N {
        out[k] = table[k].name;
        k += 1;
    }
    out
}

/// Names of the paper reward's logged terms, in the order [`RewardConfig::compute`]
/// writes them ([`PAPER_TABLE`]'s names).
pub const PAPER_TERMS: [&str; 6] = names(&PAPER_TABLE);
/// Names of the special reward's logged terms ([`SPECIAL_TABLE`]'s names).
pub const SPECIAL_TERMS: [&str; 12] = names(&SPECIAL_TABLE);

/// Largest number of terms of any reward.
pub const MAX_TERMS: usize = if PAPER_TABLE.len() > SPECIAL_TABLE.len() {
    PAPER_TABLE.len()
} else {
    SPECIAL_TABLE.len()
};

/// Write the weighted value of each term of `table` that `pick` selects into its slot
/// of `terms`; the other slots are left as they are.
fn weigh<W>(
    table: &[Term<W>],
    w: &W,
    s: &RewardInput<'_>,
    pick: impl Fn(&Term<W>) -> bool,
    terms: &mut [f64; MAX_TERMS],
) {
    for (slot, term) in terms.iter_mut().zip(table) {
        if pick(term) {
            *slot = term.weighted(w, s);
        }
    }
}

/// Which reward an environment uses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RewardConfig {
    /// The CPG-RL paper's reward.
    Paper(PaperReward),
    /// legged_gym's reward for the Joint-PD baseline.
    Special(SpecialReward),
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig::Paper(PaperReward::default())
    }
}

impl RewardConfig {
    /// Names of this reward's terms.
    pub fn term_names(&self) -> &'static [&'static str] {
        match self {
            RewardConfig::Paper(_) => &PAPER_TERMS,
            RewardConfig::Special(_) => &SPECIAL_TERMS,
        }
    }

    /// Kernel width σ of the tracking terms.
    pub fn sigma(&self) -> f64 {
        match self {
            RewardConfig::Paper(w) => w.sigma,
            RewardConfig::Special(w) => w.sigma,
        }
    }

    /// Compute the reward; writes each weighted term (already × dt) into `terms` and
    /// returns their sum (clipped at 0 for the special reward when configured).
    pub fn compute(&self, s: &RewardInput, terms: &mut [f64; MAX_TERMS]) -> f64 {
        *terms = [0.0; MAX_TERMS];
        match self {
            RewardConfig::Paper(w) => weigh(&PAPER_TABLE, w, s, |_| true, terms),
            RewardConfig::Special(w) => weigh(&SPECIAL_TABLE, w, s, |_| true, terms),
        }
        self.total(terms)
    }

    /// The reward of weighted terms: their sum (clipped at 0 for the special reward when
    /// configured) — what [`RewardConfig::compute`] returns.
    pub fn total(&self, terms: &[f64; MAX_TERMS]) -> f64 {
        let sum: f64 = terms[..self.term_names().len()].iter().sum();
        match self {
            RewardConfig::Special(w) if w.only_positive => sum.max(0.0),
            _ => sum,
        }
    }

    /// Score the velocity-tracking terms of `terms` ([`Term::tracking`]) again against
    /// another command `reference` and return the new [`RewardConfig::total`]; the other
    /// terms are kept (of them only feet_air_time's command gate reads the command, and it
    /// is not re-scored). With `reference` = the command the terms were computed for,
    /// `terms` is unchanged. `eval --reward-command` uses this to ask what the reward
    /// would pay for a gait if it had been asked for `reference`.
    pub fn retrack(
        &self,
        reference: [f64; 3],
        lin_vel: [f64; 3],
        ang_vel: [f64; 3],
        dt: f64,
        terms: &mut [f64; MAX_TERMS],
    ) -> f64 {
        const Z: [f64; NUM_JOINTS] = [0.0; NUM_JOINTS];
        const A: [f32; 12] = [0.0; 12];
        let s = RewardInput {
            command: reference,
            lin_vel,
            ang_vel,
            projected_gravity: [0.0, 0.0, -1.0],
            base_height: 0.0,
            torque: &Z,
            joint_vel: &Z,
            prev_joint_vel: &Z,
            joint_pos: &Z,
            action: &A,
            prev_action: &A,
            collisions: 0,
            first_contact: [false; NUM_LEGS],
            air_time: [0.0; NUM_LEGS],
            dt,
        };
        match self {
            RewardConfig::Paper(w) => weigh(&PAPER_TABLE, w, &s, |t| t.tracking, terms),
            RewardConfig::Special(w) => weigh(&SPECIAL_TABLE, w, &s, |t| t.tracking, terms),
        }
        self.total(terms)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn input<'a>(
        torque: &'a [f64; 12],
        qd: &'a [f64; 12],
        qd_prev: &'a [f64; 12],
        q: &'a [f64; 12],
        a: &'a [f32; 12],
        a_prev: &'a [f32; 12],
    ) -> RewardInput<'a> {
        RewardInput {
            command: [0.5, 0.1, 0.2],
            lin_vel: [0.4, -0.1, 0.05],
            ang_vel: [0.3, -0.2, 0.5],
            projected_gravity: [0.1, 0.0, -0.99],
            base_height: 0.27,
            torque,
            joint_vel: qd,
            prev_joint_vel: qd_prev,
            joint_pos: q,
            action: a,
            prev_action: a_prev,
            collisions: 1,
            first_contact: [true, false, true, false],
            air_time: [0.6, 0.0, 0.3, 0.0],
            dt: 0.01,
        }
    }

    #[test]
    fn paper_terms_match_hand_computation() {
        let mut torque = [0.0; 12];
        torque[1] = 10.0;
        torque[4] = -5.0;
        let mut qd = [0.0; 12];
        qd[1] = 2.0;
        qd[4] = 1.0;
        let mut qd_prev = [0.0; 12];
        qd_prev[1] = 1.0;
        qd_prev[4] = 3.0;
        let q = deploy::model::NOMINAL_JOINT_POS;
        let (a, ap) = ([0.0f32; 12], [0.0f32; 12]);
        let s = input(&torque, &qd, &qd_prev, &q, &a, &ap);
        let mut t = [0.0; MAX_TERMS];
        let total = RewardConfig::Paper(PaperReward::default()).compute(&s, &mut t);
        // f(x) = exp(−x²/0.25): vx err 0.1 → e^{−0.04}; vy err 0.2 → e^{−0.16}; ωz err −0.3 → e^{−0.36}.
        let want = [
            0.75 * (-0.04f64).exp() * 0.01,
            0.75 * (-0.16f64).exp() * 0.01,
            0.5 * (-0.36f64).exp() * 0.01,
            -2.0 * 0.0025 * 0.01,
            -0.05 * (0.09 + 0.04) * 0.01,
            // τ·Δq̇ = 10·(2−1) + (−5)·(1−3) = 20 → |20|.
            -0.001 * 20.0 * 0.01,
        ];
        for k in 0..6 {
            assert!(
                (t[k] - want[k]).abs() < 1e-15,
                "term {} {} vs {}",
                PAPER_TERMS[k],
                t[k],
                want[k]
            );
        }
        assert!((total - want.iter().sum::<f64>()).abs() < 1e-15);
    }

    #[test]
    fn special_terms_match_hand_computation() {
        let torque = [2.0; 12];
        let qd = [1.0; 12];
        let qd_prev = [0.5; 12];
        let mut q = deploy::model::NOMINAL_JOINT_POS;
        q[2] = -2.69; // calf beyond the soft limit
        let a = [0.5f32; 12];
        let ap = [0.0f32; 12];
        let s = input(&torque, &qd, &qd_prev, &q, &a, &ap);
        let w = SpecialReward {
            only_positive: false,
            ..SpecialReward::default()
        };
        let mut t = [0.0; MAX_TERMS];
        RewardConfig::Special(w).compute(&s, &mut t);
        let dt = 0.01;
        assert!((t[0] - (-(0.01 + 0.04) / 0.25f64).exp() * dt).abs() < 1e-15);
        assert!((t[4] - (-2e-4 * 48.0 * dt)).abs() < 1e-15, "Σ τ² = 12·4");
        assert!(
            (t[5] - (-2.5e-7 * 12.0 * 2500.0 * dt)).abs() < 1e-15,
            "q̈ = 0.5/0.01 = 50"
        );
        assert!(
            (t[6] - ((0.6 - 0.5) + (0.3 - 0.5)) * dt).abs() < 1e-15,
            "air time"
        );
        assert!((t[7] + dt).abs() < 1e-15, "one collision × −1");
        assert!((t[8] - (-0.01 * 12.0 * 0.25 * dt)).abs() < 1e-12);
        // Calf soft range: mid −1.8064, half 0.7083 → lower soft limit −2.5147; excess 0.1753.
        let (lo, hi) = deploy::model::JOINT_LIMITS[2];
        let soft_lo = 0.5 * (lo + hi) - 0.45 * (hi - lo);
        assert!((t[9] - (-10.0 * (soft_lo + 2.69) * dt)).abs() < 1e-12);
        // Clipping at zero.
        let mut bad = s;
        bad.collisions = 100;
        assert_eq!(
            RewardConfig::Special(SpecialReward::default()).compute(&bad, &mut t),
            0.0
        );
    }

    #[test]
    fn retrack_rescores_only_the_tracking_terms() {
        let torque = [3.0; 12];
        let qd = [1.0; 12];
        let qd_prev = [0.5; 12];
        let q = deploy::model::NOMINAL_JOINT_POS;
        let (a, ap) = ([0.2f32; 12], [0.0f32; 12]);
        let s = input(&torque, &qd, &qd_prev, &q, &a, &ap);
        for cfg in [
            RewardConfig::Paper(PaperReward::default()),
            RewardConfig::Special(SpecialReward {
                only_positive: false,
                ..SpecialReward::default()
            }),
        ] {
            let mut t = [0.0; MAX_TERMS];
            let total = cfg.compute(&s, &mut t);
            // Against the command the terms were computed for: nothing changes.
            let mut same = t;
            let again = cfg.retrack(s.command, s.lin_vel, s.ang_vel, s.dt, &mut same);
            assert_eq!(same, t);
            assert!((again - total).abs() < 1e-15);
            // Against the velocity itself: every tracking kernel is 1, penalties kept.
            let mut exact = t;
            let at_v = [s.lin_vel[0], s.lin_vel[1], s.ang_vel[2]];
            let r = cfg.retrack(at_v, s.lin_vel, s.ang_vel, s.dt, &mut exact);
            let n_track = match cfg {
                RewardConfig::Paper(_) => 3,
                RewardConfig::Special(_) => 2,
            };
            assert_eq!(exact[n_track..], t[n_track..]);
            assert!(exact[0] > t[0] && exact[1] > t[1]);
            let want_track: f64 = match cfg {
                RewardConfig::Paper(w) => {
                    (w.track_lin_vel_x + w.track_lin_vel_y + w.track_ang_vel_z) * s.dt
                }
                RewardConfig::Special(w) => (w.track_lin_vel_xy + w.track_ang_vel_z) * s.dt,
            };
            let penalties: f64 = t[n_track..].iter().sum();
            assert!((r - (want_track + penalties)).abs() < 1e-15);
        }
    }

    /// The reward as configs describe it, before the tables: the paper's penalties as
    /// magnitudes ([`PaperRewardFile`], the old `PaperReward`).
    enum OldReward {
        Paper(PaperRewardFile),
        Special(SpecialReward),
    }

    /// The positional formulas the tables replaced, transcribed as the reference.
    fn old_compute(cfg: &OldReward, s: &RewardInput, terms: &mut [f64; MAX_TERMS]) -> f64 {
        *terms = [0.0; MAX_TERMS];
        let dt = s.dt;
        match cfg {
            OldReward::Paper(w) => {
                terms[0] = w.track_lin_vel_x * track_lin_vel_x(s, w.sigma) * dt;
                terms[1] = w.track_lin_vel_y * track_lin_vel_y(s, w.sigma) * dt;
                terms[2] = w.track_ang_vel_z * track_ang_vel_z(s, w.sigma) * dt;
                terms[3] = -w.lin_vel_z * lin_vel_z(s) * dt;
                terms[4] = -w.ang_vel_xy * ang_vel_xy(s) * dt;
                terms[5] = -w.work * work(s) * dt;
            }
            OldReward::Special(w) => {
                terms[0] = w.track_lin_vel_xy * track_lin_vel_xy(s, w.sigma) * dt;
                terms[1] = w.track_ang_vel_z * track_ang_vel_z(s, w.sigma) * dt;
                terms[2] = w.lin_vel_z * lin_vel_z(s) * dt;
                terms[3] = w.ang_vel_xy * ang_vel_xy(s) * dt;
                terms[4] = w.torques * torques(s) * dt;
                terms[5] = w.dof_acc * dof_acc(s) * dt;
                terms[6] = w.feet_air_time * feet_air_time(s) * dt;
                terms[7] = w.collision * collision(s) * dt;
                terms[8] = w.action_rate * action_rate(s) * dt;
                terms[9] = w.dof_pos_limits * dof_pos_limits(s) * dt;
                terms[10] = w.orientation * orientation(s) * dt;
                terms[11] = w.base_height * base_height(s, w.base_height_target) * dt;
            }
        }
        old_total(cfg, terms)
    }

    fn old_total(cfg: &OldReward, terms: &[f64; MAX_TERMS]) -> f64 {
        let n = match cfg {
            OldReward::Paper(_) => 6,
            OldReward::Special(_) => 12,
        };
        let sum: f64 = terms[..n].iter().sum();
        match cfg {
            OldReward::Special(w) if w.only_positive => sum.max(0.0),
            _ => sum,
        }
    }

    fn old_retrack(
        cfg: &OldReward,
        reference: [f64; 3],
        lin_vel: [f64; 3],
        ang_vel: [f64; 3],
        dt: f64,
        terms: &mut [f64; MAX_TERMS],
    ) -> f64 {
        let (z, a) = ([0.0; NUM_JOINTS], [0.0f32; 12]);
        let mut s = input(&z, &z, &z, &z, &a, &a);
        (s.command, s.lin_vel, s.ang_vel, s.dt) = (reference, lin_vel, ang_vel, dt);
        match cfg {
            OldReward::Paper(w) => {
                terms[0] = w.track_lin_vel_x * track_lin_vel_x(&s, w.sigma) * dt;
                terms[1] = w.track_lin_vel_y * track_lin_vel_y(&s, w.sigma) * dt;
                terms[2] = w.track_ang_vel_z * track_ang_vel_z(&s, w.sigma) * dt;
            }
            OldReward::Special(w) => {
                terms[0] = w.track_lin_vel_xy * track_lin_vel_xy(&s, w.sigma) * dt;
                terms[1] = w.track_ang_vel_z * track_ang_vel_z(&s, w.sigma) * dt;
            }
        }
        old_total(cfg, terms)
    }

    /// A weight of any sign over eight decades, sometimes ±0.
    fn random_weight(rng: &mut ChaCha8Rng) -> f64 {
        match rng.random_range(0..10) {
            0 => 0.0,
            1 => -0.0,
            _ => {
                let m = 10f64.powf(rng.random_range(-7.0..1.0));
                if rng.random_bool(0.5) {
                    m
                } else {
                    -m
                }
            }
        }
    }

    fn random_vec3(rng: &mut ChaCha8Rng, r: f64) -> [f64; 3] {
        std::array::from_fn(|_| rng.random_range(-r..=r))
    }

    #[test]
    fn tables_match_the_old_positional_formulas_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(25);
        for case in 0..20_000 {
            let torque: [f64; 12] = std::array::from_fn(|_| rng.random_range(-33.5..=33.5));
            let qd: [f64; 12] = std::array::from_fn(|_| rng.random_range(-20.0..=20.0));
            let qd_prev: [f64; 12] = std::array::from_fn(|_| rng.random_range(-20.0..=20.0));
            let q: [f64; 12] = std::array::from_fn(|j| {
                let (lo, hi) = joint_limits(j);
                rng.random_range(lo - 0.3..=hi + 0.3)
            });
            let a: [f32; 12] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
            let ap: [f32; 12] = std::array::from_fn(|_| rng.random_range(-1.0..=1.0));
            let mut s = input(&torque, &qd, &qd_prev, &q, &a, &ap);
            // Sometimes a command below feet_air_time's 0.1 m/s gate.
            let scale = if rng.random_bool(0.2) { 0.05 } else { 1.2 };
            s.command = random_vec3(&mut rng, scale);
            s.lin_vel = random_vec3(&mut rng, 1.5);
            s.ang_vel = random_vec3(&mut rng, 2.0);
            s.projected_gravity = random_vec3(&mut rng, 1.0);
            s.base_height = rng.random_range(0.0..=0.5);
            s.collisions = rng.random_range(0..=8);
            s.first_contact = std::array::from_fn(|_| rng.random_bool(0.5));
            s.air_time = std::array::from_fn(|_| rng.random_range(0.0..=1.0));
            s.dt = match case % 3 {
                0 => 0.01,
                1 => 0.005,
                _ => rng.random_range(0.001..=0.05),
            };
            let sigma = rng.random_range(0.05..=1.0);
            let file = PaperRewardFile {
                track_lin_vel_x: random_weight(&mut rng),
                track_lin_vel_y: random_weight(&mut rng),
                track_ang_vel_z: random_weight(&mut rng),
                lin_vel_z: random_weight(&mut rng),
                ang_vel_xy: random_weight(&mut rng),
                work: random_weight(&mut rng),
                sigma,
            };
            let special = SpecialReward {
                track_lin_vel_xy: random_weight(&mut rng),
                track_ang_vel_z: random_weight(&mut rng),
                lin_vel_z: random_weight(&mut rng),
                ang_vel_xy: random_weight(&mut rng),
                torques: random_weight(&mut rng),
                dof_acc: random_weight(&mut rng),
                feet_air_time: random_weight(&mut rng),
                collision: random_weight(&mut rng),
                action_rate: random_weight(&mut rng),
                dof_pos_limits: random_weight(&mut rng),
                orientation: random_weight(&mut rng),
                base_height: random_weight(&mut rng),
                base_height_target: rng.random_range(0.1..=0.4),
                sigma,
                only_positive: rng.random_bool(0.5),
            };
            let pairs = [
                (OldReward::Paper(file), RewardConfig::Paper(file.into())),
                (OldReward::Special(special), RewardConfig::Special(special)),
            ];
            for (old, new) in &pairs {
                let (mut t_old, mut t_new) = ([f64::NAN; MAX_TERMS], [f64::NAN; MAX_TERMS]);
                let r_old = old_compute(old, &s, &mut t_old);
                let r_new = new.compute(&s, &mut t_new);
                assert_eq!(
                    t_new.map(f64::to_bits),
                    t_old.map(f64::to_bits),
                    "case {case}"
                );
                assert_eq!(r_new.to_bits(), r_old.to_bits(), "case {case}");
                let reference = random_vec3(&mut rng, 1.2);
                let (v, w) = (random_vec3(&mut rng, 1.5), random_vec3(&mut rng, 2.0));
                let r_old = old_retrack(old, reference, v, w, s.dt, &mut t_old);
                let r_new = new.retrack(reference, v, w, s.dt, &mut t_new);
                assert_eq!(
                    t_new.map(f64::to_bits),
                    t_old.map(f64::to_bits),
                    "case {case}"
                );
                assert_eq!(r_new.to_bits(), r_old.to_bits(), "case {case}");
            }
        }
    }

    #[test]
    fn term_names_are_the_tables_names_in_the_logged_order() {
        let paper = [
            "track_lin_vel_x",
            "track_lin_vel_y",
            "track_ang_vel_z",
            "lin_vel_z",
            "ang_vel_xy",
            "work",
        ];
        let special = [
            "track_lin_vel_xy",
            "track_ang_vel_z",
            "lin_vel_z",
            "ang_vel_xy",
            "torques",
            "dof_acc",
            "feet_air_time",
            "collision",
            "action_rate",
            "dof_pos_limits",
            "orientation",
            "base_height",
        ];
        assert_eq!(PAPER_TERMS, paper);
        assert_eq!(SPECIAL_TERMS, special);
        assert_eq!(RewardConfig::default().term_names(), &paper);
        assert_eq!(
            RewardConfig::Special(SpecialReward::default()).term_names(),
            &special
        );
        assert_eq!(MAX_TERMS, 12);
    }

    #[test]
    fn paper_config_keys_hold_the_penalty_magnitudes() {
        // The serialized default is what it was when the struct stored the magnitudes.
        let json = serde_json::to_string(&RewardConfig::default()).unwrap();
        assert_eq!(
            json,
            r#"{"kind":"paper","track_lin_vel_x":0.75,"track_lin_vel_y":0.75,"track_ang_vel_z":0.5,"lin_vel_z":2.0,"ang_vel_xy":0.05,"work":0.001,"sigma":0.25}"#
        );
        assert_eq!(
            serde_json::from_str::<RewardConfig>(&json).unwrap(),
            RewardConfig::default()
        );
        let c: RewardConfig = toml::from_str("kind = \"paper\"\nlin_vel_z = 3.0\nwork = 0.002\n")
            .expect("paper keys");
        let RewardConfig::Paper(w) = c else {
            panic!("{c:?}")
        };
        assert_eq!((w.lin_vel_z, w.work), (-3.0, -0.002));
        assert_eq!(w.ang_vel_xy, PaperReward::default().ang_vel_xy);
        assert_eq!(
            toml::from_str::<RewardConfig>("kind = \"paper\"").unwrap(),
            RewardConfig::default()
        );
        assert!(toml::from_str::<RewardConfig>("kind = \"paper\"\ntorques = 1.0").is_err());
        let c: RewardConfig = toml::from_str("kind = \"special\"\nlin_vel_z = -3.0").unwrap();
        assert!(matches!(c, RewardConfig::Special(w) if w.lin_vel_z == -3.0));
    }
}

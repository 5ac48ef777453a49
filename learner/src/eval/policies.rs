//! Open-loop policies (constant network output): baselines and test fixtures.

use deploy::action::NUM_ACTIONS;
use deploy::policy::PolicyFile;

/// A policy whose network outputs 0 everywhere: for CPG-RL the mid-range setpoints
/// (μ 1.5, ω 2.25 Hz, ψ 0), which trot forward open-loop — a baseline and a test fixture.
pub fn zero_policy(meta: deploy::policy::PolicyMeta, obs_dim: usize) -> PolicyFile {
    constant_policy(meta, obs_dim, [0.0; NUM_ACTIONS])
}

/// A policy whose network outputs `output` whatever it observes (an open-loop gait: for
/// CPG-RL, `CpgActionMap::unmap` of the setpoints to hold).
pub fn constant_policy(
    meta: deploy::policy::PolicyMeta,
    obs_dim: usize,
    output: [f32; NUM_ACTIONS],
) -> PolicyFile {
    let hidden = 8;
    PolicyFile {
        meta,
        layers: vec![
            (vec![0.0; hidden * obs_dim], vec![0.0; hidden]),
            (vec![0.0; NUM_ACTIONS * hidden], output.to_vec()),
        ],
        obs_mean: vec![0.0; obs_dim],
        obs_std: vec![1.0; obs_dim],
    }
}

//! Fixtures shared by the `deploy` integration tests: small policies built from a fixed
//! pattern or a seeded generator, and the loopback-network helpers in [`net`].
#![allow(dead_code)]

#[path = "../../../broker/tests/common/net.rs"]
pub mod net;

use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, PolicyFile, PolicyMeta};
use rand::Rng;

/// A small deterministic CPG policy on the minimal observation space, hidden `[8]`:
/// weights a fixed pattern, every bias `bias`; `edit` adjusts the metadata. As file bytes.
pub fn pattern_policy_bytes(bias: f32, edit: impl FnOnce(&mut PolicyMeta)) -> Vec<u8> {
    let layout = ObsSpace::Minimal.layout();
    let d = layout.dim();
    let mut meta = PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
    edit(&mut meta);
    let sizes = [d, 8, 12];
    let layers = sizes
        .windows(2)
        .enumerate()
        .map(|(k, w)| {
            let n = w[0] * w[1];
            (
                (0..n).map(|i| ((i * 7 + k) % 13) as f32 * 0.01).collect(),
                vec![bias; w[1]],
            )
        })
        .collect();
    PolicyFile {
        meta,
        layers,
        obs_mean: vec![0.0; d],
        obs_std: vec![1.0; d],
    }
    .to_bytes()
    .unwrap()
}

/// A random policy of layer `sizes` drawn from `rng`: per layer the weights then the
/// biases, uniform in ±`bound(fan_in)` = (weight bound, bias bound); then the observation
/// mean uniform in ±1 and the std uniform in `std_range`.
pub fn random_policy(
    rng: &mut impl Rng,
    meta: PolicyMeta,
    sizes: &[usize],
    bound: impl Fn(usize) -> (f32, f32),
    std_range: std::ops::Range<f32>,
) -> PolicyFile {
    let d = sizes[0];
    let layers = sizes
        .windows(2)
        .map(|w| {
            let (sw, sb) = bound(w[0]);
            let wt = (0..w[0] * w[1])
                .map(|_| rng.random_range(-sw..sw))
                .collect();
            let b = (0..w[1]).map(|_| rng.random_range(-sb..sb)).collect();
            (wt, b)
        })
        .collect();
    PolicyFile {
        meta,
        layers,
        obs_mean: (0..d).map(|_| rng.random_range(-1.0..1.0)).collect(),
        obs_std: (0..d)
            .map(|_| rng.random_range(std_range.clone()))
            .collect(),
    }
}

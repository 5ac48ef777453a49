//! Rollout collection: a VecEnv driven by the deploy crate's policy inference
//! ([`deploy::policy::Mlp`]) with Gaussian exploration, producing [`Chunk`]s — T steps of N
//! environments with everything PPO needs except the values, which the learner computes
//! with its critic (so actors never need the critic).
//!
//! The policy runs inside the VecEnv worker threads, one [`GaussianPolicy`] per thread with
//! its own RNG seeded from (seed, thread), so a seed reproduces the chunks exactly.

use crate::env::EpisodeInfo;
use crate::reward::MAX_TERMS;
use crate::vec_env::{BatchPolicy, VecEnv};
use deploy::action::NUM_ACTIONS;
use deploy::policy::{Mlp, PolicyError, PolicyFile};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const LN_SQRT_2PI: f32 = 0.918_938_5;

/// Gaussian exploration around the policy mean with a state-independent std.
#[derive(Debug, Clone)]
pub struct GaussianPolicy {
    /// The policy network (with its observation normalization).
    pub mlp: Mlp,
    /// Action std per dimension; 0 gives the deterministic (deployment) policy.
    pub std: [f32; NUM_ACTIONS],
    rng: ChaCha8Rng,
}

impl GaussianPolicy {
    /// A sampler for a policy file with the given std and RNG seed.
    pub fn new(
        policy: &PolicyFile,
        std: [f32; NUM_ACTIONS],
        seed: u64,
    ) -> Result<Self, PolicyError> {
        Ok(Self {
            mlp: Mlp::new(policy)?,
            std,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// One sampler per VecEnv thread, seeded from `seed` and the thread index.
    pub fn per_thread(
        policy: &PolicyFile,
        std: [f32; NUM_ACTIONS],
        seed: u64,
        threads: usize,
    ) -> Result<Vec<Self>, PolicyError> {
        (0..threads)
            .map(|t| {
                Self::new(
                    policy,
                    std,
                    seed.wrapping_add(0x5851_F42D_4C95_7F2D_u64.wrapping_mul(t as u64 + 1)),
                )
            })
            .collect()
    }
}

impl BatchPolicy for GaussianPolicy {
    fn act(
        &mut self,
        obs: &[f32],
        n: usize,
        actions: &mut [f32],
        mu: &mut [f32],
        log_probs: &mut [f32],
    ) {
        // Rows may be wider than the policy's input (critic-only terms at the end).
        let row = obs.len().checked_div(n).unwrap_or(self.mlp.obs_dim());
        self.mlp.act_batch_rows(obs, n, row, mu);
        let log_std_sum: f32 = self
            .std
            .iter()
            .map(|s| if *s > 0.0 { s.ln() } else { 0.0 })
            .sum();
        for i in 0..n {
            let mut lp = -log_std_sum - NUM_ACTIONS as f32 * LN_SQRT_2PI;
            for k in 0..NUM_ACTIONS {
                let j = i * NUM_ACTIONS + k;
                let s = self.std[k];
                if s > 0.0 {
                    let e: f32 = StandardNormal.sample(&mut self.rng);
                    actions[j] = mu[j] + s * e;
                    lp -= 0.5 * e * e;
                } else {
                    actions[j] = mu[j];
                }
            }
            log_probs[i] = lp;
        }
    }
}

/// T policy steps of N environments; step-major: index `t·N + i`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Chunk {
    /// Steps T.
    pub num_steps: usize,
    /// Environments N.
    pub num_envs: usize,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Policy version that produced the actions.
    pub policy_version: u64,
    /// Observations the actions were taken in, T·N·obs_dim (raw, unnormalized).
    pub obs: Vec<f32>,
    /// Sampled actions, T·N·12.
    pub actions: Vec<f32>,
    /// Policy means, T·N·12.
    pub mu: Vec<f32>,
    /// Action std used, 12.
    pub sigma: Vec<f32>,
    /// Log-probabilities of the actions, T·N.
    pub log_probs: Vec<f32>,
    /// Rewards, T·N.
    pub rewards: Vec<f32>,
    /// Terminations, T·N.
    pub terminated: Vec<u8>,
    /// Time-outs, T·N.
    pub truncated: Vec<u8>,
    /// Observation of the time-out state, T·N·obs_dim (read only where truncated).
    pub timeout_obs: Vec<f32>,
    /// Observations after the last step (for the bootstrap value), N·obs_dim.
    pub bootstrap_obs: Vec<f32>,
    /// Episodes that finished in this chunk.
    pub episodes: Vec<EpisodeInfo>,
    /// Sum over the chunk of each weighted reward term, MAX_TERMS.
    pub term_sums: Vec<f64>,
}

impl Chunk {
    /// Number of transitions, T·N.
    pub fn len(&self) -> usize {
        self.num_steps * self.num_envs
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Collect `steps` policy steps from `venv` with one policy per thread into `chunk`; the
/// environments are told `policy_version` (the command curriculum's clock).
pub fn collect<P: BatchPolicy>(
    venv: &mut VecEnv,
    policies: &mut [P],
    steps: usize,
    policy_version: u64,
    sigma: &[f32],
    chunk: &mut Chunk,
) {
    let n = venv.num_envs();
    let d = venv.obs_dim();
    let m = steps * n;
    venv.set_policy_version(policy_version);
    chunk.num_steps = steps;
    chunk.num_envs = n;
    chunk.obs_dim = d;
    chunk.policy_version = policy_version;
    chunk.sigma = sigma.to_vec();
    chunk.obs.resize(m * d, 0.0);
    chunk.actions.resize(m * NUM_ACTIONS, 0.0);
    chunk.mu.resize(m * NUM_ACTIONS, 0.0);
    chunk.log_probs.resize(m, 0.0);
    chunk.rewards.resize(m, 0.0);
    chunk.terminated.resize(m, 0);
    chunk.truncated.resize(m, 0);
    chunk.timeout_obs.resize(m * d, 0.0);
    chunk.episodes.clear();
    chunk.term_sums = vec![0.0; MAX_TERMS];
    for t in 0..steps {
        venv.step_policy(policies);
        let (a, b) = (t * n, (t + 1) * n);
        chunk.obs[a * d..b * d].copy_from_slice(&venv.pol.obs);
        chunk.actions[a * NUM_ACTIONS..b * NUM_ACTIONS].copy_from_slice(&venv.pol.actions);
        chunk.mu[a * NUM_ACTIONS..b * NUM_ACTIONS].copy_from_slice(&venv.pol.mu);
        chunk.log_probs[a..b].copy_from_slice(&venv.pol.log_probs);
        chunk.rewards[a..b].copy_from_slice(&venv.buf.reward);
        chunk.terminated[a..b].copy_from_slice(&venv.buf.terminated);
        chunk.truncated[a..b].copy_from_slice(&venv.buf.truncated);
        chunk.timeout_obs[a * d..b * d].copy_from_slice(&venv.buf.final_obs);
        for (s, v) in chunk
            .term_sums
            .iter_mut()
            .zip(venv.buf.terms.chunks_exact(MAX_TERMS).fold(
                [0.0f64; MAX_TERMS],
                |mut acc, row| {
                    for (x, y) in acc.iter_mut().zip(row) {
                        *x += *y as f64;
                    }
                    acc
                },
            ))
        {
            *s += v;
        }
        chunk.episodes.extend(venv.episodes.iter().cloned());
    }
    chunk.bootstrap_obs.clear();
    chunk.bootstrap_obs.extend_from_slice(&venv.buf.obs);
}

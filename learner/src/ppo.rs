//! The PPO update (rsl_rl `algorithms/ppo.py`), with the paper's and rsl_rl's numbers.
//!
//! Per update: one shuffled permutation into 4 minibatches, 5 epochs over them. Per
//! minibatch, with `r = exp(log π(a|s) − log π_old(a|s))`:
//! - surrogate `max(−A·r, −A·clip(r, 1±0.2))`, mean;
//! - value loss `max((V − R)², (V_old + clip(V − V_old, ±0.2) − R)²)`, mean, coef 1.0;
//! - entropy bonus coef 0.01;
//! - adaptive learning rate on `KL(π_old ‖ π)` of this minibatch before the step
//!   (desired 0.01): KL > 0.02 → lr / 1.5 (floor 1e-5); 0 < KL < 0.005 → lr · 1.5 (cap
//!   1e-2);
//! - global gradient-norm clip 1.0, then Adam.
//!
//! Lagged data (the distributed learner's chunks come from policies up to
//! `max_policy_lag` versions old): with `proximal_policy = "current"` the update is
//! decoupled PPO (Hilton et al., "Batch size-invariance for policy optimization", 2022):
//! the ratio is taken to the policy the update starts at (the *proximal* policy), not to
//! the behaviour policy, and each sample's advantage is weighted by
//! `π_prox(a|s) / π_behav(a|s)` (truncated at [`PROXIMAL_WEIGHT_MAX`]), so the clip and
//! the KL-adaptive rate bound this update's own step and nothing pulls the policy back
//! towards the older ones. With data from the current policy the two are the same
//! update.
//!
//! Diagnostic: the mean pairwise cosine between the policy gradients (actor and std) of
//! the first epoch's minibatches, [`UpdateStats::grad_cosine`]. Disjoint minibatches of
//! one batch agree (≈ 1) when the batch has a direction to climb and not at all (≈ 0)
//! when the step is sampling noise — which Adam, normalizing every parameter's step,
//! still takes at full size. Minibatch j's gradient is taken after the steps on
//! 1…j−1, so at a large rate successive steps that partly undo each other read
//! negative; it is the batch's signal-to-noise only at small rates.
//!
//! Actor and critic share one graph: one loss, one backward pass. Optional running
//! observation normalization ([`crate::normalizer`]) is frozen during the update and
//! updated from the batch afterwards. Everything random comes from one seeded ChaCha
//! RNG, so the same seed gives bit-identical results.

use crate::model::{to_f32_vec, ActorCritic, ModelConfig};
use crate::normalizer::{normalize_in_place, Normalizer};
use crate::optim::Adam;
use crate::storage::{Minibatch, RolloutStorage, StorageError};
use candle_core::{DType, Device, Tensor};
use deploy::policy::{PolicyFile, PolicyMeta};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::time::Instant;
use thiserror::Error;

/// PPO errors.
#[derive(Debug, Error)]
pub enum PpoError {
    /// A tensor operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
    /// Storage misuse.
    #[error("storage: {0}")]
    Storage(#[from] StorageError),
    /// An input has the wrong length.
    #[error("input `{what}` has length {got}, expected a multiple of {dim}")]
    Shape {
        /// Which input.
        what: &'static str,
        /// Given length.
        got: usize,
        /// Row width.
        dim: usize,
    },
}

/// Learning-rate schedule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// Adapt on the KL (rsl_rl "adaptive").
    Adaptive,
    /// Keep the learning rate.
    Fixed,
}

/// Every PPO number (defaults: the paper and rsl_rl / legged_gym).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Networks.
    pub model: ModelConfig,
    /// Epochs per update (5).
    pub num_learning_epochs: usize,
    /// Minibatches per epoch (4).
    pub num_mini_batches: usize,
    /// Ratio clip ε (0.2).
    pub clip_param: f64,
    /// Discount γ (0.99).
    pub gamma: f64,
    /// GAE λ (0.95).
    pub lam: f64,
    /// Value-loss coefficient (1.0).
    pub value_loss_coef: f64,
    /// Entropy coefficient (0.01).
    pub entropy_coef: f64,
    /// Initial Adam learning rate (1e-3).
    pub learning_rate: f64,
    /// Global gradient-norm clip (1.0).
    pub max_grad_norm: f64,
    /// Clip the value loss (true).
    pub use_clipped_value_loss: bool,
    /// Learning-rate schedule (adaptive).
    pub schedule: Schedule,
    /// Desired KL (0.01).
    pub desired_kl: f64,
    /// The policy the ratio, clip and KL are taken against (`behaviour`, rsl_rl; or
    /// `current`: decoupled PPO for lagged data, module doc).
    pub proximal_policy: ProximalPolicy,
    /// A fixed learning rate for the critic (None: the critic shares the actor's
    /// KL-adapted rate, as rsl_rl). The KL rule is about the policy; when small action
    /// stds push it to its floor, a shared rate also stops the value function.
    pub critic_learning_rate: Option<f64>,
    /// First updates that train only the critic (0, as rsl_rl): the actor stays at its
    /// initial policy until the value function has seen this many batches, so the first
    /// policy steps follow advantages from a fitted critic instead of a random one.
    pub value_warmup_iterations: u64,
    /// Learning-rate floor (1e-5).
    pub lr_min: f64,
    /// Learning-rate cap (1e-2).
    pub lr_max: f64,
    /// Learning-rate factor (1.5).
    pub lr_factor: f64,
    /// Adam β₁ (0.9).
    pub adam_beta1: f64,
    /// Adam β₂ (0.999).
    pub adam_beta2: f64,
    /// Adam ε (1e-8).
    pub adam_eps: f64,
    /// Running observation normalization (off, as legged_gym's rsl_rl).
    pub obs_normalization: bool,
    /// Added to the normalizer's √var (1e-2, rsl_rl).
    pub normalizer_eps: f64,
    /// Clip after normalization (100, the policy file's `obs_clip`).
    pub obs_clip: f32,
    /// Seed of the network initialisation, sampling and shuffling.
    pub seed: u64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            model: ModelConfig::default(),
            num_learning_epochs: 5,
            num_mini_batches: 4,
            clip_param: 0.2,
            gamma: 0.99,
            lam: 0.95,
            value_loss_coef: 1.0,
            entropy_coef: 0.01,
            learning_rate: 1e-3,
            max_grad_norm: 1.0,
            use_clipped_value_loss: true,
            schedule: Schedule::Adaptive,
            desired_kl: 0.01,
            proximal_policy: ProximalPolicy::Behaviour,
            value_warmup_iterations: 0,
            critic_learning_rate: None,
            lr_min: 1e-5,
            lr_max: 1e-2,
            lr_factor: 1.5,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            obs_normalization: false,
            normalizer_eps: 1e-2,
            obs_clip: 100.0,
            seed: 0,
        }
    }
}

/// rsl_rl's adaptive rule: KL > 2·desired → lr / factor (floor `lr_min`);
/// 0 < KL < desired / 2 → lr · factor (cap `lr_max`); otherwise unchanged.
pub fn adapt_learning_rate(lr: f64, kl: f64, cfg: &PpoConfig) -> f64 {
    if kl > cfg.desired_kl * 2.0 {
        (lr / cfg.lr_factor).max(cfg.lr_min)
    } else if kl < cfg.desired_kl / 2.0 && kl > 0.0 {
        (lr * cfg.lr_factor).min(cfg.lr_max)
    } else {
        lr
    }
}

/// Mean over samples of `KL(N(μ_old, σ_old) ‖ N(μ, σ))` summed over actions
/// (rsl_rl's expression, including its `+1e-5` inside the log).
pub fn kl_mean(mu: &[f32], sigma: &[f32], old_mu: &[f32], old_sigma: &[f32], a: usize) -> f64 {
    let n = mu.len() / a;
    let mut s = 0.0f64;
    for i in 0..mu.len() {
        let (m, sg) = (mu[i] as f64, sigma[i % sigma.len()] as f64);
        let (mo, so) = (old_mu[i] as f64, old_sigma[i] as f64);
        s += (sg / so + 1e-5).ln() + (so * so + (mo - m).powi(2)) / (2.0 * sg * sg) - 0.5;
    }
    s / n.max(1) as f64
}

/// Which policy the PPO ratio, its clip and the KL are taken against (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ProximalPolicy {
    /// The policy that collected each sample (rsl_rl's PPO).
    #[default]
    Behaviour,
    /// The policy at the start of the update, with importance weights
    /// `π_prox / π_behav` on the advantages (decoupled PPO).
    Current,
}

/// Truncation of the decoupled update's importance weights `π_prox / π_behav` (as
/// V-trace's ρ̄, but at 2: a lag of one or two versions rarely reaches it; the bound
/// keeps a rare tail sample from dominating a minibatch).
pub const PROXIMAL_WEIGHT_MAX: f32 = 2.0;

/// The proximal policy's log-probs, means and stds over a whole storage, and the
/// truncated importance weights of its samples.
struct Proximal {
    log_probs: Vec<f32>,
    mu: Vec<f32>,
    sigma: Vec<f32>,
    weights: Vec<f32>,
}

impl Proximal {
    /// Replace a gathered minibatch's behaviour log-probs / μ / σ by the proximal
    /// policy's and weight its advantages.
    fn apply(&self, idx: &[usize], mb: &mut Minibatch, a: usize) {
        for (k, &i) in idx.iter().enumerate() {
            mb.old_log_probs[k] = self.log_probs[i];
            mb.advantages[k] *= self.weights[i];
            mb.old_mu[k * a..(k + 1) * a].copy_from_slice(&self.mu[i * a..(i + 1) * a]);
            mb.old_sigma[k * a..(k + 1) * a].copy_from_slice(&self.sigma);
        }
    }
}

/// The tensors of one minibatch (normalized observations), any float dtype.
#[derive(Debug, Clone)]
pub struct LossInputs {
    /// `[M, obs]` normalized.
    pub obs: Tensor,
    /// `[M, A]`.
    pub actions: Tensor,
    /// `[M]`.
    pub old_log_probs: Tensor,
    /// `[M]` old values.
    pub target_values: Tensor,
    /// `[M]`.
    pub returns: Tensor,
    /// `[M]`.
    pub advantages: Tensor,
}

/// The loss and its parts.
#[derive(Debug, Clone)]
pub struct Loss {
    /// surrogate + c_v · value − c_e · entropy.
    pub total: Tensor,
    /// Clipped surrogate loss.
    pub surrogate: Tensor,
    /// (Clipped) value loss.
    pub value: Tensor,
    /// Mean entropy.
    pub entropy: Tensor,
    /// Action mean `[M, A]` of the current parameters.
    pub mu: Tensor,
}

/// The PPO loss of one minibatch (module doc), as one candle graph.
pub fn ppo_loss(model: &ActorCritic, b: &LossInputs, cfg: &PpoConfig) -> candle_core::Result<Loss> {
    let eps = cfg.clip_param;
    let mu = model.action_mean(&b.obs)?;
    let value = model.evaluate(&b.obs)?;
    let log_prob = model.log_prob(&mu, &b.actions)?;
    let entropy = model.entropy()?;

    let ratio = (log_prob - &b.old_log_probs)?.exp()?;
    let neg_adv = b.advantages.neg()?;
    let surr = (&neg_adv * &ratio)?;
    let surr_clipped = (&neg_adv * ratio.clamp(1.0 - eps, 1.0 + eps)?)?;
    let surrogate = surr.maximum(&surr_clipped)?.mean_all()?;

    let value_loss = if cfg.use_clipped_value_loss {
        let dv = (&value - &b.target_values)?;
        let v_clipped = (&b.target_values + dv.clamp(-eps, eps)?)?;
        let l = (&value - &b.returns)?.sqr()?;
        let lc = (v_clipped - &b.returns)?.sqr()?;
        l.maximum(&lc)?.mean_all()?
    } else {
        (&value - &b.returns)?.sqr()?.mean_all()?
    };
    let total =
        ((&surrogate + (&value_loss * cfg.value_loss_coef)?)? - (&entropy * cfg.entropy_coef)?)?;
    Ok(Loss {
        total,
        surrogate,
        value: value_loss,
        entropy,
        mu,
    })
}

/// The gradients of `vars` (missing ones as zeros) as one flat vector.
fn flat_grads(
    grads: &candle_core::backprop::GradStore,
    vars: &[candle_core::Var],
) -> Result<Vec<f32>, PpoError> {
    let mut out = Vec::new();
    for v in vars {
        match grads.get(v.as_tensor()) {
            Some(g) => out.extend(to_f32_vec(g)?),
            None => out.extend(std::iter::repeat_n(0.0, v.as_tensor().elem_count())),
        }
    }
    Ok(out)
}

/// Mean cosine over all pairs of `vectors` (summed in f64); NaN with fewer than two or
/// when a vector is zero.
pub fn mean_pairwise_cosine(vectors: &[Vec<f32>]) -> f64 {
    let dot = |a: &[f32], b: &[f32]| -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| f64::from(*x) * f64::from(*y))
            .sum()
    };
    let norms: Vec<f64> = vectors.iter().map(|v| dot(v, v).sqrt()).collect();
    let (mut sum, mut pairs) = (0.0, 0usize);
    for i in 0..vectors.len() {
        for j in i + 1..vectors.len() {
            sum += dot(&vectors[i], &vectors[j]) / (norms[i] * norms[j]);
            pairs += 1;
        }
    }
    if pairs == 0 {
        f64::NAN
    } else {
        sum / pairs as f64
    }
}

/// Seconds spent in each phase of an update.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateTiming {
    /// Gathering and normalizing minibatches, building input tensors.
    pub gather_s: f64,
    /// Forward pass and loss.
    pub forward_s: f64,
    /// `loss.backward()`.
    pub backward_s: f64,
    /// KL, grad-norm clip and Adam.
    pub optimizer_s: f64,
    /// Whole update.
    pub total_s: f64,
}

/// Means over the minibatches of one update.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Value loss.
    pub value_loss: f64,
    /// Surrogate loss.
    pub surrogate_loss: f64,
    /// Entropy.
    pub entropy: f64,
    /// KL (0 with the fixed schedule).
    pub kl: f64,
    /// KL of every minibatch, in order (empty with the fixed schedule).
    pub kls: Vec<f64>,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Mean pairwise cosine between the policy gradients (actor and std) of the first
    /// epoch's minibatches (module doc); NaN during the value warm-up or with one
    /// minibatch.
    pub grad_cosine: f64,
    /// Learning rate after the update.
    pub learning_rate: f64,
    /// Mean importance weight `π_prox / π_behav` after truncation (1 with
    /// `proximal_policy = "behaviour"` or on data of the current policy).
    pub proximal_weight: f64,
    /// Phase times.
    pub timing: UpdateTiming,
}

/// What the policy does for a batch of observations.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ActOutput {
    /// Sampled actions `[n, A]`.
    pub actions: Vec<f32>,
    /// Σ log-probs `[n]`.
    pub log_probs: Vec<f32>,
    /// Values `[n]`.
    pub values: Vec<f32>,
    /// Means `[n, A]`.
    pub mu: Vec<f32>,
    /// Stds `[n, A]`.
    pub sigma: Vec<f32>,
}

/// The learner state: networks, optimizer, normalizer, RNG, counters.
#[derive(Debug)]
pub struct Ppo {
    /// Configuration.
    pub cfg: PpoConfig,
    /// Actor, critic, std.
    pub model: ActorCritic,
    /// Adam (its `lr` is the current learning rate).
    pub optimizer: Adam,
    /// Running observation statistics (when enabled).
    pub normalizer: Option<Normalizer>,
    /// The one RNG (init, sampling, shuffling).
    pub rng: ChaCha8Rng,
    /// Updates done.
    pub iteration: u64,
    /// Environment steps consumed.
    pub env_steps: u64,
    /// Version of the current policy.
    pub policy_version: u64,
    device: Device,
    mb: Minibatch,
}

impl Ppo {
    /// Fresh learner: networks initialised from `cfg.seed`, f32 on `device`.
    pub fn new(
        num_obs: usize,
        num_actions: usize,
        cfg: PpoConfig,
        device: &Device,
    ) -> Result<Self, PpoError> {
        Self::new_asymmetric(num_obs, num_obs, num_actions, cfg, device)
    }

    /// A fresh asymmetric actor-critic learner: the actor reads the first
    /// `num_actor_obs` values of every `num_obs`-wide observation row, the critic all of
    /// them ([`ActorCritic::new_asymmetric`]). The normalizer covers the whole row.
    pub fn new_asymmetric(
        num_obs: usize,
        num_actor_obs: usize,
        num_actions: usize,
        cfg: PpoConfig,
        device: &Device,
    ) -> Result<Self, PpoError> {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let model = ActorCritic::new_asymmetric(
            num_obs,
            num_actor_obs,
            num_actions,
            &cfg.model,
            &mut rng,
            DType::F32,
            device,
        )?;
        let mut optimizer = Adam::new(
            model.named_vars(),
            cfg.learning_rate,
            cfg.adam_beta1,
            cfg.adam_beta2,
            cfg.adam_eps,
        )?;
        if let Some(lr) = cfg.critic_learning_rate {
            for p in optimizer
                .params
                .iter_mut()
                .filter(|p| p.name.starts_with("critic."))
            {
                p.lr_override = Some(lr);
            }
        }
        let normalizer = cfg
            .obs_normalization
            .then(|| Normalizer::new(num_obs, cfg.normalizer_eps));
        Ok(Self {
            cfg,
            model,
            optimizer,
            normalizer,
            rng,
            iteration: 0,
            env_steps: 0,
            policy_version: 0,
            device: device.clone(),
            mb: Minibatch::default(),
        })
    }

    /// The device.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Current normalizer `(mean, std)` (identity when off).
    pub fn obs_norm(&self) -> (Vec<f32>, Vec<f32>) {
        match &self.normalizer {
            Some(n) => (n.mean_f32(), n.std_f32()),
            None => (vec![0.0; self.model.num_obs], vec![1.0; self.model.num_obs]),
        }
    }

    fn obs_tensor(&self, obs: &[f32]) -> Result<Tensor, PpoError> {
        let d = self.model.num_obs;
        if obs.len() % d != 0 {
            return Err(PpoError::Shape {
                what: "obs",
                got: obs.len(),
                dim: d,
            });
        }
        let mut o = obs.to_vec();
        if self.normalizer.is_some() {
            let (m, s) = self.obs_norm();
            normalize_in_place(&mut o, &m, &s, self.cfg.obs_clip);
        } else {
            for v in &mut o {
                *v = v.clamp(-self.cfg.obs_clip, self.cfg.obs_clip);
            }
        }
        Ok(Tensor::from_vec(o, (obs.len() / d, d), &self.device)?)
    }

    /// V of raw observations `[n, obs]` → `[n]`.
    pub fn values(&self, obs: &[f32]) -> Result<Vec<f32>, PpoError> {
        if obs.is_empty() {
            return Ok(vec![]);
        }
        let x = self.obs_tensor(obs)?;
        Ok(to_f32_vec(&self.model.evaluate(&x)?.detach())?)
    }

    /// Action means of raw observations `[n, obs]` → `[n, A]` (deterministic).
    pub fn action_means(&self, obs: &[f32]) -> Result<Vec<f32>, PpoError> {
        let x = self.obs_tensor(obs)?;
        Ok(to_f32_vec(&self.model.action_mean(&x)?.detach())?)
    }

    /// Σ log-probs `[n]` of `actions` `[n, A]` under means `mu` `[n, A]` and the current
    /// std.
    fn log_probs(&self, mu: &[f32], actions: &[f32]) -> Result<Vec<f32>, PpoError> {
        let a = self.model.num_actions;
        let n = mu.len() / a;
        let mu_t = Tensor::from_slice(mu, (n, a), &self.device)?;
        let act_t = Tensor::from_slice(actions, (n, a), &self.device)?;
        Ok(to_f32_vec(&self.model.log_prob(&mu_t, &act_t)?.detach())?)
    }

    /// Sample actions for raw observations `[n, obs]` (advances the RNG).
    pub fn act(&mut self, obs: &[f32]) -> Result<ActOutput, PpoError> {
        let x = self.obs_tensor(obs)?;
        let n = x.dim(0)?;
        let a = self.model.num_actions;
        let mu = to_f32_vec(&self.model.action_mean(&x)?.detach())?;
        let std = self.model.std_vec()?;
        let mut actions = Vec::with_capacity(n * a);
        for (i, m) in mu.iter().enumerate() {
            let e: f32 = StandardNormal.sample(&mut self.rng);
            actions.push(m + std[i % a] * e);
        }
        let log_probs = self.log_probs(&mu, &actions)?;
        let values = to_f32_vec(&self.model.evaluate(&x)?.detach())?;
        let sigma = (0..n * a).map(|i| std[i % a]).collect();
        Ok(ActOutput {
            actions,
            log_probs,
            values,
            mu,
            sigma,
        })
    }

    /// Bootstrap values (time-outs and the last observation), GAE, returns, advantage
    /// normalization. `last_obs` `[N, obs]` is the observation after the last step.
    pub fn compute_returns(
        &self,
        storage: &mut RolloutStorage,
        last_obs: &[f32],
    ) -> Result<(), PpoError> {
        let last_values = self.values(last_obs)?;
        let idx = storage.timeout_indices();
        let d = storage.obs_dim;
        let mut tobs = Vec::with_capacity(idx.len() * d);
        for &i in &idx {
            tobs.extend_from_slice(&storage.timeout_obs[i * d..(i + 1) * d]);
        }
        let timeout_values = self.values(&tobs)?;
        storage.compute_returns(
            &last_values,
            &timeout_values,
            self.cfg.gamma as f32,
            self.cfg.lam as f32,
        )?;
        storage.normalize_advantages();
        Ok(())
    }

    fn minibatch_inputs(&mut self) -> Result<LossInputs, PpoError> {
        let (d, a) = (self.model.num_obs, self.model.num_actions);
        let (mean, std) = self.obs_norm();
        let mb = &mut self.mb;
        let m = mb.len;
        if self.normalizer.is_some() {
            normalize_in_place(&mut mb.obs, &mean, &std, self.cfg.obs_clip);
        } else {
            let c = self.cfg.obs_clip;
            for v in &mut mb.obs {
                *v = v.clamp(-c, c);
            }
        }
        let dev = &self.device;
        Ok(LossInputs {
            obs: Tensor::from_slice(&mb.obs, (m, d), dev)?,
            actions: Tensor::from_slice(&mb.actions, (m, a), dev)?,
            old_log_probs: Tensor::from_slice(&mb.old_log_probs, m, dev)?,
            target_values: Tensor::from_slice(&mb.values, m, dev)?,
            returns: Tensor::from_slice(&mb.returns, m, dev)?,
            advantages: Tensor::from_slice(&mb.advantages, m, dev)?,
        })
    }

    /// The current policy's log-probs and means of every sample of `storage`, and the
    /// truncated weights `π_prox / π_behav` against its stored behaviour log-probs.
    fn proximal(&self, storage: &RolloutStorage) -> Result<Proximal, PpoError> {
        let mu = self.action_means(&storage.obs)?;
        let log_probs = self.log_probs(&mu, &storage.actions)?;
        let weights = log_probs
            .iter()
            .zip(&storage.log_probs)
            .map(|(p, b)| (p - b).exp().min(PROXIMAL_WEIGHT_MAX))
            .collect();
        Ok(Proximal {
            log_probs,
            mu,
            sigma: self.model.std_vec()?,
            weights,
        })
    }

    /// One PPO update on a full storage whose returns are computed. Then the normalizer
    /// (if on) absorbs the batch, and the counters advance.
    pub fn update(&mut self, storage: &RolloutStorage) -> Result<UpdateStats, PpoError> {
        let t_start = Instant::now();
        let mut timing = UpdateTiming::default();
        let mut stats = UpdateStats::default();
        let batches = storage.minibatch_indices(self.cfg.num_mini_batches, &mut self.rng);
        let a = self.model.num_actions;
        let mut count = 0usize;
        let warmup = self.iteration < self.cfg.value_warmup_iterations;
        let policy_vars: Vec<candle_core::Var> = self
            .model
            .named_vars()
            .into_iter()
            .filter(|(n, _)| !n.starts_with("critic."))
            .map(|(_, v)| v)
            .collect();
        let mut first_epoch_grads: Vec<Vec<f32>> = Vec::new();
        let proximal = match self.cfg.proximal_policy {
            ProximalPolicy::Current if !warmup => Some(self.proximal(storage)?),
            _ => None,
        };
        stats.proximal_weight = proximal.as_ref().map_or(1.0, |p| {
            p.weights.iter().map(|w| f64::from(*w)).sum::<f64>() / p.weights.len().max(1) as f64
        });
        for epoch in 0..self.cfg.num_learning_epochs {
            for idx in &batches {
                let t0 = Instant::now();
                let mut mb = std::mem::take(&mut self.mb);
                storage.gather(idx, &mut mb);
                if let Some(p) = &proximal {
                    p.apply(idx, &mut mb, a);
                }
                self.mb = mb;
                let inputs = self.minibatch_inputs()?;
                let t1 = Instant::now();
                let mut loss = ppo_loss(&self.model, &inputs, &self.cfg)?;
                if warmup {
                    // Critic only: the actor and the std get no gradient.
                    loss.total = (&loss.value * self.cfg.value_loss_coef)?;
                }
                let total = loss.total.to_dtype(DType::F64)?.to_scalar::<f64>()?;
                let t2 = Instant::now();

                if self.cfg.schedule == Schedule::Adaptive && !warmup {
                    let mu = to_f32_vec(&loss.mu.detach())?;
                    let sigma = self.model.std_vec()?;
                    let kl = kl_mean(&mu, &sigma, &self.mb.old_mu, &self.mb.old_sigma, a);
                    self.optimizer.lr = adapt_learning_rate(self.optimizer.lr, kl, &self.cfg);
                    stats.kl += kl;
                    stats.kls.push(kl);
                }
                let t3 = Instant::now();
                let grads = loss.total.backward()?;
                if epoch == 0 && !warmup {
                    first_epoch_grads.push(flat_grads(&grads, &policy_vars)?);
                }
                let t4 = Instant::now();
                let (scale, norm) = self.optimizer.clip_factor(&grads, self.cfg.max_grad_norm)?;
                self.optimizer.step(&grads, scale)?;
                let t5 = Instant::now();

                stats.value_loss += loss.value.to_dtype(DType::F64)?.to_scalar::<f64>()?;
                stats.surrogate_loss += loss.surrogate.to_dtype(DType::F64)?.to_scalar::<f64>()?;
                stats.entropy += loss.entropy.to_dtype(DType::F64)?.to_scalar::<f64>()?;
                stats.grad_norm += norm;
                count += 1;
                tracing::trace!(total, norm, lr = self.optimizer.lr, "ppo minibatch");
                timing.gather_s += (t1 - t0).as_secs_f64();
                timing.forward_s += (t2 - t1).as_secs_f64();
                timing.optimizer_s += (t3 - t2).as_secs_f64() + (t5 - t4).as_secs_f64();
                timing.backward_s += (t4 - t3).as_secs_f64();
            }
        }
        let c = count.max(1) as f64;
        stats.value_loss /= c;
        stats.surrogate_loss /= c;
        stats.entropy /= c;
        stats.kl /= c;
        stats.grad_norm /= c;
        stats.grad_cosine = mean_pairwise_cosine(&first_epoch_grads);
        stats.learning_rate = self.optimizer.lr;
        if let Some(n) = &mut self.normalizer {
            n.update(&storage.obs);
        }
        self.iteration += 1;
        self.env_steps += storage.batch_size() as u64;
        self.policy_version += 1;
        timing.total_s = t_start.elapsed().as_secs_f64();
        stats.timing = timing;
        tracing::debug!(?stats, "ppo update");
        Ok(stats)
    }

    /// The current actor and normalizer as a policy file; `meta` supplies everything
    /// else (its `policy_version` and `trained_env_steps` are set from the counters).
    pub fn export_policy(&self, mut meta: PolicyMeta) -> Result<PolicyFile, PpoError> {
        let (mean, std) = self.obs_norm();
        meta.policy_version = self.policy_version;
        meta.trained_env_steps = self.env_steps;
        meta.obs_clip = self.cfg.obs_clip;
        Ok(self.model.export_policy(meta, mean, std)?)
    }
}

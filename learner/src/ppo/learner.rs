//! The learner state and its policy queries: construction, acting, values, returns, export.

use super::{PpoConfig, PpoError};
use crate::model::{to_f32_vec, ActorCritic};
use crate::normalizer::{normalize_in_place, Normalizer};
use crate::optim::Adam;
use crate::storage::{Minibatch, RolloutStorage};
use candle_core::{DType, Device, Tensor};
use deploy::policy::{PolicyFile, PolicyMeta};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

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
    pub(super) device: Device,
    pub(super) mb: Minibatch,
    pub(super) fused: super::fused::FusedBuffers,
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
            fused: Default::default(),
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
        if !obs.len().is_multiple_of(d) {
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
    pub(super) fn log_probs(&self, mu: &[f32], actions: &[f32]) -> Result<Vec<f32>, PpoError> {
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

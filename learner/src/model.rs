//! Actor and critic networks (rsl_rl `modules/actor_critic.py`) in candle.
//!
//! - actor: obs → hidden (ELU) … → action mean, hidden sizes default [512, 256, 128];
//! - critic: obs → hidden (ELU) … → value, same default;
//! - asymmetric actor-critic (optional): the actor reads only the first `num_actor_obs`
//!   values of an observation row, the critic the whole row (privileged terms after the
//!   policy's, `critic_obs` in the environment config);
//! - Gaussian policy with a learned, state-independent std stored directly (not its log),
//!   initialised to `init_noise_std` = 1.0, as rsl_rl;
//! - optional fixed per-action output scale `s` (`action_scale`, off by default): mean
//!   `= s ⊙ net(obs)`, std `= s ⊙ σ`. It changes only the parameterization the optimizer
//!   sees (the KL and the policy are the same in either unit), so that actions whose
//!   useful noise is small (CPG ω, ψ) neither dominate the backward pass through
//!   `ε/σ` nor random-walk at Adam's per-parameter step. It is folded into the output
//!   layer on export: the policy file needs no new field.
//!
//! Weights are `[out, in]` as in PyTorch and in the policy file, initialised as
//! PyTorch's `nn.Linear` default (weight and bias ~ U(±1/√in)) from a seeded ChaCha RNG,
//! so the same seed gives the same network. Variables are kept in a fixed order
//! ([`ActorCritic::named_vars`]) so every reduction over them (grad norm, Adam) is
//! deterministic. The parameter dtype is chosen by the caller (f32 for training, f64
//! for gradient checks); the device is passed in.

use crate::ops::linear;
use candle_core::{DType, Device, Result, Tensor, Var};
use deploy::policy::{PolicyFile, PolicyMeta};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// ln √(2π).
const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

/// Network sizes and initial exploration noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Actor hidden sizes.
    pub actor_hidden_dims: Vec<usize>,
    /// Critic hidden sizes.
    pub critic_hidden_dims: Vec<usize>,
    /// Initial action std.
    pub init_noise_std: f64,
    /// Initial std per action (overrides `init_noise_std` when non-empty; length must
    /// equal the action count). For CPG-RL the order is μ ×4, ω ×4, ψ ×4: noise on ω and
    /// ψ is integrated by the oscillators (θ, φ), noise on μ is filtered by r̈.
    pub init_noise_std_per_action: Vec<f64>,
    /// Scale of the actor's output-layer initial weights (1.0 = PyTorch's default
    /// init, as rsl_rl). A small value (0.01) starts the policy at the action-space
    /// centre everywhere: for CPG-RL that is μ 1.5, ω 2.25 Hz, ψ 0, an open-loop trot.
    pub init_actor_output_scale: f64,
    /// Fixed per-action output scale `s` (empty = 1): the network's mean and the stored
    /// σ are in units of `s`. `init_noise_std(_per_action)` stay in action units (they
    /// are divided by `s` at initialisation).
    pub action_scale: Vec<f64>,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            actor_hidden_dims: vec![512, 256, 128],
            critic_hidden_dims: vec![512, 256, 128],
            init_noise_std: 1.0,
            init_noise_std_per_action: Vec::new(),
            init_actor_output_scale: 1.0,
            action_scale: Vec::new(),
        }
    }
}

/// One affine layer, `y = x Wᵀ + b`. (No `Clone`: a clone would share the variables.)
#[derive(Debug)]
pub struct Linear {
    /// Weight `[out, in]`.
    pub weight: Var,
    /// Bias `[out]`.
    pub bias: Var,
}

impl Linear {
    fn new(
        n_in: usize,
        n_out: usize,
        rng: &mut ChaCha8Rng,
        dtype: DType,
        dev: &Device,
    ) -> Result<Self> {
        let k = 1.0 / (n_in as f64).sqrt();
        let w: Vec<f64> = (0..n_in * n_out).map(|_| rng.random_range(-k..k)).collect();
        let b: Vec<f64> = (0..n_out).map(|_| rng.random_range(-k..k)).collect();
        let weight = Tensor::from_vec(w, (n_out, n_in), dev)?.to_dtype(dtype)?;
        let bias = Tensor::from_vec(b, n_out, dev)?.to_dtype(dtype)?;
        Ok(Self {
            weight: Var::from_tensor(&weight)?,
            bias: Var::from_tensor(&bias)?,
        })
    }

    /// `x [B, in] → [B, out]` (one fused graph node on CPU, see [`crate::ops`]).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        linear(x, &self.weight, &self.bias, false)
    }
}

/// An MLP with ELU after every layer but the last.
#[derive(Debug)]
pub struct Network {
    /// The layers, input first.
    pub layers: Vec<Linear>,
}

impl Network {
    /// Layers `sizes[0] → sizes[1] → …`.
    pub fn new(sizes: &[usize], rng: &mut ChaCha8Rng, dtype: DType, dev: &Device) -> Result<Self> {
        let layers = sizes
            .windows(2)
            .map(|w| Linear::new(w[0], w[1], rng, dtype, dev))
            .collect::<Result<_>>()?;
        Ok(Self { layers })
    }

    /// Forward pass.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let last = self.layers.len() - 1;
        let mut h = x.clone();
        for (i, l) in self.layers.iter().enumerate() {
            h = linear(&h, &l.weight, &l.bias, i < last)?;
        }
        Ok(h)
    }
}

/// Actor, critic and the action std.
#[derive(Debug)]
pub struct ActorCritic {
    /// Policy network: obs → action mean.
    pub actor: Network,
    /// Value network: obs → V.
    pub critic: Network,
    /// State-independent action std `[num_actions]`, stored directly.
    pub std: Var,
    /// Observation row width (the critic's input).
    pub num_obs: usize,
    /// The actor's input: the first `num_actor_obs` values of a row (`= num_obs` unless
    /// asymmetric).
    pub num_actor_obs: usize,
    /// Action dimension.
    pub num_actions: usize,
    /// Fixed output scale `[num_actions]` (module doc); `None` = 1.
    pub action_scale: Option<Tensor>,
}

impl ActorCritic {
    /// Build and initialise from `rng` (actor first, then critic).
    pub fn new(
        num_obs: usize,
        num_actions: usize,
        cfg: &ModelConfig,
        rng: &mut ChaCha8Rng,
        dtype: DType,
        dev: &Device,
    ) -> Result<Self> {
        Self::new_asymmetric(num_obs, num_obs, num_actions, cfg, rng, dtype, dev)
    }

    /// [`Self::new`] with an actor that reads the first `num_actor_obs ≤ num_obs` values of
    /// every observation row.
    pub fn new_asymmetric(
        num_obs: usize,
        num_actor_obs: usize,
        num_actions: usize,
        cfg: &ModelConfig,
        rng: &mut ChaCha8Rng,
        dtype: DType,
        dev: &Device,
    ) -> Result<Self> {
        if num_actor_obs == 0 || num_actor_obs > num_obs {
            candle_core::bail!("actor obs {num_actor_obs} must be in 1..={num_obs}");
        }
        let sizes = |n_in: usize, hidden: &[usize], out: usize| {
            let mut s = vec![n_in];
            s.extend_from_slice(hidden);
            s.push(out);
            s
        };
        let actor = Network::new(
            &sizes(num_actor_obs, &cfg.actor_hidden_dims, num_actions),
            rng,
            dtype,
            dev,
        )?;
        if cfg.init_actor_output_scale != 1.0 {
            let out = actor.layers.last().expect("at least one layer");
            out.weight
                .set(&(out.weight.as_tensor() * cfg.init_actor_output_scale)?)?;
            out.bias
                .set(&(out.bias.as_tensor() * cfg.init_actor_output_scale)?)?;
        }
        let critic = Network::new(&sizes(num_obs, &cfg.critic_hidden_dims, 1), rng, dtype, dev)?;
        let action_scale = if cfg.action_scale.is_empty() {
            None
        } else {
            if cfg.action_scale.len() != num_actions
                || cfg
                    .action_scale
                    .iter()
                    .any(|v| !(v.is_finite() && *v > 0.0))
            {
                candle_core::bail!(
                    "action_scale needs {num_actions} finite values > 0, got {:?}",
                    cfg.action_scale
                );
            }
            Some(Tensor::new(cfg.action_scale.as_slice(), dev)?.to_dtype(dtype)?)
        };
        // Initial std in action units, stored in units of the output scale.
        let init_std = if cfg.init_noise_std_per_action.is_empty() {
            (Tensor::ones(num_actions, dtype, dev)? * cfg.init_noise_std)?
        } else {
            if cfg.init_noise_std_per_action.len() != num_actions {
                candle_core::bail!(
                    "init_noise_std_per_action has {} values for {num_actions} actions",
                    cfg.init_noise_std_per_action.len()
                );
            }
            Tensor::new(cfg.init_noise_std_per_action.as_slice(), dev)?.to_dtype(dtype)?
        };
        let std = Var::from_tensor(&match &action_scale {
            Some(s) => (init_std / s)?,
            None => init_std,
        })?;
        Ok(Self {
            actor,
            critic,
            std,
            num_obs,
            num_actor_obs,
            num_actions,
            action_scale,
        })
    }

    /// Every trainable variable with its name, in a fixed order: `actor.{i}.weight`,
    /// `actor.{i}.bias`, …, `critic.{i}.weight`, `critic.{i}.bias`, …, `std`.
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        let mut v = Vec::new();
        for (prefix, net) in [("actor", &self.actor), ("critic", &self.critic)] {
            for (i, l) in net.layers.iter().enumerate() {
                v.push((format!("{prefix}.{i}.weight"), l.weight.clone()));
                v.push((format!("{prefix}.{i}.bias"), l.bias.clone()));
            }
        }
        v.push(("std".to_string(), self.std.clone()));
        v
    }

    /// The values of every variable whose name starts with `prefix` (`""`: all), in
    /// [`Self::named_vars`] order, as one flat vector.
    pub fn flat_values(&self, prefix: &str) -> Result<Vec<f32>> {
        let mut out = Vec::new();
        for (_, v) in self
            .named_vars()
            .iter()
            .filter(|(n, _)| n.starts_with(prefix))
        {
            out.extend(to_f32_vec(v.as_tensor())?);
        }
        Ok(out)
    }

    /// Action mean `[B, A]` of normalized observation rows `[B, obs]`.
    pub fn action_mean(&self, obs: &Tensor) -> Result<Tensor> {
        let m = if self.num_actor_obs < self.num_obs {
            self.actor
                .forward(&obs.narrow(1, 0, self.num_actor_obs)?.contiguous()?)?
        } else {
            self.actor.forward(obs)?
        };
        match &self.action_scale {
            Some(s) => m.broadcast_mul(s),
            None => Ok(m),
        }
    }

    /// Action std `[A]` in action units (`s ⊙ σ`), part of the graph.
    pub fn action_std(&self) -> Result<Tensor> {
        let std = self.std.as_tensor();
        match &self.action_scale {
            Some(s) => std * s,
            None => Ok(std.clone()),
        }
    }

    /// Value `[B]` of normalized observations.
    pub fn evaluate(&self, obs: &Tensor) -> Result<Tensor> {
        self.critic.forward(obs)?.squeeze(1)
    }

    /// Σ_a log N(actions | mean, std) `[B]`.
    pub fn log_prob(&self, mean: &Tensor, actions: &Tensor) -> Result<Tensor> {
        let std = &self.action_std()?;
        let z = (actions - mean)?.broadcast_div(std)?;
        let log_norm = (std.log()?.sum_all()? + LN_SQRT_2PI * self.num_actions as f64)?;
        (z.sqr()?.sum(1)? * -0.5)?.broadcast_sub(&log_norm)
    }

    /// Entropy of the Gaussian, Σ_a (½ + ln √(2π) + ln σ_a): a scalar, the same for
    /// every sample (state-independent std).
    pub fn entropy(&self) -> Result<Tensor> {
        self.action_std()?.log()?.sum_all()? + (0.5 + LN_SQRT_2PI) * self.num_actions as f64
    }

    /// The actor as a policy file: the caller supplies the metadata (everything but
    /// the tensors; the sha is computed when the file is written) and the normalizer
    /// (`mean`, `std`; identity when normalization is off) of a whole row, of which the
    /// file keeps the actor's part.
    pub fn export_policy(
        &self,
        meta: PolicyMeta,
        mut obs_mean: Vec<f32>,
        mut obs_std: Vec<f32>,
    ) -> Result<PolicyFile> {
        obs_mean.truncate(self.num_actor_obs);
        obs_std.truncate(self.num_actor_obs);
        let last = self.actor.layers.len() - 1;
        let layers = self
            .actor
            .layers
            .iter()
            .enumerate()
            .map(|(i, l)| match (&self.action_scale, i == last) {
                (Some(s), true) => Ok((
                    to_f32_vec(&l.weight.as_tensor().broadcast_mul(&s.unsqueeze(1)?)?)?,
                    to_f32_vec(&(l.bias.as_tensor() * s)?)?,
                )),
                _ => Ok((to_f32_vec(&l.weight)?, to_f32_vec(&l.bias)?)),
            })
            .collect::<Result<_>>()?;
        Ok(PolicyFile {
            meta,
            layers,
            obs_mean,
            obs_std,
        })
    }

    /// Current action std (action units) as f32.
    pub fn std_vec(&self) -> Result<Vec<f32>> {
        to_f32_vec(&self.action_std()?)
    }
}

/// Flatten any tensor to a host `Vec<f32>`.
pub fn to_f32_vec(t: &Tensor) -> Result<Vec<f32>> {
    t.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()
}

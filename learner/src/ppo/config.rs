//! The PPO configuration: every number of the update, defaulting to the paper and rsl_rl.

use crate::model::ModelConfig;
use serde::{Deserialize, Serialize};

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
    /// How the update runs the two networks on the CPU in f32 (every choice gives the
    /// same numbers, bit for bit): `side_by_side` (actor and critic at the same time,
    /// each on half of the threads), `sequential` (one after the other on all threads),
    /// or `graph` (candle's graph, one fused node per layer); other devices and dtypes
    /// always use the graph.
    pub network_pass: NetworkPass,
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
            network_pass: NetworkPass::default(),
            seed: 0,
        }
    }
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

/// How the update runs the actor and the critic (`PpoConfig::network_pass`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum NetworkPass {
    /// Both networks at once outside candle's graph (`crate::fused_mlp`), each on half
    /// of the threads.
    #[default]
    SideBySide,
    /// Outside candle's graph, one network after the other, each on all threads.
    Sequential,
    /// candle's graph, one fused node per layer.
    Graph,
}

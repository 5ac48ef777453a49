//! The PPO loss of one minibatch as one candle graph: clipped surrogate, value loss, entropy.

use super::PpoConfig;
use crate::model::ActorCritic;
use candle_core::Tensor;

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
    let mu = model.action_mean(&b.obs)?;
    let value = model.evaluate(&b.obs)?;
    ppo_loss_at(model, mu, value, b, cfg)
}

/// [`ppo_loss`] from the networks' outputs: the action mean `mu [M, A]` (action units)
/// and the value `[M]` of `b.obs`, computed by the caller (the fused MLP pass of the
/// update feeds them in as leaves of this graph; `b.obs` is not read).
pub fn ppo_loss_at(
    model: &ActorCritic,
    mu: Tensor,
    value: Tensor,
    b: &LossInputs,
    cfg: &PpoConfig,
) -> candle_core::Result<Loss> {
    let eps = cfg.clip_param;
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

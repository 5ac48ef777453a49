//! One PPO update: epochs of shuffled minibatches, loss, adaptive rate, clipped Adam steps.

use super::grad_cosine::flat_grads;
use super::{
    adapt_learning_rate, kl_mean, mean_pairwise_cosine, ppo_loss, LossInputs, Ppo, PpoError,
    ProximalPolicy, Schedule, UpdateStats, UpdateTiming,
};
use crate::model::to_f32_vec;
use crate::normalizer::normalize_in_place;
use crate::storage::RolloutStorage;
use candle_core::{DType, Tensor};
use std::time::Instant;

impl Ppo {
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
        let fused = self.fused_pass_usable();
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
                let (mut loss, pass) = if fused {
                    let (loss, pass) = self.fused_loss(&inputs)?;
                    (loss, Some(pass))
                } else {
                    (ppo_loss(&self.model, &inputs, &self.cfg)?, None)
                };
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
                let grads = match pass {
                    Some(pass) => self.fused_backward(&loss.total, pass)?,
                    None => loss.total.backward()?,
                };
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
}

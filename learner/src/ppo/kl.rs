//! The KL-adaptive learning rate: rsl_rl's Gaussian KL estimate and its rate rule.

use super::PpoConfig;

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

//! Adam exactly as `torch.optim.Adam` (no weight decay), with a global gradient-norm clip
//! (`torch.nn.utils.clip_grad_norm_`), both hand-written because candle-nn 0.11 has
//! neither a clip nor an Adam whose state can be saved (its `AdamW` keeps the moments
//! private). The state (moments, step count, learning rate) is public so checkpoints
//! can store and restore it bit for bit.
//!
//! As torch, each variable counts its own steps for the bias correction: a variable that
//! got no gradient (the actor during the critic-only value warm-up) is skipped entirely,
//! so its first step is a fresh Adam's first step. With one shared count, the moments of
//! a variable that starts late begin at zero while the correction says they have been
//! averaging for the whole warm-up, and its first few hundred steps are 2–6× the
//! learning rate.

use candle_core::backprop::GradStore;
use candle_core::{DType, Result, Tensor, Var};

/// Per-variable Adam state.
#[derive(Debug)]
pub struct AdamParam {
    /// Name (as in [`crate::model::ActorCritic::named_vars`]).
    pub name: String,
    /// The variable.
    pub var: Var,
    /// First moment.
    pub m: Tensor,
    /// Second moment.
    pub v: Tensor,
    /// A learning rate of its own (None: the optimizer's, which the schedule adapts).
    pub lr_override: Option<f64>,
    /// Steps this variable took (torch's per-parameter `state['step']`): the exponent of
    /// its bias correction.
    pub step: u64,
}

/// Adam over a fixed, ordered list of variables.
#[derive(Debug)]
pub struct Adam {
    /// Learning rate (changed by the adaptive schedule).
    pub lr: f64,
    /// β₁.
    pub beta1: f64,
    /// β₂.
    pub beta2: f64,
    /// ε.
    pub eps: f64,
    /// Optimizer steps taken (every call of [`Adam::step`]; each variable counts its own
    /// in [`AdamParam::step`]).
    pub step_t: u64,
    /// State, in variable order.
    pub params: Vec<AdamParam>,
}

impl Adam {
    /// Zero moments for every variable.
    pub fn new(
        vars: Vec<(String, Var)>,
        lr: f64,
        beta1: f64,
        beta2: f64,
        eps: f64,
    ) -> Result<Self> {
        let params = vars
            .into_iter()
            .map(|(name, var)| {
                Ok(AdamParam {
                    m: var.zeros_like()?,
                    v: var.zeros_like()?,
                    name,
                    var,
                    lr_override: None,
                    step: 0,
                })
            })
            .collect::<Result<_>>()?;
        Ok(Self {
            lr,
            beta1,
            beta2,
            eps,
            step_t: 0,
            params,
        })
    }

    /// Global L2 norm of the gradients of all variables (summed in f64, in variable
    /// order, so it is deterministic).
    pub fn grad_norm(&self, grads: &GradStore) -> Result<f64> {
        let mut s = 0.0f64;
        for p in &self.params {
            if let Some(g) = grads.get(&p.var) {
                s += g
                    .sqr()?
                    .sum_all()?
                    .to_dtype(DType::F64)?
                    .to_scalar::<f64>()?;
            }
        }
        Ok(s.sqrt())
    }

    /// `clip_grad_norm_`: the factor `min(1, max_norm / (norm + 1e-6))` and the norm.
    pub fn clip_factor(&self, grads: &GradStore, max_norm: f64) -> Result<(f64, f64)> {
        let norm = self.grad_norm(grads)?;
        let c = max_norm / (norm + 1e-6);
        Ok((if c < 1.0 { c } else { 1.0 }, norm))
    }

    /// One Adam step with the gradients multiplied by `grad_scale` (the clip factor).
    pub fn step(&mut self, grads: &GradStore, grad_scale: f64) -> Result<()> {
        self.step_t += 1;
        for p in &mut self.params {
            let Some(g) = grads.get(&p.var) else { continue };
            p.step += 1;
            let t = i32::try_from(p.step).unwrap_or(i32::MAX);
            let bc1 = 1.0 - self.beta1.powi(t);
            let bc2 = 1.0 - self.beta2.powi(t);
            let inv_sqrt_bc2 = 1.0 / bc2.sqrt();
            let step_size = p.lr_override.unwrap_or(self.lr) / bc1;
            let g = if grad_scale != 1.0 {
                g.affine(grad_scale, 0.0)?
            } else {
                g.clone()
            };
            p.m = (p.m.affine(self.beta1, 0.0)? + g.affine(1.0 - self.beta1, 0.0)?)?.detach();
            p.v =
                (p.v.affine(self.beta2, 0.0)? + g.sqr()?.affine(1.0 - self.beta2, 0.0)?)?.detach();
            let denom = p.v.sqrt()?.affine(inv_sqrt_bc2, self.eps)?;
            let update = (&p.m / denom)?.affine(step_size, 0.0)?;
            p.var.set(&(p.var.as_tensor() - update)?)?;
        }
        Ok(())
    }
}

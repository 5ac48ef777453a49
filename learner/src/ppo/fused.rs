//! The update's pass through the actor and the critic with [`crate::fused_mlp`]: the two
//! networks' forward passes (and later their backward passes) run at the same time, one
//! on each half of the threads, or one after the other on all of them
//! (`network_pass`), and their outputs enter the loss graph as leaves, so candle
//! differentiates only the small rest of the loss. Used for f32 on the CPU while
//! [`crate::ops::fused`] is on and `network_pass` is not `graph`; otherwise the update
//! differentiates the whole graph.

use super::{ppo_loss_at, Loss, LossInputs, NetworkPass, Ppo, PpoError};
use crate::fused_mlp::{LayerParams, MlpWorkspace};
use crate::model::{to_f32_vec, Network};
use candle_core::backprop::GradStore;
use candle_core::{DType, Tensor, Var};

/// Reused buffers of the fused pass (one workspace per network, the actor's input).
#[derive(Debug, Default)]
pub(crate) struct FusedBuffers {
    actor: MlpWorkspace,
    critic: MlpWorkspace,
    /// The actor's columns of the observation rows (asymmetric actor-critic only).
    actor_x: Vec<f32>,
}

/// One network's parameters copied out of its variables.
struct NetParams {
    layers: Vec<(Vec<f32>, Vec<f32>, usize, usize)>,
}

impl NetParams {
    fn of(net: &Network) -> Result<Self, PpoError> {
        let layers = net
            .layers
            .iter()
            .map(|l| {
                let (n_out, n_in) = l.weight.as_tensor().dims2()?;
                Ok((to_f32_vec(&l.weight)?, to_f32_vec(&l.bias)?, n_in, n_out))
            })
            .collect::<Result<_, PpoError>>()?;
        Ok(Self { layers })
    }

    fn views(&self) -> Vec<LayerParams<'_>> {
        self.layers
            .iter()
            .map(|(w, b, n_in, n_out)| LayerParams {
                weight: w,
                bias: b,
                n_in: *n_in,
                n_out: *n_out,
            })
            .collect()
    }
}

/// What the backward pass needs from the forward pass.
pub(super) struct FusedPass {
    actor: NetParams,
    critic: NetParams,
    actor_out: Var,
    critic_out: Var,
}

/// `a` and `b` at the same time (rayon's join) or one after the other.
fn both<A: Send, B: Send>(
    side_by_side: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    if side_by_side {
        rayon::join(a, b)
    } else {
        (a(), b())
    }
}

impl Ppo {
    /// Whether the update runs the networks outside candle's graph (f32 on the CPU,
    /// fused ops on, `network_pass` not `graph`).
    pub fn fused_pass_usable(&self) -> bool {
        self.cfg.network_pass != NetworkPass::Graph
            && crate::ops::fused()
            && self.device.is_cpu()
            && self.model.std.as_tensor().dtype() == DType::F32
    }

    /// Threads for each network's products, and whether the two run side by side.
    fn pass_threads(&self) -> (usize, bool) {
        let n = rayon::current_num_threads();
        match self.cfg.network_pass {
            NetworkPass::SideBySide => ((n / 2).max(1), true),
            _ => (n, false),
        }
    }

    /// The loss of the gathered minibatch (`self.mb`, normalized) with the networks run
    /// by [`crate::fused_mlp`]; the returned pass continues in [`Self::fused_backward`].
    pub(super) fn fused_loss(
        &mut self,
        inputs: &LossInputs,
    ) -> Result<(Loss, FusedPass), PpoError> {
        let actor = NetParams::of(&self.model.actor)?;
        let critic = NetParams::of(&self.model.critic)?;
        let (d, da) = (self.model.num_obs, self.model.num_actor_obs);
        let rows = self.mb.len;
        let (t, side_by_side) = self.pass_threads();
        let obs = &self.mb.obs[..rows * d];
        let buf = &mut self.fused;
        let actor_x: &[f32] = if da < d {
            buf.actor_x.clear();
            for row in obs.chunks_exact(d) {
                buf.actor_x.extend_from_slice(&row[..da]);
            }
            &buf.actor_x
        } else {
            obs
        };
        let (av, cv) = (actor.views(), critic.views());
        let (a_ws, c_ws) = (&mut buf.actor, &mut buf.critic);
        let (a_out, c_out) = both(
            side_by_side,
            || a_ws.forward(&av, actor_x, rows, t).map(<[f32]>::to_vec),
            || c_ws.forward(&cv, obs, rows, t).map(<[f32]>::to_vec),
        );
        let dev = &self.device;
        let a = self.model.num_actions;
        let actor_out = Var::from_tensor(&Tensor::from_vec(a_out?, (rows, a), dev)?)?;
        let critic_out = Var::from_tensor(&Tensor::from_vec(c_out?, (rows, 1), dev)?)?;
        let mu = match &self.model.action_scale {
            Some(s) => actor_out.as_tensor().broadcast_mul(s)?,
            None => actor_out.as_tensor().clone(),
        };
        let value = critic_out.as_tensor().squeeze(1)?;
        let loss = ppo_loss_at(&self.model, mu, value, inputs, &self.cfg)?;
        Ok((
            loss,
            FusedPass {
                actor,
                critic,
                actor_out,
                critic_out,
            },
        ))
    }

    /// Gradients of `total` (built on [`Self::fused_loss`]'s graph): candle's backward
    /// pass to the two networks' outputs, then both networks' backward passes side by
    /// side; the layers' gradients are put into the store under their variables. A network
    /// whose output got no gradient (the actor during the value warm-up) gets none.
    pub(super) fn fused_backward(
        &mut self,
        total: &Tensor,
        pass: FusedPass,
    ) -> Result<GradStore, PpoError> {
        let mut grads = total.backward()?;
        let d_actor = grads
            .remove(pass.actor_out.as_tensor())
            .map(|g| to_f32_vec(&g))
            .transpose()?;
        let d_critic = grads
            .remove(pass.critic_out.as_tensor())
            .map(|g| to_f32_vec(&g))
            .transpose()?;
        let (d, da) = (self.model.num_obs, self.model.num_actor_obs);
        let rows = self.mb.len;
        let (t, side_by_side) = self.pass_threads();
        let obs = &self.mb.obs[..rows * d];
        let buf = &mut self.fused;
        let actor_x: &[f32] = if da < d { &buf.actor_x } else { obs };
        let (av, cv) = (pass.actor.views(), pass.critic.views());
        let (a_ws, c_ws) = (&mut buf.actor, &mut buf.critic);
        let (ga, gc) = both(
            side_by_side,
            || {
                d_actor
                    .as_deref()
                    .map(|g| a_ws.backward(&av, actor_x, g, t))
                    .transpose()
            },
            || {
                d_critic
                    .as_deref()
                    .map(|g| c_ws.backward(&cv, obs, g, t))
                    .transpose()
            },
        );
        let dev = &self.device;
        for (net, layer_grads) in [(&self.model.actor, ga?), (&self.model.critic, gc?)] {
            let Some(layer_grads) = layer_grads else {
                continue;
            };
            for (l, g) in net.layers.iter().zip(layer_grads) {
                let shape = l.weight.as_tensor().dims2()?;
                grads.insert(
                    l.weight.as_tensor(),
                    Tensor::from_vec(g.weight, shape, dev)?,
                );
                let n = g.bias.len();
                grads.insert(l.bias.as_tensor(), Tensor::from_vec(g.bias, n, dev)?);
            }
        }
        Ok(grads)
    }
}

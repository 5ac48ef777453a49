//! [`Mlp`]: allocation-free inference of a policy network, one observation at a time or
//! in blocks of observations (the actors' batched path).

use super::dot::{dot, dot_block};
use super::{elu, PolicyError, PolicyFile};
use crate::action::NUM_ACTIONS;

/// One dense layer, weights `[out, in]` row-major.
#[derive(Debug, Clone)]
struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    n_in: usize,
    n_out: usize,
}

/// Allocation-free inference of a [`PolicyFile`]'s network.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Dense>,
    mean: Vec<f32>,
    std: Vec<f32>,
    obs_clip: f32,
    x: Vec<f32>,
    y: Vec<f32>,
    /// `width` (the widest layer).
    width: usize,
    /// [`BLOCK`] × `width` activations of the batched path.
    xb: Vec<f32>,
    yb: Vec<f32>,
}

/// Observations evaluated together by [`Mlp::act_batch_rows`]: one pass over each weight
/// row serves all of them (the weights, 0.8 MB for [512, 256, 128], do not fit in L2).
pub(super) const BLOCK: usize = 4;

impl Mlp {
    /// Build from a validated policy (validates again; buffers are allocated here).
    pub fn new(p: &PolicyFile) -> Result<Self, PolicyError> {
        let dims = p.layer_dims()?;
        let width = dims
            .iter()
            .map(|&(i, o)| i.max(o))
            .max()
            .unwrap_or(NUM_ACTIONS);
        let layers = p
            .layers
            .iter()
            .zip(&dims)
            .map(|((w, b), &(n_in, n_out))| Dense {
                w: w.clone(),
                b: b.clone(),
                n_in,
                n_out,
            })
            .collect();
        Ok(Self {
            layers,
            mean: p.obs_mean.clone(),
            std: p.obs_std.clone(),
            obs_clip: p.meta.obs_clip,
            x: vec![0.0; width],
            y: vec![0.0; width],
            width,
            xb: vec![0.0; BLOCK * width],
            yb: vec![0.0; BLOCK * width],
        })
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.mean.len()
    }

    /// Action mean for one observation. Panics if `obs.len() != obs_dim()`.
    pub fn act(&mut self, obs: &[f32], out: &mut [f32; NUM_ACTIONS]) {
        assert_eq!(obs.len(), self.obs_dim(), "observation length");
        self.act_impl(obs, out)
    }

    #[inline(always)]
    fn act_impl(&mut self, obs: &[f32], out: &mut [f32; NUM_ACTIONS]) {
        let c = self.obs_clip;
        for (((x, o), m), s) in self.x.iter_mut().zip(obs).zip(&self.mean).zip(&self.std) {
            *x = ((o - m) / s).clamp(-c, c);
        }
        let last = self.layers.len() - 1;
        for (k, l) in self.layers.iter().enumerate() {
            let x = &self.x[..l.n_in];
            let y = &mut self.y[..l.n_out];
            for ((yo, row), b) in y.iter_mut().zip(l.w.chunks_exact(l.n_in)).zip(&l.b) {
                let v = dot(row, x) + b;
                *yo = if k == last { v } else { elu(v) };
            }
            std::mem::swap(&mut self.x, &mut self.y);
        }
        out.copy_from_slice(&self.x[..NUM_ACTIONS]);
    }

    /// Action means for `n` observations stored row-major in `obs` (`n × obs_dim`) into
    /// `out` (`n × 12`). Panics on wrong lengths.
    pub fn act_batch(&mut self, obs: &[f32], n: usize, out: &mut [f32]) {
        self.act_batch_rows(obs, n, self.obs_dim(), out);
    }

    /// [`Self::act_batch`] for rows of `row ≥ obs_dim` values of which the policy reads
    /// the first `obs_dim` (an asymmetric actor-critic's rows carry the critic-only
    /// terms after the policy's). Panics on wrong lengths.
    ///
    /// The actors' hot path: observations go through the network [`BLOCK`] at a time,
    /// each weight row read once for the block, and on a CPU with AVX2 the loops run in a
    /// copy compiled for it (the workspace targets baseline x86-64). Every output is
    /// bit-identical to [`Self::act`] on its row — same operations in the same order, no
    /// contraction into FMA — so what an actor samples around is what the robot runs.
    pub fn act_batch_rows(&mut self, obs: &[f32], n: usize, row: usize, out: &mut [f32]) {
        let d = self.obs_dim();
        assert!(row >= d, "row width {row} < policy obs dim {d}");
        assert_eq!(obs.len(), n * row, "observation batch length");
        assert_eq!(out.len(), n * NUM_ACTIONS, "action batch length");
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked above).
            return unsafe { self.act_batch_rows_avx2(obs, row, out) };
        }
        self.act_batch_rows_impl(obs, row, out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn act_batch_rows_avx2(&mut self, obs: &[f32], row: usize, out: &mut [f32]) {
        self.act_batch_rows_impl(obs, row, out)
    }

    #[inline(always)]
    fn act_batch_rows_impl(&mut self, obs: &[f32], row: usize, out: &mut [f32]) {
        let d = self.obs_dim();
        let full = obs.len() / (row * BLOCK);
        let (ob, orest) = obs.split_at(full * row * BLOCK);
        let (db, drest) = out.split_at_mut(full * BLOCK * NUM_ACTIONS);
        for (o, dst) in ob
            .chunks_exact(row * BLOCK)
            .zip(db.chunks_exact_mut(BLOCK * NUM_ACTIONS))
        {
            self.act_block(o, row, dst);
        }
        let mut a = [0.0f32; NUM_ACTIONS];
        for (o, dst) in orest
            .chunks_exact(row)
            .zip(drest.chunks_exact_mut(NUM_ACTIONS))
        {
            self.act_impl(&o[..d], &mut a);
            dst.copy_from_slice(&a);
        }
    }

    /// [`BLOCK`] observations (rows of `row` values) → `out` (`BLOCK × 12`), each exactly
    /// as [`Self::act`] computes it.
    #[inline(always)]
    fn act_block(&mut self, obs: &[f32], row: usize, out: &mut [f32]) {
        let (d, w, c) = (self.obs_dim(), self.width, self.obs_clip);
        for (o, x) in obs.chunks_exact(row).zip(self.xb.chunks_exact_mut(w)) {
            for (((x, o), m), s) in x[..d]
                .iter_mut()
                .zip(&o[..d])
                .zip(&self.mean)
                .zip(&self.std)
            {
                *x = ((o - m) / s).clamp(-c, c);
            }
        }
        let last = self.layers.len() - 1;
        for (k, l) in self.layers.iter().enumerate() {
            let xs: [&[f32]; BLOCK] = std::array::from_fn(|b| &self.xb[b * w..b * w + l.n_in]);
            for (j, (wr, bias)) in l.w.chunks_exact(l.n_in).zip(&l.b).enumerate() {
                let v = dot_block(wr, &xs);
                for (b, v) in v.iter().enumerate() {
                    let v = v + bias;
                    self.yb[b * w + j] = if k == last { v } else { elu(v) };
                }
            }
            std::mem::swap(&mut self.xb, &mut self.yb);
        }
        for (b, dst) in out.chunks_exact_mut(NUM_ACTIONS).enumerate() {
            dst.copy_from_slice(&self.xb[b * w..b * w + NUM_ACTIONS]);
        }
    }
}

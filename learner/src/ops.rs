//! Fused candle op for the hot path of the PPO update: one dense layer
//! `y = act(x Wᵀ + b)` (act = ELU with α = 1, or identity) as a single graph node.
//!
//! Why: profiling the update (`bench-ppo`, perf) showed, besides the matmuls, libm
//! `expf`/`expm1f` in ELU (~17 % of the time) and many full passes over the
//! `[24 576, 512]` activations, each a fresh 50 MB allocation (page faults + zeroing):
//! candle's `broadcast_add` for the bias, its ELU, ELU's backward (built from ~8
//! element-wise ops), and in the backward pass one zero-init + add per graph node.
//! The composite `matmul → broadcast_add → elu` is 4 nodes (with the transpose of W).
//!
//! [`linear`] on CPU is one [`CustomOp3`]:
//! - forward: candle's own CPU matmul (`BackendStorage::matmul`, the same gemm call as
//!   `Tensor::matmul`) into a fresh buffer, then bias and ELU **in place** in one pass;
//!   ELU is `deploy::policy::elu` (branch-free polynomial exp that vectorizes, the very
//!   function the robot runs);
//! - backward: one pass `dz = dy · (y > 0 ? 1 : y + 1)` (for x ≤ 0, y = eˣ − 1 so
//!   y + 1 = eˣ) that also accumulates `db = Σ_rows dz` (fixed row chunks, summed in
//!   order, so deterministic); then `dW = dzᵀ x` and `dx = dz W` with candle matmuls,
//!   and `dx` is skipped when `x` needs no gradient (the observations of the first layer).
//!
//! Everything stays in candle's graph and autograd. Other devices and dtypes fall back
//! to candle's composite ops, so the code stays device-generic. [`set_fused`] switches
//! the fused op off (benchmarks, gradient check of both paths).

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, CustomOp3, DType, Layout, Result, Shape, Tensor};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

static FUSED: AtomicBool = AtomicBool::new(true);
static SIMD: AtomicBool = AtomicBool::new(true);
/// Elements per rayon task.
const CHUNK: usize = 1 << 15;

/// Use the fused CPU op (default true).
pub fn set_fused(on: bool) {
    FUSED.store(on, Ordering::Relaxed);
}

/// Let the element-wise loops use AVX2 + FMA when the CPU has them (default true;
/// benchmarks and the bit-identity test switch it off).
pub fn set_simd(on: bool) {
    SIMD.store(on, Ordering::Relaxed);
}

/// Whether the element-wise loops run with AVX2 + FMA on this CPU.
pub fn simd_in_use() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        simd::avx2()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether the fused CPU op is in use.
pub fn fused() -> bool {
    FUSED.load(Ordering::Relaxed)
}

/// `act(x Wᵀ + b)` for `x [B, in]`, `W [out, in]`, `b [out]`; ELU (α = 1) when `elu`.
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor, elu: bool) -> Result<Tensor> {
    let fusable = fused()
        && x.device().is_cpu()
        && matches!(x.dtype(), DType::F32 | DType::F64)
        && x.rank() == 2
        && w.rank() == 2
        && b.rank() == 1
        && x.dtype() == w.dtype()
        && x.dtype() == b.dtype();
    if fusable {
        return x.apply_op3(w, &b.contiguous()?, Linear { elu });
    }
    let z = x.matmul(&w.t()?)?.broadcast_add(b)?;
    if elu {
        z.elu(1.0)
    } else {
        Ok(z)
    }
}

trait Float: Copy + Send + Sync + PartialOrd + std::ops::Add<Output = Self> {
    const ZERO: Self;
    const ONE: Self;
    fn elu(self) -> Self;
    fn mul(self, o: Self) -> Self;
}

impl Float for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    #[inline(always)]
    fn elu(self) -> Self {
        deploy::policy::elu(self)
    }
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        self * o
    }
}

impl Float for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    #[inline(always)]
    fn elu(self) -> Self {
        if self > 0.0 {
            self
        } else {
            self.exp_m1()
        }
    }
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        self * o
    }
}

fn contiguous<'a, T>(v: &'a [T], l: &Layout, op: &str) -> Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => Err(candle_core::Error::Msg(format!(
            "{op}: non-contiguous input"
        ))),
    }
}

fn rows_per_task(n: usize) -> usize {
    (CHUNK / n.max(1)).max(1)
}

/// `z[r, j] = act(z[r, j] + b[j])` in place, parallel over row blocks.
fn bias_act_in_place<T: Float>(z: &mut [T], b: &[T], elu: bool) {
    let n = b.len();
    z.par_chunks_mut(rows_per_task(n) * n)
        .for_each(|c| simd::bias_act_rows(c, b, elu));
}

/// The row loop of [`bias_act_in_place`] (compiled twice, see [`simd`]).
#[inline(always)]
fn bias_act_rows<T: Float>(c: &mut [T], b: &[T], elu: bool) {
    for row in c.chunks_exact_mut(b.len()) {
        if elu {
            for (o, b) in row.iter_mut().zip(b) {
                *o = (*o + *b).elu();
            }
        } else {
            for (o, b) in row.iter_mut().zip(b) {
                *o = *o + *b;
            }
        }
    }
}

#[inline(always)]
fn elu_grad<T: Float>(g: T, y: T) -> T {
    if y > T::ZERO {
        g
    } else {
        g.mul(y + T::ONE)
    }
}

/// `[B + 1, n]`: rows `0..B` = dz (ELU backward, or dy itself), row `B` = Σ_rows dz.
fn dz_db<T: Float>(g: &[T], y: &[T], n: usize, elu: bool) -> Vec<T> {
    let rows = g.len() / n;
    let mut out = vec![T::ZERO; (rows + 1) * n];
    let (dz, db) = out.split_at_mut(rows * n);
    db.copy_from_slice(&dz_db_into(g, y, n, elu, dz));
    out
}

/// `dz` (ELU backward of `g` at the outputs `y`, or `g` itself) written into `dz`, and
/// `Σ_rows dz` returned: per fixed row block in parallel, the blocks summed in order, so
/// the result does not depend on the thread count.
fn dz_db_into<T: Float>(g: &[T], y: &[T], n: usize, elu: bool, dz: &mut [T]) -> Vec<T> {
    let step = rows_per_task(n) * n;
    let partials: Vec<Vec<T>> = dz
        .par_chunks_mut(step)
        .zip(g.par_chunks(step).zip(y.par_chunks(step)))
        .map(|(o, (g, y))| {
            let mut acc = vec![T::ZERO; n];
            simd::dz_db_rows(o, g, y, &mut acc, elu);
            acc
        })
        .collect();
    let mut db = vec![T::ZERO; n];
    for p in partials {
        for (d, v) in db.iter_mut().zip(p) {
            *d = *d + v;
        }
    }
    db
}

/// `z[r, j] = act(z[r, j] + b[j])` in place for `z [rows, b.len()]` (ELU when `elu`):
/// the forward pass's element-wise step, for [`crate::fused_mlp`].
pub(crate) fn bias_act_f32(z: &mut [f32], b: &[f32], elu: bool) {
    bias_act_in_place(z, b, elu)
}

/// The backward pass's element-wise step for [`crate::fused_mlp`]: `dz` of the layer
/// with outputs `y [rows, n]` and output gradient `g`, written into `dz` (same length),
/// and the bias gradient `Σ_rows dz` returned (the fused op's own pass and order).
pub(crate) fn dz_db_f32(g: &[f32], y: &[f32], n: usize, elu: bool, dz: &mut [f32]) -> Vec<f32> {
    dz_db_into(g, y, n, elu, dz)
}

/// The row loop of [`dz_db`] over one block: `o = dz`, `acc += Σ_rows dz` (compiled twice,
/// see [`simd`]). Indexed over equal-length row slices so that the loop vectorizes (a
/// four-way `zip` did not: 17 % of an update's time went here, `perf`).
#[inline(always)]
fn dz_db_rows<T: Float>(o: &mut [T], g: &[T], y: &[T], acc: &mut [T], elu: bool) {
    let n = acc.len();
    for ((o, g), y) in o
        .chunks_exact_mut(n)
        .zip(g.chunks_exact(n))
        .zip(y.chunks_exact(n))
    {
        let (o, g, y) = (&mut o[..n], &g[..n], &y[..n]);
        for j in 0..n {
            let d = if elu { elu_grad(g[j], y[j]) } else { g[j] };
            o[j] = d;
            acc[j] = acc[j] + d;
        }
    }
}

/// Runtime CPU dispatch for the element-wise loops. The workspace is built for the
/// baseline x86-64 (SSE2) so that one binary runs on any robot or actor machine; gemm
/// picks its AVX2/FMA kernels at run time, and so do these loops: on a CPU with AVX2 and
/// FMA each loop runs in a copy compiled with those features (8-wide vectors instead of
/// 4; the `#[inline(always)]` loop bodies are inlined into the copies). No floating-point
/// contraction happens in either build (Rust never fuses `a * b + c` by itself), so both
/// give bit-identical results (`learner/tests/ops_simd.rs`).
mod simd {
    use super::Float;

    /// Whether the CPU has AVX2 and FMA (and the dispatch is not switched off).
    #[cfg(target_arch = "x86_64")]
    pub(super) fn avx2() -> bool {
        std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma")
            && super::SIMD.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// [`super::bias_act_rows`], dispatched.
    pub(super) fn bias_act_rows<T: Float>(c: &mut [T], b: &[T], elu: bool) {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU supports AVX2 and FMA (checked by `avx2`).
            return unsafe { bias_act_rows_avx2(c, b, elu) };
        }
        super::bias_act_rows(c, b, elu)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn bias_act_rows_avx2<T: Float>(c: &mut [T], b: &[T], elu: bool) {
        super::bias_act_rows(c, b, elu)
    }

    /// [`super::dz_db_rows`], dispatched.
    pub(super) fn dz_db_rows<T: Float>(o: &mut [T], g: &[T], y: &[T], acc: &mut [T], elu: bool) {
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: the CPU supports AVX2 and FMA (checked by `avx2`).
            return unsafe { dz_db_rows_avx2(o, g, y, acc, elu) };
        }
        super::dz_db_rows(o, g, y, acc, elu)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn dz_db_rows_avx2<T: Float>(o: &mut [T], g: &[T], y: &[T], acc: &mut [T], elu: bool) {
        super::dz_db_rows(o, g, y, acc, elu)
    }
}

/// One dense layer as a single graph node.
struct Linear {
    elu: bool,
}

impl CustomOp3 for Linear {
    fn name(&self) -> &'static str {
        "cpgrl-linear"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (m, k) = l1.shape().dims2()?;
        let (n, k2) = l2.shape().dims2()?;
        if k != k2 || l3.dims() != [n] {
            return Err(candle_core::Error::Msg(format!(
                "linear: x {:?}, W {:?}, b {:?}",
                l1.dims(),
                l2.dims(),
                l3.dims()
            )));
        }
        let wt = l2.transpose(0, 1)?;
        let mut out = s1.matmul(s2, (1, m, n, k), l1, &wt)?;
        match (&mut out, s3) {
            (CpuStorage::F32(z), CpuStorage::F32(b)) => {
                bias_act_in_place(z, contiguous(b, l3, "linear")?, self.elu)
            }
            (CpuStorage::F64(z), CpuStorage::F64(b)) => {
                bias_act_in_place(z, contiguous(b, l3, "linear")?, self.elu)
            }
            _ => return Err(candle_core::Error::Msg("linear: f32/f64 only".into())),
        }
        Ok((out, Shape::from((m, n))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (m, n) = y.dims2()?;
        let both = dy
            .contiguous()?
            .apply_op2_no_bwd(y, &DzDb { elu: self.elu })?;
        let dz = both.narrow(0, 0, m)?;
        let db = both.narrow(0, m, 1)?.reshape(n)?;
        let dw = dz.t()?.matmul(x)?;
        let dx = if x.track_op() {
            Some(dz.matmul(w)?)
        } else {
            None
        };
        Ok((dx, Some(dw), Some(db)))
    }
}

/// `(dy, y) → [dz; db]` (see [`dz_db`]).
struct DzDb {
    elu: bool,
}

impl CustomOp2 for DzDb {
    fn name(&self) -> &'static str {
        "cpgrl-linear-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (m, n) = l1.shape().dims2()?;
        let out = match (s1, s2) {
            (CpuStorage::F32(g), CpuStorage::F32(y)) => CpuStorage::F32(dz_db(
                contiguous(g, l1, "linear-grad")?,
                contiguous(y, l2, "linear-grad")?,
                n,
                self.elu,
            )),
            (CpuStorage::F64(g), CpuStorage::F64(y)) => CpuStorage::F64(dz_db(
                contiguous(g, l1, "linear-grad")?,
                contiguous(y, l2, "linear-grad")?,
                n,
                self.elu,
            )),
            _ => return Err(candle_core::Error::Msg("linear-grad: f32/f64 only".into())),
        };
        Ok((out, Shape::from((m + 1, n))))
    }
}

//! Fused candle ops for the hot path of the PPO update.
//!
//! Profiling the update (`bench-ppo`, perf) showed, besides the matmuls: libm `expf` /
//! `expm1f` in ELU (~17 % of the time), and many full passes over `[24 576, 512]`
//! activations — candle's `broadcast_add` for the bias, its ELU, and ELU's backward,
//! which candle builds from ~8 element-wise ops (`zeros_like`, `gt`, `le`, two casts,
//! two muls, an add), each a fresh 50 MB allocation. Here, on CPU:
//! - [`bias_elu`]: `y = ELU(z + b)` as one [`CustomOp2`], one pass; its backward is one
//!   pass `dz = dy · (y > 0 ? 1 : y + 1)` (for x ≤ 0, y = eˣ − 1 so y + 1 = eˣ) plus
//!   `db = Σ_rows dz`;
//! - [`elu`]: the same without the bias.
//!
//! ELU uses `deploy::policy::elu` (branch-free polynomial exp, vectorizes), the very
//! function the robot runs. Everything stays in candle's graph and autograd; only the
//! element-wise kernels are fused, and they run on rayon. Other devices and dtypes fall
//! back to candle's ops, so the code stays device-generic. [`set_fused`] switches the
//! fused kernels off (for benchmarks and the gradient check).

use candle_core::{CpuStorage, CustomOp1, CustomOp2, DType, Layout, Result, Shape, Tensor};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

static FUSED: AtomicBool = AtomicBool::new(true);
/// Elements per rayon task.
const CHUNK: usize = 1 << 15;

/// Use the fused CPU kernels (default true).
pub fn set_fused(on: bool) {
    FUSED.store(on, Ordering::Relaxed);
}

/// Whether the fused CPU kernels are in use.
pub fn fused() -> bool {
    FUSED.load(Ordering::Relaxed)
}

fn fusable(x: &Tensor) -> bool {
    fused() && x.device().is_cpu() && matches!(x.dtype(), DType::F32 | DType::F64)
}

/// ELU (α = 1).
pub fn elu(x: &Tensor) -> Result<Tensor> {
    if fusable(x) {
        x.contiguous()?.apply_op1(Elu)
    } else {
        x.elu(1.0)
    }
}

/// `ELU(z + b)` for `z [B, n]`, `b [n]`.
pub fn bias_elu(z: &Tensor, b: &Tensor) -> Result<Tensor> {
    if fusable(z) && z.rank() == 2 && b.rank() == 1 && z.dtype() == b.dtype() {
        z.contiguous()?.apply_op2(&b.contiguous()?, BiasElu)
    } else {
        elu(&z.broadcast_add(b)?)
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
        None => Err(candle_core::Error::Msg(format!("{op}: non-contiguous input"))),
    }
}

/// `out[i] = f(a[i], b[i % b.len()])`, parallel, rows of `b.len()` kept whole.
fn zip_rows<T: Float>(a: &[T], b: &[T], f: impl Fn(T, T) -> T + Sync + Send) -> Vec<T> {
    let n = b.len().max(1);
    let mut out = vec![T::ZERO; a.len()];
    let rows_per_task = (CHUNK / n).max(1) * n;
    out.par_chunks_mut(rows_per_task)
        .zip(a.par_chunks(rows_per_task))
        .for_each(|(o, a)| {
            for (o, a) in o.chunks_mut(n).zip(a.chunks(n)) {
                for ((o, a), b) in o.iter_mut().zip(a).zip(b) {
                    *o = f(*a, *b);
                }
            }
        });
    out
}

/// `out[i] = f(a[i], b[i])`, parallel.
fn zip_same<T: Float>(a: &[T], b: &[T], f: impl Fn(T, T) -> T + Sync + Send) -> Vec<T> {
    let mut out = vec![T::ZERO; a.len()];
    out.par_chunks_mut(CHUNK)
        .zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)))
        .for_each(|(o, (a, b))| {
            for ((o, a), b) in o.iter_mut().zip(a).zip(b) {
                *o = f(*a, *b);
            }
        });
    out
}

#[inline(always)]
fn elu_grad<T: Float>(g: T, y: T) -> T {
    if y > T::ZERO {
        g
    } else {
        g.mul(y + T::ONE)
    }
}

struct Elu;

impl CustomOp1 for Elu {
    fn name(&self) -> &'static str {
        "cpgrl-elu"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let out = match s {
            CpuStorage::F32(v) => {
                let x = contiguous(v, l, "elu")?;
                CpuStorage::F32(zip_same(x, x, |x, _| x.elu()))
            }
            CpuStorage::F64(v) => {
                let x = contiguous(v, l, "elu")?;
                CpuStorage::F64(zip_same(x, x, |x, _| x.elu()))
            }
            _ => return Err(candle_core::Error::Msg("elu: f32/f64 only".into())),
        };
        Ok((out, l.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad_res.contiguous()?.apply_op2_no_bwd(res, &EluGrad)?))
    }
}

struct BiasElu;

impl CustomOp2 for BiasElu {
    fn name(&self) -> &'static str {
        "cpgrl-bias-elu"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let n = *l1.dims().last().unwrap_or(&0);
        if l2.dims() != [n] {
            return Err(candle_core::Error::Msg("bias-elu: bias shape".into()));
        }
        let out = match (s1, s2) {
            (CpuStorage::F32(z), CpuStorage::F32(b)) => {
                let (z, b) = (contiguous(z, l1, "bias-elu")?, contiguous(b, l2, "bias-elu")?);
                CpuStorage::F32(zip_rows(z, b, |z, b| (z + b).elu()))
            }
            (CpuStorage::F64(z), CpuStorage::F64(b)) => {
                let (z, b) = (contiguous(z, l1, "bias-elu")?, contiguous(b, l2, "bias-elu")?);
                CpuStorage::F64(zip_rows(z, b, |z, b| (z + b).elu()))
            }
            _ => return Err(candle_core::Error::Msg("bias-elu: f32/f64 only".into())),
        };
        Ok((out, l1.shape().clone()))
    }

    fn bwd(
        &self,
        _z: &Tensor,
        _b: &Tensor,
        res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let dz = grad_res.contiguous()?.apply_op2_no_bwd(res, &EluGrad)?;
        let db = dz.sum(0)?;
        Ok((Some(dz), Some(db)))
    }
}

/// `dx = dy · (y > 0 ? 1 : y + 1)` from the upstream gradient and the ELU output.
struct EluGrad;

impl CustomOp2 for EluGrad {
    fn name(&self) -> &'static str {
        "cpgrl-elu-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let out = match (s1, s2) {
            (CpuStorage::F32(g), CpuStorage::F32(y)) => {
                let (g, y) = (contiguous(g, l1, "elu-grad")?, contiguous(y, l2, "elu-grad")?);
                CpuStorage::F32(zip_same(g, y, elu_grad))
            }
            (CpuStorage::F64(g), CpuStorage::F64(y)) => {
                let (g, y) = (contiguous(g, l1, "elu-grad")?, contiguous(y, l2, "elu-grad")?);
                CpuStorage::F64(zip_same(g, y, elu_grad))
            }
            _ => return Err(candle_core::Error::Msg("elu-grad: f32/f64 only".into())),
        };
        Ok((out, l1.shape().clone()))
    }
}

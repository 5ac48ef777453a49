//! Fused candle ops for the hot path of the PPO update.
//!
//! candle's built-in `Tensor::elu` is exact but its backward pass builds the derivative
//! from ~8 element-wise ops over the activation (`zeros_like`, `gt`, `le`, two dtype
//! casts, two muls, an add), each a full pass over a `[24 576, 512]` tensor. Here ELU
//! (α = 1) is a [`CustomOp1`] whose backward is one fused pass,
//! `dx = dy · (y > 0 ? 1 : y + 1)` (for x ≤ 0, y = eˣ − 1 so y + 1 = eˣ), both parallel
//! over rayon. The same candle graph and autograd are used; only the kernel is fused.
//! Non-CPU devices (and non-f32/f64 dtypes) fall back to `Tensor::elu`, so the code
//! stays device-generic. [`set_fused`] switches the fused kernels off (for benchmarks).

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

static FUSED: AtomicBool = AtomicBool::new(true);
/// Elements per rayon task.
const CHUNK: usize = 1 << 14;

/// Use the fused CPU kernels (default true).
pub fn set_fused(on: bool) {
    FUSED.store(on, Ordering::Relaxed);
}

/// Whether the fused CPU kernels are in use.
pub fn fused() -> bool {
    FUSED.load(Ordering::Relaxed)
}

/// ELU with α = 1, with a fused backward on CPU.
pub fn elu(x: &Tensor) -> Result<Tensor> {
    if fused() && x.device().is_cpu() && x.dtype().is_float() {
        let x = x.contiguous()?;
        match x.dtype() {
            candle_core::DType::F32 | candle_core::DType::F64 => return x.apply_op1(Elu),
            _ => {}
        }
    }
    x.elu(1.0)
}

fn contiguous<'a, T>(v: &'a [T], l: &Layout, op: &str) -> Result<&'a [T]> {
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => Err(candle_core::Error::Msg(format!(
            "{op}: non-contiguous input"
        ))),
    }
}

fn map1<T: Copy + Send + Sync>(x: &[T], f: impl Fn(T) -> T + Sync + Send) -> Vec<T> {
    let mut out = Vec::with_capacity(x.len());
    x.par_iter()
        .with_min_len(CHUNK)
        .map(|v| f(*v))
        .collect_into_vec(&mut out);
    out
}

fn map2<T: Copy + Send + Sync>(a: &[T], b: &[T], f: impl Fn(T, T) -> T + Sync + Send) -> Vec<T> {
    let mut out = Vec::with_capacity(a.len());
    a.par_iter()
        .zip(b.par_iter())
        .with_min_len(CHUNK)
        .map(|(x, y)| f(*x, *y))
        .collect_into_vec(&mut out);
    out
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
                CpuStorage::F32(map1(x, |v| if v > 0.0 { v } else { v.exp_m1() }))
            }
            CpuStorage::F64(v) => {
                let x = contiguous(v, l, "elu")?;
                CpuStorage::F64(map1(x, |v| if v > 0.0 { v } else { v.exp_m1() }))
            }
            _ => return Err(candle_core::Error::Msg("elu: f32/f64 only".into())),
        };
        Ok((out, l.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let g = grad_res.contiguous()?;
        Ok(Some(g.apply_op2_no_bwd(res, &EluGrad)?))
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
                let (g, y) = (
                    contiguous(g, l1, "elu-grad")?,
                    contiguous(y, l2, "elu-grad")?,
                );
                CpuStorage::F32(map2(g, y, |g, y| if y > 0.0 { g } else { g * (y + 1.0) }))
            }
            (CpuStorage::F64(g), CpuStorage::F64(y)) => {
                let (g, y) = (
                    contiguous(g, l1, "elu-grad")?,
                    contiguous(y, l2, "elu-grad")?,
                );
                CpuStorage::F64(map2(g, y, |g, y| if y > 0.0 { g } else { g * (y + 1.0) }))
            }
            _ => return Err(candle_core::Error::Msg("elu-grad: f32/f64 only".into())),
        };
        Ok((out, l1.shape().clone()))
    }
}

//! Dense dot-product kernels of the MLP: one vector, or [`BLOCK`] vectors per weight row,
//! with the same fixed summation order so both give bit-identical results.

use super::mlp::BLOCK;

/// [`dot`] of one weight row with [`BLOCK`] vectors: per vector the same 16-accumulator
/// sums in the same order, so each result is bit-identical to `dot(a, x[b])`.
#[inline(always)]
pub(super) fn dot_block(a: &[f32], x: &[&[f32]; BLOCK]) -> [f32; BLOCK] {
    const L: usize = 16;
    let m = a.len() - a.len() % L;
    let (ac, ar) = a.split_at(m);
    let [x0, x1, x2, x3] = *x;
    let (mut s0, mut s1, mut s2, mut s3) = ([0.0f32; L], [0.0f32; L], [0.0f32; L], [0.0f32; L]);
    for ((((av, v0), v1), v2), v3) in ac
        .chunks_exact(L)
        .zip(x0.chunks_exact(L))
        .zip(x1.chunks_exact(L))
        .zip(x2.chunks_exact(L))
        .zip(x3.chunks_exact(L))
    {
        for i in 0..L {
            s0[i] += av[i] * v0[i];
            s1[i] += av[i] * v1[i];
            s2[i] += av[i] * v2[i];
            s3[i] += av[i] * v3[i];
        }
    }
    let finish = |acc: [f32; L], x: &[f32]| {
        let mut s: f32 = acc.iter().sum();
        for (y, x) in ar.iter().zip(&x[m..]) {
            s += y * x;
        }
        s
    };
    [
        finish(s0, x0),
        finish(s1, x1),
        finish(s2, x2),
        finish(s3, x3),
    ]
}

/// Dot product with 16 independent accumulators so the compiler vectorizes it.
#[inline]
pub(super) fn dot(a: &[f32], b: &[f32]) -> f32 {
    const L: usize = 16;
    let mut acc = [0.0f32; L];
    let (ac, ar) = a.split_at(a.len() - a.len() % L);
    let (bc, br) = b.split_at(ac.len());
    for (x, y) in ac.chunks_exact(L).zip(bc.chunks_exact(L)) {
        for i in 0..L {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ar.iter().zip(br) {
        s += x * y;
    }
    s
}

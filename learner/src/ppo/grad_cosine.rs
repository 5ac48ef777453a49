//! The gradient-agreement diagnostic: flat policy gradients and their mean pairwise cosine.

use super::PpoError;
use crate::model::to_f32_vec;

/// The gradients of `vars` (missing ones as zeros) as one flat vector.
pub(super) fn flat_grads(
    grads: &candle_core::backprop::GradStore,
    vars: &[candle_core::Var],
) -> Result<Vec<f32>, PpoError> {
    let mut out = Vec::new();
    for v in vars {
        match grads.get(v.as_tensor()) {
            Some(g) => out.extend(to_f32_vec(g)?),
            None => out.extend(std::iter::repeat_n(0.0, v.as_tensor().elem_count())),
        }
    }
    Ok(out)
}

/// Mean cosine over all pairs of `vectors` (summed in f64); NaN with fewer than two or
/// when a vector is zero.
pub fn mean_pairwise_cosine(vectors: &[Vec<f32>]) -> f64 {
    let dot = |a: &[f32], b: &[f32]| -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| f64::from(*x) * f64::from(*y))
            .sum()
    };
    let norms: Vec<f64> = vectors.iter().map(|v| dot(v, v).sqrt()).collect();
    let (mut sum, mut pairs) = (0.0, 0usize);
    for i in 0..vectors.len() {
        for j in i + 1..vectors.len() {
            sum += dot(&vectors[i], &vectors[j]) / (norms[i] * norms[j]);
            pairs += 1;
        }
    }
    if pairs == 0 {
        f64::NAN
    } else {
        sum / pairs as f64
    }
}

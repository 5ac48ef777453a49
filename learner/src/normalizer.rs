//! Running observation normalization (rsl_rl `EmpiricalNormalization`), with exact
//! Welford/Chan merging of batches in f64.
//!
//! `normalized = clip((o − mean) / std, ±clip)` with `std = √var + eps` (eps 1e-2 as
//! rsl_rl), so the exported std is always > 0. The statistics are frozen during a PPO
//! update (the stored log-probs were computed with them) and updated from the batch
//! afterwards; the policy file carries them as `obs_norm.mean` / `obs_norm.std`.

use serde::{Deserialize, Serialize};

/// Running mean and variance per observation dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Running mean.
    pub mean: Vec<f64>,
    /// Running sum of squared deviations (Welford's M2).
    pub m2: Vec<f64>,
    /// Number of samples seen.
    pub count: u64,
    /// Added to √var.
    pub eps: f64,
}

impl Normalizer {
    /// Identity statistics for `dim` observations.
    pub fn new(dim: usize, eps: f64) -> Self {
        Self {
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
            count: 0,
            eps,
        }
    }

    /// Dimension.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Merge a batch `obs` (`n × dim`, row-major) into the statistics.
    pub fn update(&mut self, obs: &[f32]) {
        let d = self.dim();
        let n = obs.len() / d;
        if n == 0 {
            return;
        }
        let mut bmean = vec![0.0f64; d];
        for row in obs.chunks_exact(d) {
            for (m, o) in bmean.iter_mut().zip(row) {
                *m += *o as f64;
            }
        }
        for m in &mut bmean {
            *m /= n as f64;
        }
        let mut bm2 = vec![0.0f64; d];
        for row in obs.chunks_exact(d) {
            for ((s, o), m) in bm2.iter_mut().zip(row).zip(&bmean) {
                let e = *o as f64 - m;
                *s += e * e;
            }
        }
        let (na, nb) = (self.count as f64, n as f64);
        let tot = na + nb;
        for i in 0..d {
            let delta = bmean[i] - self.mean[i];
            self.mean[i] += delta * nb / tot;
            self.m2[i] += bm2[i] + delta * delta * na * nb / tot;
        }
        self.count += n as u64;
    }

    /// Population variance (0 before any sample).
    pub fn var(&self) -> Vec<f64> {
        let c = self.count.max(1) as f64;
        self.m2.iter().map(|m| m / c).collect()
    }

    /// Mean as f32 (for the policy file).
    pub fn mean_f32(&self) -> Vec<f32> {
        self.mean.iter().map(|m| *m as f32).collect()
    }

    /// `√var + eps` as f32 (for the policy file); 1 before any sample.
    pub fn std_f32(&self) -> Vec<f32> {
        if self.count == 0 {
            return vec![1.0; self.dim()];
        }
        self.var()
            .iter()
            .map(|v| (v.sqrt() + self.eps) as f32)
            .collect()
    }
}

/// Normalize `obs` (`n × mean.len()`) in place: `clip((o − mean)/std, ±clip)`, in f32
/// exactly as `deploy::policy::Mlp` does.
pub fn normalize_in_place(obs: &mut [f32], mean: &[f32], std: &[f32], clip: f32) {
    let d = mean.len();
    for row in obs.chunks_exact_mut(d) {
        for ((o, m), s) in row.iter_mut().zip(mean).zip(std) {
            *o = ((*o - m) / s).clamp(-clip, clip);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batched_welford_equals_two_pass() {
        let data: Vec<f32> = (0..300)
            .map(|i| ((i * 37 % 101) as f32) * 0.1 - 3.0)
            .collect();
        let mut n = Normalizer::new(3, 0.0);
        n.update(&data[..60]);
        n.update(&data[60..]);
        for j in 0..3 {
            let col: Vec<f64> = data.iter().skip(j).step_by(3).map(|v| *v as f64).collect();
            let m = col.iter().sum::<f64>() / col.len() as f64;
            let v = col.iter().map(|x| (x - m).powi(2)).sum::<f64>() / col.len() as f64;
            assert!((n.mean[j] - m).abs() < 1e-12);
            assert!((n.var()[j] - v).abs() < 1e-10);
        }
        assert_eq!(n.count, 100);
    }
}

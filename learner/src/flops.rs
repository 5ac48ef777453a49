//! Floating-point work of the learner's update and the machine's f32 FMA throughput, so a
//! benchmark can say what fraction of the box's peak an update reaches on any box.
//!
//! - [`mlp_update_flops`]: the closed-form FLOP count of PPO's forward and backward passes
//!   through the actor and critic MLPs (matrix products only: 2·k·n per sample and layer
//!   forward, twice that backward, for the input gradient and the weight gradient), and
//!   [`mlp_update_flops_computed`], the same without the first layers' input gradients,
//!   which no pass forms;
//! - [`fma_probe`]: a register-only loop of fused multiply-adds on `threads` threads at
//!   once (the widest of AVX-512F, AVX2+FMA or scalar `mul_add` that the CPU has, with
//!   enough independent accumulators to cover the FMA latency); its count of operations is
//!   exact and checked against the values it computes (`x ← x·1 + 1` per lane and step).

use std::time::Instant;

/// FLOPs of one PPO update's matrix products: `epochs` passes over `samples`, forward and
/// backward, through an actor `obs_dim → hidden… → actions` and a critic
/// `critic_obs_dim → hidden… → 1`.
pub fn mlp_update_flops(
    obs_dim: usize,
    critic_obs_dim: usize,
    hidden: &[usize],
    actions: usize,
    samples: usize,
    epochs: usize,
) -> f64 {
    let macs = |input: usize, out: usize| {
        let mut dims = vec![input];
        dims.extend_from_slice(hidden);
        dims.push(out);
        dims.windows(2).map(|w| (w[0] * w[1]) as f64).sum::<f64>()
    };
    let per_sample = macs(obs_dim, actions) + macs(critic_obs_dim, 1);
    // 2 FLOPs per multiply-add; backward = input gradient + weight gradient = 2 × forward.
    3.0 * 2.0 * per_sample * samples as f64 * epochs as f64
}

/// FLOPs of the matrix products one PPO update actually runs: [`mlp_update_flops`]
/// without the input gradients of the two first layers (the observations need none, so
/// neither the graph nor the fused pass forms them).
pub fn mlp_update_flops_computed(
    obs_dim: usize,
    critic_obs_dim: usize,
    hidden: &[usize],
    actions: usize,
    samples: usize,
    epochs: usize,
) -> f64 {
    let first = hidden.first().map_or(0, |h| (obs_dim + critic_obs_dim) * h) as f64;
    mlp_update_flops(obs_dim, critic_obs_dim, hidden, actions, samples, epochs)
        - 2.0 * first * samples as f64 * epochs as f64
}

/// Which instructions the probe ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FmaKind {
    /// 512-bit `vfmadd` (16 f32 lanes).
    Avx512,
    /// 256-bit `vfmadd` (8 f32 lanes).
    Avx2Fma,
    /// Scalar `f32::mul_add`.
    Scalar,
}

impl FmaKind {
    /// The widest kind this CPU supports.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Self::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Self::Avx2Fma;
            }
        }
        Self::Scalar
    }

    /// f32 lanes per instruction.
    pub fn lanes(self) -> usize {
        match self {
            Self::Avx512 => 16,
            Self::Avx2Fma => 8,
            Self::Scalar => 1,
        }
    }

    /// Name for reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Avx512 => "avx512f",
            Self::Avx2Fma => "avx2+fma",
            Self::Scalar => "scalar",
        }
    }
}

/// Independent accumulators per thread (enough to cover an FMA latency of 4–5 cycles on
/// two pipes, within 16 vector registers).
pub const ACCUMULATORS: usize = 12;

/// What [`fma_probe`] measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FmaProbe {
    /// Instructions used.
    pub kind: FmaKind,
    /// Threads run at once.
    pub threads: usize,
    /// Loop steps per thread.
    pub steps: u64,
    /// FLOPs done: threads × steps × ACCUMULATORS × lanes × 2.
    pub flops: f64,
    /// Wall time (s) from the first thread's start to the last thread's end.
    pub seconds: f64,
    /// Every lane of every accumulator ended at `min(steps, 2^24)` (it starts at 0 and adds
    /// 1 per step; f32 stops counting at 2^24).
    pub exact: bool,
}

impl FmaProbe {
    /// Throughput (GFLOP/s).
    pub fn gflops(&self) -> f64 {
        self.flops / self.seconds / 1e9
    }
}

/// `steps` FMA steps on each of `threads` threads, all started together.
pub fn fma_probe(threads: usize, steps: u64) -> FmaProbe {
    let kind = FmaKind::detect();
    let threads = threads.max(1);
    let barrier = std::sync::Barrier::new(threads);
    let (seconds, exact) = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                let b = &barrier;
                s.spawn(move || {
                    b.wait();
                    let t0 = Instant::now();
                    let sums = run(kind, steps);
                    (t0, Instant::now(), sums)
                })
            })
            .collect();
        let (mut start, mut end, mut exact) = (None::<Instant>, None::<Instant>, true);
        for h in handles {
            let (t0, t1, sums) = h.join().expect("probe thread");
            start = Some(start.map_or(t0, |s| s.min(t0)));
            end = Some(end.map_or(t1, |e| e.max(t1)));
            // f32 counts exactly to 2^24, where x + 1 rounds back to x.
            exact &= sums.iter().all(|&v| v == steps.min(1 << 24) as f32);
        }
        let secs = match (start, end) {
            (Some(a), Some(b)) => b.duration_since(a).as_secs_f64(),
            _ => 0.0,
        };
        (secs, exact)
    });
    FmaProbe {
        kind,
        threads,
        steps,
        flops: threads as f64 * steps as f64 * (ACCUMULATORS * kind.lanes()) as f64 * 2.0,
        seconds,
        exact,
    }
}

/// One thread's loop; returns one lane of each accumulator.
fn run(kind: FmaKind, steps: u64) -> [f32; ACCUMULATORS] {
    match kind {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `detect` found the CPU features the function is compiled for.
        FmaKind::Avx512 => unsafe { x86::avx512(steps) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        FmaKind::Avx2Fma => unsafe { x86::avx2(steps) },
        _ => scalar(steps),
    }
}

fn scalar(steps: u64) -> [f32; ACCUMULATORS] {
    let mut acc = [0.0f32; ACCUMULATORS];
    let one = std::hint::black_box(1.0f32);
    for _ in 0..steps {
        for a in acc.iter_mut() {
            *a = a.mul_add(one, one);
        }
    }
    acc
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::ACCUMULATORS;
    use std::arch::x86_64::*;

    /// 12 × 8 lanes of `x ← x·1 + 1`.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn avx2(steps: u64) -> [f32; ACCUMULATORS] {
        let one = _mm256_set1_ps(std::hint::black_box(1.0));
        let mut acc = [_mm256_setzero_ps(); ACCUMULATORS];
        for _ in 0..steps {
            // A fixed-size loop over the array: unrolled, the accumulators stay in
            // registers.
            for a in acc.iter_mut() {
                *a = _mm256_fmadd_ps(*a, one, one);
            }
        }
        acc.map(|v| _mm256_cvtss_f32(v))
    }

    /// 12 × 16 lanes of `x ← x·1 + 1`.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn avx512(steps: u64) -> [f32; ACCUMULATORS] {
        let one = _mm512_set1_ps(std::hint::black_box(1.0));
        let mut acc = [_mm512_setzero_ps(); ACCUMULATORS];
        for _ in 0..steps {
            for a in acc.iter_mut() {
                *a = _mm512_fmadd_ps(*a, one, one);
            }
        }
        acc.map(|v| _mm_cvtss_f32(_mm512_castps512_ps128(v)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn update_flops_match_the_hand_count_at_the_paper_size() {
        // Actor 80→512→256→128→12, critic 80→512→256→128→1, 98 304 samples, 5 epochs.
        let actor = 80 * 512 + 512 * 256 + 256 * 128 + 128 * 12;
        let critic = 80 * 512 + 512 * 256 + 256 * 128 + 128;
        let want = 6.0 * (actor + critic) as f64 * 98_304.0 * 5.0;
        let got = mlp_update_flops(80, 80, &[512, 256, 128], 12, 98_304, 5);
        assert_eq!(got, want);
        assert!((got / 1.213e12 - 1.0).abs() < 1e-3, "{got}");
        // Without the two 80 × 512 first-layer input gradients (2 FLOPs per MAC).
        let computed = mlp_update_flops_computed(80, 80, &[512, 256, 128], 12, 98_304, 5);
        assert_eq!(
            computed,
            want - 2.0 * (2 * 80 * 512) as f64 * 98_304.0 * 5.0
        );
        assert!((computed / 1.1325e12 - 1.0).abs() < 1e-3, "{computed}");
    }

    #[test]
    fn probe_counts_exactly_what_it_computed() {
        for threads in [1, 2] {
            let p = fma_probe(threads, 10_000);
            assert!(p.exact, "{p:?}");
            let want = threads as f64 * 10_000.0 * (ACCUMULATORS * p.kind.lanes()) as f64 * 2.0;
            assert_eq!(p.flops, want);
            assert!(p.seconds > 0.0 && p.gflops().is_finite());
        }
        // The scalar loop as well, whatever the CPU; past 2^24 the count saturates.
        assert!(scalar(1000).iter().all(|&v| v == 1000.0));
        assert!(fma_probe(1, (1 << 24) + 10).exact);
    }
}

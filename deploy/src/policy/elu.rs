//! The ELU activation with its branch-free, libm-free eˣ approximation, shared by deploy
//! inference and the learner's training kernels.

/// ELU with α = 1: `x` for x > 0, `eˣ − 1` otherwise. Branch-free and without libm calls
/// (Cephes `expf` polynomial), so loops over it vectorize. The learner's training kernels
/// use this same function, so training and deployment compute the identical activation.
#[inline(always)]
pub fn elu(x: f32) -> f32 {
    let e = exp_neg(x.min(0.0)) - 1.0;
    // NaN propagates (x.min(0) would hide it).
    if x > 0.0 || x.is_nan() {
        x
    } else {
        e
    }
}

/// eˣ for x ≤ 0 (returns 0 below −87.3, where f32 eˣ is denormal).
#[inline(always)]
fn exp_neg(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    const ROUND: f32 = 12_582_912.0; // 1.5·2²³: adding and subtracting rounds to nearest
    let xc = x.max(-87.0);
    let n = (xc * LOG2E + ROUND) - ROUND;
    let r = xc - n * C1 - n * C2;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 0.166_666_65;
    p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    let scale = f32::from_bits(((n as i32 + 127) << 23) as u32);
    let v = e * scale;
    if x < -87.0 {
        0.0
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_elu_matches_libm() {
        let mut worst = 0.0f64;
        let mut x = -100.0f32;
        while x < 5.0 {
            let exact = if x > 0.0 {
                x as f64
            } else {
                (x as f64).exp_m1()
            };
            worst = worst.max((elu(x) as f64 - exact).abs());
            x += 0.000_37;
        }
        assert!(worst < 2e-7, "max abs error {worst}");
        assert_eq!(elu(0.0), 0.0);
        assert_eq!(elu(-200.0), -1.0);
        assert_eq!(elu(3.5), 3.5);
        assert!(elu(f32::NAN).is_nan());
    }
}

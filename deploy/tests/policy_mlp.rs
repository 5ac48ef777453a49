//! `deploy::policy::Mlp` against a plain f64 reference forward pass.

use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, Mlp, PolicyFile, PolicyMeta};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn policy(rng: &mut ChaCha8Rng, hidden: &[usize]) -> PolicyFile {
    let layout = ObsSpace::Full.layout();
    let mut meta = PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
    meta.obs_clip = 5.0;
    let mut sizes = vec![layout.dim()];
    sizes.extend_from_slice(hidden);
    sizes.push(12);
    let bound = |fan_in: usize| {
        let s = 1.0 / (fan_in as f32).sqrt();
        (s, s)
    };
    crate::common::random_policy(rng, meta, &sizes, bound, 0.2..2.0)
}

fn reference(p: &PolicyFile, obs: &[f32]) -> Vec<f64> {
    let c = p.meta.obs_clip as f64;
    let mut h: Vec<f64> = obs
        .iter()
        .zip(&p.obs_mean)
        .zip(&p.obs_std)
        .map(|((o, m), s)| ((*o as f64 - *m as f64) / *s as f64).clamp(-c, c))
        .collect();
    for (k, (w, b)) in p.layers.iter().enumerate() {
        let n_in = h.len();
        let mut y: Vec<f64> = b
            .iter()
            .enumerate()
            .map(|(o, bo)| {
                *bo as f64
                    + (0..n_in)
                        .map(|i| w[o * n_in + i] as f64 * h[i])
                        .sum::<f64>()
            })
            .collect();
        if k + 1 < p.layers.len() {
            for v in &mut y {
                if *v <= 0.0 {
                    *v = v.exp() - 1.0;
                }
            }
        }
        h = y;
    }
    h
}

#[test]
fn matches_reference_forward() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for hidden in [vec![512, 256, 128], vec![7], vec![33, 17]] {
        let p = policy(&mut rng, &hidden);
        let mut mlp = Mlp::new(&p).unwrap();
        assert_eq!(mlp.obs_dim(), 80);
        for _ in 0..20 {
            // Some entries far outside the clip range.
            let obs: Vec<f32> = (0..80).map(|_| rng.random_range(-20.0..20.0)).collect();
            let mut out = [0.0f32; 12];
            mlp.act(&obs, &mut out);
            let r = reference(&p, &obs);
            for (a, b) in out.iter().zip(&r) {
                assert!((*a as f64 - b).abs() < 1e-4 * (1.0 + b.abs()), "{a} vs {b}");
            }
        }
    }
}

#[test]
fn batch_equals_single() {
    // The batched path (blocks of 4, AVX2 where the CPU has it) is bit-identical to `act`
    // row by row: for widths that are and are not multiples of its 16 lanes, and for
    // batch sizes with and without a remainder block.
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for (hidden, n) in [
        (&[64usize, 32][..], 9usize),
        (&[37, 21][..], 4),
        (&[512, 256, 128][..], 11),
    ] {
        let p = policy(&mut rng, hidden);
        let mut mlp = Mlp::new(&p).unwrap();
        let obs: Vec<f32> = (0..n * 80).map(|_| rng.random_range(-3.0..3.0)).collect();
        let mut out = vec![0.0f32; n * 12];
        mlp.act_batch(&obs, n, &mut out);
        for i in 0..n {
            let mut a = [0.0f32; 12];
            mlp.act(&obs[i * 80..(i + 1) * 80], &mut a);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&out[i * 12..(i + 1) * 12]),
                bits(&a),
                "{hidden:?} row {i}"
            );
        }
    }
}

#[test]
fn refuses_invalid_policy() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let mut p = policy(&mut rng, &[8]);
    p.obs_std[0] = 0.0;
    assert!(Mlp::new(&p).is_err());
}

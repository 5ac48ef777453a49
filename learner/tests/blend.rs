//! `learner blend`: the ends of the interpolation are the two files' functions, the
//! normalizer is folded in (blending with a re-normalized copy of B — the same function
//! spelled with another normalizer — gives the same blend as with B; a naive blend of the
//! stored weights and normalizers does not), the result survives a write and load, and
//! files that do not fit are refused.

use deploy::action::NUM_ACTIONS;
use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, Mlp, PolicyFile, PolicyMeta};
use learner::blend::{blend, BlendError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn meta() -> PolicyMeta {
    PolicyMeta::a1(ActionSpace::Cpg, ObsSpace::Full.layout().terms().to_vec())
}

/// A random network `d → hidden… → 12` with a random normalizer.
fn random_policy(meta: &PolicyMeta, hidden: &[usize], seed: u64) -> PolicyFile {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = meta.obs_layout().expect("layout").dim();
    let mut dims = vec![d];
    dims.extend_from_slice(hidden);
    dims.push(NUM_ACTIONS);
    let layers = dims
        .windows(2)
        .map(|io| {
            let bound = 1.0 / (io[0] as f32).sqrt();
            let w = (0..io[0] * io[1])
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            let b = (0..io[1])
                .map(|_| rng.random_range(-bound..bound))
                .collect();
            (w, b)
        })
        .collect();
    PolicyFile {
        meta: meta.clone(),
        layers,
        obs_mean: (0..d).map(|_| rng.random_range(-1.0..1.0)).collect(),
        obs_std: (0..d).map(|_| rng.random_range(0.2..3.0)).collect(),
    }
}

/// The same function under a different normalizer: first layer re-expressed.
fn renormalized(p: &PolicyFile, seed: u64) -> PolicyFile {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let d = p.obs_mean.len();
    let mean: Vec<f32> = (0..d).map(|_| rng.random_range(-2.0..2.0)).collect();
    let std: Vec<f32> = (0..d).map(|_| rng.random_range(0.1..5.0)).collect();
    let (w, b) = &p.layers[0];
    let (mut w2, mut b2) = (w.clone(), b.clone());
    for (row, br) in w2.chunks_mut(d).zip(b2.iter_mut()) {
        for j in 0..d {
            // W (o − m)/s = W' (o − m')/s' with W' = W s'/s, b' = b + W (m' − m)/s
            *br += row[j] * (mean[j] - p.obs_mean[j]) / p.obs_std[j];
            row[j] *= std[j] / p.obs_std[j];
        }
    }
    let mut q = p.clone();
    q.layers[0] = (w2, b2);
    q.obs_mean = mean;
    q.obs_std = std;
    q
}

fn outputs(p: &PolicyFile, obs: &[f32]) -> Vec<f32> {
    let mut mlp = Mlp::new(p).expect("mlp");
    let n = obs.len() / mlp.obs_dim();
    let mut out = vec![0.0; n * NUM_ACTIONS];
    mlp.act_batch(obs, n, &mut out);
    out
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn observations(d: usize, n: usize) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    (0..n * d).map(|_| rng.random_range(-3.0..3.0)).collect()
}

#[test]
fn ends_are_the_two_files_and_the_middle_is_neither() {
    let (a, b) = (
        random_policy(&meta(), &[32, 16], 1),
        random_policy(&meta(), &[32, 16], 2),
    );
    let obs = observations(a.obs_mean.len(), 64);
    let (ya, yb) = (outputs(&a, &obs), outputs(&b, &obs));
    assert!(max_diff(&ya, &yb) > 0.1, "the two test policies differ");
    let at0 = blend(&a, &b, 0.0).expect("blend");
    let at1 = blend(&a, &b, 1.0).expect("blend");
    assert!(max_diff(&outputs(&at0, &obs), &ya) < 1e-4);
    assert!(max_diff(&outputs(&at1, &obs), &yb) < 1e-4);
    let mid = outputs(&blend(&a, &b, 0.5).expect("blend"), &obs);
    assert!(max_diff(&mid, &ya) > 0.01 && max_diff(&mid, &yb) > 0.01);
    // written and read back, bit for bit
    let dir = std::env::temp_dir().join(format!("cpgrl-blend-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("mid.safetensors");
    let m = blend(&a, &b, 0.5).expect("blend");
    m.write_atomic(&path).expect("write");
    let back = PolicyFile::load(&path).expect("load");
    assert_eq!(outputs(&back, &obs), mid);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_normalizer_is_folded_in() {
    // how a file spells its function (its normalizer) does not change the blend
    let a = random_policy(&meta(), &[32, 16], 3);
    let b = random_policy(&meta(), &[32, 16], 4);
    let b2 = renormalized(&b, 5);
    let obs = observations(a.obs_mean.len(), 64);
    assert!(
        max_diff(&outputs(&b2, &obs), &outputs(&b, &obs)) < 1e-3,
        "the re-normalized copy"
    );
    let y = outputs(&blend(&a, &b, 0.3).expect("blend"), &obs);
    let y2 = outputs(&blend(&a, &b2, 0.3).expect("blend"), &obs);
    assert!(max_diff(&y, &y2) < 1e-3, "{}", max_diff(&y, &y2));
    // a blend of the stored weights and normalizers as they are depends on it
    let naive = |b: &PolicyFile| {
        let lerp = |x: &[f32], y: &[f32]| -> Vec<f32> {
            x.iter().zip(y).map(|(x, y)| 0.7 * x + 0.3 * y).collect()
        };
        let mut p = a.clone();
        for (l, (la, lb)) in p.layers.iter_mut().zip(a.layers.iter().zip(&b.layers)) {
            *l = (lerp(&la.0, &lb.0), lerp(&la.1, &lb.1));
        }
        p.obs_mean = lerp(&a.obs_mean, &b.obs_mean);
        p.obs_std = lerp(&a.obs_std, &b.obs_std);
        outputs(&p, &obs)
    };
    let gap = max_diff(&naive(&b), &naive(&b2));
    assert!(
        gap > 20.0 * max_diff(&y, &y2) && gap > 1e-2,
        "naive gap {gap}"
    );
}

#[test]
fn files_that_do_not_fit_are_refused() {
    let a = random_policy(&meta(), &[32, 16], 5);
    let wider = random_policy(&meta(), &[32, 24], 6);
    assert!(matches!(
        blend(&a, &wider, 0.5),
        Err(BlendError::Mismatch("layer shapes"))
    ));
    let mut jpd = random_policy(&meta(), &[32, 16], 7);
    jpd.meta = PolicyMeta::a1(ActionSpace::JointPd, meta().observation);
    assert!(matches!(
        blend(&a, &jpd, 0.5),
        Err(BlendError::Mismatch("action space"))
    ));
    let mut other_cpg = random_policy(&meta(), &[32, 16], 8);
    other_cpg.meta.cpg.d_step = 0.10;
    let err = blend(&a, &other_cpg, 0.5).unwrap_err();
    assert!(err.to_string().contains("CPG"), "{err}");
    for alpha in [-0.1, 1.5, f64::NAN] {
        assert!(matches!(blend(&a, &a, alpha), Err(BlendError::Alpha(_))));
    }
}

/// `average` (stochastic weight averaging of N snapshots): two files average to the
/// α = 0.5 blend bit for bit; three files whose normalizers differ average their
/// functions' weights; N copies of one function give that function; a mismatched file
/// or no file is refused.
#[test]
fn average_of_n_files() {
    use learner::blend::average;
    let (a, b, c) = (
        random_policy(&meta(), &[32, 16], 11),
        random_policy(&meta(), &[32, 16], 12),
        random_policy(&meta(), &[32, 16], 13),
    );
    let two = average(&[&a, &b]).expect("average");
    assert_eq!(
        two.to_bytes().unwrap(),
        blend(&a, &b, 0.5).expect("blend").to_bytes().unwrap()
    );
    // The last layer is linear in the weights: its mean is the files' mean.
    let three = average(&[&a, &b, &c]).expect("average");
    let k = three.layers.len() - 1;
    for (j, w) in three.layers[k].0.iter().enumerate() {
        let want = (a.layers[k].0[j] + b.layers[k].0[j] + c.layers[k].0[j]) / 3.0;
        assert!((w - want).abs() < 1e-6, "{j}: {w} vs {want}");
    }
    // One function under three normalizers: the average is that function.
    let obs = observations(a.obs_mean.len(), 32);
    let same = average(&[&a, &renormalized(&a, 3), &renormalized(&a, 4)]).expect("average");
    assert!(max_diff(&outputs(&same, &obs), &outputs(&a, &obs)) < 1e-3);
    assert!(max_diff(&outputs(&three, &obs), &outputs(&a, &obs)) > 0.01);
    let wider = random_policy(&meta(), &[32, 24], 14);
    assert!(matches!(
        average(&[&a, &b, &wider]),
        Err(BlendError::Mismatch("layer shapes"))
    ));
    assert!(average(&[]).is_err());
    assert_eq!(
        three.meta.policy_version,
        [&a, &b, &c]
            .iter()
            .map(|p| p.meta.policy_version)
            .max()
            .unwrap()
    );
}

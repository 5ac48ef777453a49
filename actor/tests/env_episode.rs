//! Environment behaviour: terminations, time-outs, command resampling, randomization
//! read back from the world, determinism, config validation.

use actor::config::{ActionSpaceKind, CommandConfig, EnvConfig};
use actor::env::{EnvBatch, StepBuffers};
use actor::robot::RobotModel;
use actor::sim::BasePose;
use actor::vec_env::VecEnv;
use deploy::action::CpgActionMap;
use deploy::cpg::CpgSetpoints;
use deploy::obs::ObsSpace;
use rand::{Rng, SeedableRng};
use std::sync::Arc;

fn model() -> Arc<RobotModel> {
    Arc::new(RobotModel::a1().unwrap())
}

fn stand_action(n: usize) -> Vec<f32> {
    let u = CpgActionMap::PAPER.unmap(&CpgSetpoints::STAND);
    (0..n).flat_map(|_| u).collect()
}

/// A robot that really stands: the Joint-PD action space at the nominal pose (with the
/// CPG and ω = 0, the legs frozen in swing stay lifted and the robot tips over).
fn standing_config() -> EnvConfig {
    EnvConfig {
        action_space: ActionSpaceKind::JointPd,
        ..EnvConfig::default()
    }
}

fn bufs(n: usize, d: usize) -> StepBuffers {
    StepBuffers::new(n, d)
}

macro_rules! step {
    ($b:expr, $a:expr, $bufs:expr, $eps:expr) => {{
        $b.step($a, $bufs.out(), $eps);
    }};
}

#[test]
fn standing_times_out_at_exactly_twenty_seconds() {
    let cfg = EnvConfig {
        episode_s: 20.0,
        ..standing_config()
    };
    let mut b = EnvBatch::new(Arc::new(cfg), model(), 2, 0, 1);
    let d = b.obs_dim();
    let mut bf = bufs(2, d);
    let a = vec![0.0f32; 24];
    let mut eps = Vec::new();
    for k in 1..=2000u64 {
        step!(b, &a, bf, &mut eps);
        let (r, te, tr) = (&bf.reward, &bf.terminated, &bf.truncated);
        assert_eq!(te, &vec![0, 0], "standing robot terminated at step {k}");
        if k < 2000 {
            assert_eq!(tr, &vec![0, 0], "early time-out at step {k}");
            assert!(r.iter().all(|v| v.is_finite()));
        } else {
            assert_eq!(tr, &vec![1, 1], "time-out must fire at step 2000 = 20 s");
        }
    }
    assert_eq!(eps.len(), 2);
    assert!(eps.iter().all(|e| e.len == 2000 && !e.terminated));
    // After the auto-reset the episode counter starts again.
    assert!(b.envs.iter().all(|e| e.step == 0));
}

#[test]
fn forced_fall_terminates() {
    let mut b = EnvBatch::new(Arc::new(EnvConfig::default()), model(), 1, 0, 2);
    // Upside down, just above the ground.
    let flipped = BasePose {
        pos: [0.0, 0.0, 0.2],
        quat: [0.0, 1.0, 0.0, 0.0],
    };
    b.sim
        .reset_robot(0, &flipped, &deploy::model::NOMINAL_JOINT_POS, &[0.0; 12]);
    let d = b.obs_dim();
    let mut bf = bufs(1, d);
    let a = stand_action(1);
    let mut eps = Vec::new();
    let mut fired = None;
    for k in 1..=100 {
        step!(b, &a, bf, &mut eps);
        if bf.terminated[0] == 1 {
            fired = Some(k);
            break;
        }
    }
    let k = fired.expect("a robot on its back must terminate");
    assert!(k < 50, "termination too late: step {k}");
    assert!(eps[0].terminated);
    assert_eq!(bf.truncated[0], 0, "a termination is not a time-out");
}

#[test]
fn commands_change_only_at_five_second_boundaries() {
    let cfg = EnvConfig {
        command: CommandConfig::OMNI,
        ..standing_config()
    };
    let mut b = EnvBatch::new(Arc::new(cfg), model(), 2, 0, 3);
    let d = b.obs_dim();
    let mut bf = bufs(2, d);
    let a = vec![0.0f32; 24];
    let mut eps = Vec::new();
    let mut prev: Vec<[f64; 3]> = b.envs.iter().map(|e| e.command).collect();
    let mut changes = 0;
    for k in 1..=1200u64 {
        step!(b, &a, bf, &mut eps);
        assert_eq!(
            bf.terminated,
            vec![0, 0],
            "standing robots must not terminate (step {k})"
        );
        for (i, e) in b.envs.iter().enumerate() {
            if e.command != prev[i] {
                assert_eq!(
                    k % 500,
                    0,
                    "command changed at step {k}, not on a 5 s boundary"
                );
                changes += 1;
                for (v, lo_hi) in e.command.iter().zip([[-1.0, 1.0]; 3]) {
                    assert!((lo_hi[0]..=lo_hi[1]).contains(v));
                }
            }
            prev[i] = e.command;
        }
    }
    assert_eq!(changes, 4, "two resamples per env in 12 s");
}

#[test]
fn randomization_is_applied_within_range() {
    let mut cfg = EnvConfig::default();
    cfg.randomization.enabled = true;
    let m = model();
    let root = m.root;
    // rapier applies mass changes at the next step: step once before reading back.
    let nominal: Vec<f64> = {
        let mut b = EnvBatch::new(Arc::new(EnvConfig::default()), m.clone(), 1, 0, 0);
        let mut bf = bufs(1, b.obs_dim());
        step!(b, &stand_action(1), bf, &mut Vec::new());
        b.sim.body_masses(0)
    };
    let mut b = EnvBatch::new(Arc::new(cfg), m, 16, 0, 4);
    let mut bf = bufs(16, b.obs_dim());
    step!(b, &stand_action(16), bf, &mut Vec::new());
    let mut frictions = Vec::new();
    for i in 0..16 {
        let p = b.envs[i].params;
        let mu = b.sim.foot_friction(i);
        assert!(
            mu.iter().all(|v| (v - p.friction).abs() < 1e-6),
            "friction read back"
        );
        assert!((0.3..=1.0).contains(&p.friction));
        frictions.push(p.friction);
        assert!((0.8..=1.2).contains(&p.limb_mass_scale));
        assert!((0.0..=5.0).contains(&p.added_base_mass));
        let masses = b.sim.body_masses(i);
        // The root body is the trunk: nominal + added; the limbs scale.
        assert!(
            (masses[root] - nominal[root] - p.added_base_mass).abs() < 1e-3,
            "trunk {} vs {} + {}",
            masses[root],
            nominal[root],
            p.added_base_mass
        );
        for (k, (m, m0)) in masses.iter().zip(&nominal).enumerate() {
            if k != root && *m0 > 0.0 {
                assert!(
                    (m / m0 - p.limb_mass_scale).abs() < 1e-3,
                    "body {k}: {m} vs {m0}"
                );
            }
        }
        let f = p.foot;
        assert!(
            (0.22..=0.32).contains(&f.h)
                && (0.07..=0.12).contains(&f.g_c)
                && (0.0..=0.02).contains(&f.g_p)
        );
        assert!(f.h - f.g_c >= 0.07 - 1e-9);
    }
    frictions.sort_by(f64::total_cmp);
    assert!(
        frictions[15] - frictions[0] > 0.1,
        "friction must actually vary"
    );
}

fn rollout(seed: u64, threads: usize) -> Vec<f32> {
    let cfg = EnvConfig {
        obs: ObsSpace::Full,
        ..EnvConfig::default()
    };
    let mut v = VecEnv::new(cfg, model(), 4, threads, seed).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
    let mut trace = Vec::new();
    for _ in 0..60 {
        let a: Vec<f32> = (0..48).map(|_| rng.random_range(-1.0..1.0)).collect();
        v.step(&a);
        trace.extend_from_slice(&v.buf.obs);
        trace.extend_from_slice(&v.buf.reward);
    }
    trace
}

#[test]
fn same_seed_is_bit_identical_and_seeds_differ() {
    let a = rollout(11, 2);
    let b = rollout(11, 2);
    assert!(
        a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
        "same seed must be bit-identical"
    );
    let c = rollout(12, 2);
    assert!(
        a.iter().zip(&c).any(|(x, y)| x.to_bits() != y.to_bits()),
        "different seeds must differ"
    );
}

#[test]
fn joint_pd_env_steps() {
    let cfg = EnvConfig {
        action_space: ActionSpaceKind::JointPd,
        ..EnvConfig::default()
    };
    let mut v = VecEnv::new(cfg, model(), 2, 1, 5).unwrap();
    assert_eq!(v.obs_dim(), 80 - 28, "full minus the 7 CPG terms");
    for _ in 0..50 {
        v.step(&[0.0; 24]);
    }
    assert_eq!(v.buf.terminated, vec![0, 0], "nominal pose holds");
    assert!(v.buf.obs.iter().all(|x| x.is_finite()));
}

/// The error text of a config that must be refused.
fn refusal(toml: &str) -> String {
    EnvConfig::from_toml_str(toml).unwrap_err().to_string()
}

#[test]
fn config_refuses_unknown_keys_and_bad_ranges() {
    assert!(EnvConfig::from_toml_str("episode_s = 20.0\n").is_ok());
    let e = refusal("episod_s = 20.0\n");
    assert!(e.contains("episod_s"), "{e}");
    let e = refusal("[cpg]\nh = [0.3, 0.2]\n");
    assert!(e.contains("cpg.h"), "{e}");
    let e = refusal("[sim]\ndt = -1.0\n");
    assert!(e.contains("sim.dt"), "{e}");
    let e = refusal("[sim]\nbogus = 1\n");
    assert!(e.contains("bogus"), "{e}");
    let e = refusal("[reward]\nkind = \"paper\"\nwork = 0.002\nfoo = 1\n");
    assert!(e.contains("foo"), "{e}");
    let c = EnvConfig::from_toml_str("[reward]\nkind = \"special\"\n").unwrap();
    assert!(matches!(c.reward, actor::reward::RewardConfig::Special(_)));
}

/// Each environment's φ per leg at reset, read back from its observation.
fn reset_phis(cfg: EnvConfig, n: usize, seed: u64) -> Vec<[f64; 4]> {
    let b = EnvBatch::new(Arc::new(cfg), model(), n, 0, seed);
    let layout = b.layout().clone();
    let mut start = 0;
    let mut spec = None;
    for t in layout.terms() {
        if t.name == deploy::obs::ObsTerm::CpgPhi {
            spec = Some(t.clone());
            break;
        }
        start += t.dim;
    }
    let spec = spec.expect("obs_full has the CPG φ");
    let mut obs = vec![0.0f32; b.obs_dim()];
    (0..n)
        .map(|i| {
            b.observe(i, &mut obs);
            std::array::from_fn(|leg| {
                obs[start + leg] as f64 / spec.scale.get(leg) as f64 + spec.offset.get(leg) as f64
            })
        })
        .collect()
}

/// `cpg.init_phi_common` turns all four legs by one offset drawn per episode (the robot
/// starts stepping in a random direction); each leg keeps its own `init_phi` spread.
#[test]
fn init_phi_common_turns_the_legs_together() {
    use std::f64::consts::PI;
    let mut cfg = EnvConfig::default();
    cfg.cpg.init_phi = [-0.1, 0.1];
    let plain = reset_phis(cfg.clone(), 24, 3);
    assert!(
        plain.iter().flatten().all(|p| p.abs() <= 0.1 + 1e-6),
        "without a common offset every φ is within init_phi: {plain:?}"
    );
    cfg.cpg.init_phi_common = [-PI, PI];
    let turned = reset_phis(cfg, 24, 3);
    let wrap = |x: f64| (x + PI).rem_euclid(2.0 * PI) - PI;
    for p in &turned {
        for leg in 1..4 {
            let d = wrap(p[leg] - p[0]).abs();
            assert!(
                d <= 0.2 + 1e-6,
                "legs of one robot differ by {d} rad: {p:?}"
            );
        }
    }
    let leg0: Vec<f64> = turned.iter().map(|p| p[0]).collect();
    assert!(
        leg0.iter().any(|p| *p > 1.5) && leg0.iter().any(|p| *p < -1.5),
        "the common offset spans the circle: {leg0:?}"
    );
}

#[test]
fn init_phi_common_is_validated() {
    let mut cfg = EnvConfig::default();
    cfg.cpg.init_phi_common = [-4.0, 0.0];
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("cpg.init_phi_common"), "{e}");
}

/// `command.curriculum` draws from its own ranges at version 0, from ranges moved
/// linearly toward the full ones in between, and from the full ranges from
/// `iterations` on.
#[test]
fn command_curriculum_widens_with_the_policy_version() {
    use actor::config::CommandCurriculum;
    let cfg = EnvConfig {
        command: CommandConfig {
            curriculum: Some(CommandCurriculum {
                vx: [0.2, 1.0],
                vy: [0.0, 0.0],
                yaw_rate: [0.0, 0.0],
                iterations: 100,
            }),
            ..CommandConfig::OMNI
        },
        ..EnvConfig::default()
    };
    cfg.validate().unwrap();
    // Closed form: halfway, each bound is the mean of its start and full value.
    let half = cfg.command.ranges_at(50);
    let want = [[-0.4, 1.0], [-0.5, 0.5], [-0.5, 0.5]];
    for (h, w) in half.iter().flatten().zip(want.iter().flatten()) {
        assert!((h - w).abs() < 1e-12, "{half:?}");
    }
    assert_eq!(cfg.command.ranges_at(100), cfg.command.ranges_at(10_000));
    assert_eq!(cfg.command.ranges_at(100)[1], [-1.0, 1.0]);

    let n = 64;
    let mut b = EnvBatch::new(Arc::new(cfg), model(), n, 0, 5);
    let commands = |b: &mut EnvBatch| -> Vec<[f64; 3]> {
        (0..n)
            .map(|i| {
                b.reset_env(i);
                b.envs[i].command
            })
            .collect()
    };
    for c in commands(&mut b) {
        assert!(
            (0.2..=1.0).contains(&c[0]) && c[1] == 0.0 && c[2] == 0.0,
            "{c:?}"
        );
    }
    b.set_policy_version(50);
    let mid = commands(&mut b);
    for c in &mid {
        assert!((-0.4..=1.0).contains(&c[0]), "{c:?}");
        assert!(c[1].abs() <= 0.5 && c[2].abs() <= 0.5, "{c:?}");
    }
    assert!(mid.iter().any(|c| c[0] < 0.2) && mid.iter().any(|c| c[1].abs() > 0.25));
    b.set_policy_version(300);
    let full = commands(&mut b);
    assert!(full.iter().any(|c| c[1] > 0.6) && full.iter().any(|c| c[2] < -0.6));
}

/// `command.zero_prob`: each component is exactly 0 with its probability, independently
/// of the others, and otherwise drawn from its range; a probability of 0 draws no extra
/// random number (the same commands as a config without the key); values outside
/// [0, 1] are refused.
#[test]
fn command_zero_prob_zeroes_components_independently() {
    use actor::env::draw_command;
    use rand_chacha::ChaCha8Rng;
    let cfg = CommandConfig {
        zero_prob: [0.5, 0.25, 0.0],
        ..CommandConfig::OMNI
    };
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = 20_000;
    let draws: Vec<[f64; 3]> = (0..n).map(|_| draw_command(&cfg, 0, &mut rng)).collect();
    let frac =
        |f: &dyn Fn(&[f64; 3]) -> bool| draws.iter().filter(|c| f(c)).count() as f64 / n as f64;
    // binomial σ at n = 20 000 is ≤ 0.0036: 0.02 is > 5σ
    assert!((frac(&|c| c[0] == 0.0) - 0.5).abs() < 0.02);
    assert!((frac(&|c| c[1] == 0.0) - 0.25).abs() < 0.02);
    assert_eq!(frac(&|c| c[2] == 0.0), 0.0);
    // independent: both zero with 0.5 · 0.25
    assert!((frac(&|c| c[0] == 0.0 && c[1] == 0.0) - 0.125).abs() < 0.02);
    // the non-zero draws still cover their range
    assert!(draws.iter().all(|c| c.iter().all(|v| v.abs() <= 1.0)));
    assert!(frac(&|c| c[0] > 0.5) > 0.1 && frac(&|c| c[0] < -0.5) > 0.1);

    // zero_prob 0 replays the plain uniform draws
    let mut a = ChaCha8Rng::seed_from_u64(3);
    let mut b = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..100 {
        let c = draw_command(&CommandConfig::OMNI, 0, &mut a);
        let want: [f64; 3] = std::array::from_fn(|_| b.random_range(-1.0..=1.0));
        assert_eq!(c, want);
    }

    for bad in ["1.5", "-0.1", "nan"] {
        let mut e = EnvConfig {
            command: CommandConfig::OMNI,
            ..EnvConfig::default()
        };
        e.command.zero_prob[1] = bad.parse().unwrap();
        let err = e.validate().unwrap_err().to_string();
        assert!(err.contains("command.zero_prob"), "{bad}: {err}");
    }
}

#[test]
fn command_curriculum_is_validated() {
    let parsed: Result<EnvConfig, _> = toml::from_str(
        "[command]\nvx = [-1.0, 1.0]\n[command.curriculum]\nvx = [0.2, 1.0]\nvy = [0.0, 0.0]\n\
         yaw_rate = [0.0, 0.0]\niterations = 10\nspeed = 2\n",
    );
    let e = parsed.unwrap_err().to_string();
    assert!(e.contains("speed"), "{e}");
    let mut cfg: EnvConfig = toml::from_str(
        "[command]\nvx = [-1.0, 1.0]\n[command.curriculum]\nvx = [0.2, 1.0]\nvy = [0.0, 0.0]\n\
         yaw_rate = [0.0, 0.0]\niterations = 0\n",
    )
    .unwrap();
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("command.curriculum.iterations"), "{e}");
    cfg.command.curriculum.as_mut().unwrap().iterations = 10;
    cfg.command.curriculum.as_mut().unwrap().vy = [0.5, -0.5];
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("command.curriculum.vy"), "{e}");
}

/// The ψ drift's discretization keeps its stationary law: decay²σ² + innovation² = σ²,
/// with decay e^(−Δt/τ) (closed form).
#[test]
fn psi_drift_coefficients_keep_the_stationary_variance() {
    let d = actor::config::PsiDrift {
        sigma_hz: 0.2,
        tau_s: 0.5,
    };
    let (decay, innovation) = d.coefficients(0.01);
    assert!((decay - (-0.02f64).exp()).abs() < 1e-15);
    let var = decay * decay * 0.04 + innovation * innovation;
    assert!((var - 0.04).abs() < 1e-15, "{var}");
}

/// `cpg.psi_drift` adds one disturbance per robot to all four legs' ψ: each leg's φ̇ is
/// 2π·(ψ of the action + the drift), the drift is spread as N(0, σ²) over robots, follows
/// the same seed bit for bit, and without the option nothing changes.
#[test]
fn psi_drift_turns_every_leg_of_a_robot_by_the_same_rate() {
    use std::f64::consts::TAU;
    let n = 96;
    let mut cfg = EnvConfig::default();
    cfg.cpg.psi_drift = Some(actor::config::PsiDrift {
        sigma_hz: 0.2,
        tau_s: 1.0,
    });
    let run = |cfg: EnvConfig| {
        let mut b = EnvBatch::new(Arc::new(cfg), model(), n, 0, 5);
        let mut bf = bufs(n, b.obs_dim());
        let a = vec![0.0f32; 12 * n];
        let mut eps = Vec::new();
        let mut rows = Vec::new();
        for _ in 0..3 {
            let used: Vec<f64> = b.envs.iter().map(|e| e.psi_drift).collect();
            step!(b, &a, bf, &mut eps);
            assert!(eps.is_empty(), "no episode ends in 30 ms");
            for (e, d) in b.envs.iter().zip(&used) {
                let psi0 = CpgActionMap::PAPER.map(&[0.0; 12]).0.psi_hz;
                let phi_dot = e.ctrl.cpg_state().phi_dot;
                for leg in 0..4 {
                    let want = TAU * (psi0[leg] + d);
                    assert!(
                        (phi_dot[leg] - want).abs() < 1e-12,
                        "leg {leg}: φ̇ {} vs 2π(ψ + drift) {want}",
                        phi_dot[leg]
                    );
                }
            }
            rows.push(used);
        }
        rows
    };
    let a = run(cfg.clone());
    assert_eq!(a, run(cfg.clone()), "same seed, same drift");
    let first = &a[0];
    let sd = (first.iter().map(|d| d * d).sum::<f64>() / n as f64).sqrt();
    assert!((0.15..0.25).contains(&sd), "drift spread {sd} Hz for σ 0.2");
    // Successive steps are nearly the same (τ = 1 s ≫ 10 ms), not redrawn.
    let change = a[0]
        .iter()
        .zip(&a[1])
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(change < 0.1, "largest step-to-step change {change} Hz");
    cfg.cpg.psi_drift = None;
    assert!(run(cfg).iter().flatten().all(|d| *d == 0.0));
}

#[test]
fn psi_drift_is_validated() {
    for (toml, key) in [
        (
            "[cpg.psi_drift]\nsigma_hz = -0.1\ntau_s = 1.0\n",
            "cpg.psi_drift.sigma_hz",
        ),
        (
            "[cpg.psi_drift]\nsigma_hz = 0.1\ntau_s = 0.0\n",
            "cpg.psi_drift.tau_s",
        ),
        ("[cpg.psi_drift]\nsigma_hz = 0.1\n", "tau_s"),
        (
            "[cpg.psi_drift]\nsigma_hz = 0.1\ntau_s = 1.0\nper_leg = true\n",
            "per_leg",
        ),
    ] {
        let e = EnvConfig::from_toml_str(toml).unwrap_err().to_string();
        assert!(e.contains(key), "{toml}: {e}");
    }
    let ok = EnvConfig::from_toml_str("[cpg.psi_drift]\nsigma_hz = 0.1\ntau_s = 1.0\n").unwrap();
    assert_eq!(ok.cpg.psi_drift.unwrap().tau_s, 1.0);
}

/// `obs_extra` appends terms to the preset: the batch's observation grows by their dims
/// and holds their values (sin φ, cos φ of each leg's CPG φ, against the preset's own
/// raw φ); a term already present, a repeat, or an oscillator term for the Joint-PD
/// baseline is refused, and an unknown name does not parse.
#[test]
fn obs_extra_appends_phi_sin_cos() {
    use deploy::obs::ObsTerm;
    let cfg = EnvConfig::from_toml_str(
        "obs_extra = [\"cpg_phi_sin\", \"cpg_phi_cos\"]\n[cpg]\ninit_phi = [-3.0, 3.0]\n",
    )
    .unwrap();
    assert_eq!(cfg.obs_extra, vec![ObsTerm::CpgPhiSin, ObsTerm::CpgPhiCos]);
    let plain = ObsSpace::Full.layout().dim();
    let n = 8;
    let b = EnvBatch::new(Arc::new(cfg.clone()), model(), n, 0, 4);
    assert_eq!(b.obs_dim(), plain + 8);
    assert_eq!(b.layout(), &actor::env::policy_layout(&cfg));
    let phis = reset_phis(cfg, n, 4);
    let mut obs = vec![0.0f32; b.obs_dim()];
    for (i, phi) in phis.iter().enumerate() {
        b.observe(i, &mut obs);
        for leg in 0..4 {
            assert!((obs[plain + leg] as f64 - phi[leg].sin()).abs() < 1e-5);
            assert!((obs[plain + 4 + leg] as f64 - phi[leg].cos()).abs() < 1e-5);
        }
    }
    assert!(phis.iter().flatten().any(|p| p.abs() > 2.0), "{phis:?}");

    for (toml, want) in [
        ("obs_extra = [\"cpg_phi\"]\n", "already in the observation"),
        (
            "obs_extra = [\"cpg_phi_sin\", \"cpg_phi_sin\"]\n",
            "already in the observation",
        ),
        (
            "action_space = \"joint_pd\"\nobs_extra = [\"cpg_phi_cos\"]\n",
            "no oscillators",
        ),
        ("obs_extra = [\"cpg_phase\"]\n", "cpg_phase"),
    ] {
        let e = EnvConfig::from_toml_str(toml).unwrap_err().to_string();
        assert!(e.contains(want), "{toml}: {e}");
    }
}

#[test]
fn reward_sigma_is_validated() {
    // σ = 0 or NaN would make every tracking reward exp(−x²/σ) NaN (or 0): refused
    for toml in [
        "[reward]\nkind = \"paper\"\nsigma = 0.0\n",
        "[reward]\nkind = \"paper\"\nsigma = nan\n",
        "[reward]\nkind = \"special\"\nsigma = -0.25\n",
    ] {
        let e = EnvConfig::from_toml_str(toml).unwrap_err().to_string();
        assert!(e.contains("reward.sigma"), "{toml}: {e}");
    }
    let ok = EnvConfig::from_toml_str("[reward]\nkind = \"paper\"\nsigma = 0.1\n");
    assert!(ok.is_ok(), "{ok:?}");
}

/// `obs_extra = ["cpg_h_gc"]` gives the policy each robot's sampled h and g_c (scaled
/// (h − 0.27)·10, (g_c − 0.095)·20), and follows a change while walking.
#[test]
fn obs_extra_cpg_h_gc_is_each_robots_setpoint() {
    use deploy::obs::ObsTerm;
    let cfg = EnvConfig::from_toml_str("obs_extra = [\"cpg_h_gc\"]\n").unwrap();
    assert_eq!(cfg.obs_extra, vec![ObsTerm::CpgHGc]);
    let plain = ObsSpace::Full.layout().dim();
    let n = 6;
    let mut b = EnvBatch::new(Arc::new(cfg.clone()), model(), n, 0, 9);
    assert_eq!(b.obs_dim(), plain + 2);
    let mut obs = vec![0.0f32; b.obs_dim()];
    let mut seen = Vec::new();
    for i in 0..n {
        b.observe(i, &mut obs);
        let f = b.envs[i].ctrl.config.foot;
        assert!(f.h >= cfg.cpg.h[0] && f.h <= cfg.cpg.h[1], "h {}", f.h);
        assert!((obs[plain] as f64 - (f.h - 0.27) * 10.0).abs() < 1e-5);
        assert!((obs[plain + 1] as f64 - (f.g_c - 0.095) * 20.0).abs() < 1e-5);
        seen.push(f.h);
    }
    assert!(
        seen.iter().any(|h| (h - seen[0]).abs() > 1e-3),
        "sampled per robot"
    );
    b.envs[0].ctrl.set_height(0.19);
    b.envs[0].ctrl.set_clearance(0.12);
    b.observe(0, &mut obs);
    assert!((obs[plain] as f64 - (0.19 - 0.27) * 10.0).abs() < 1e-5);
    assert!((obs[plain + 1] as f64 - (0.12 - 0.095) * 20.0).abs() < 1e-5);
}

/// `track_filter_s`: the tracking terms score a first-order low-pass of (vx, vy, ωz):
/// its step response after n policy steps is 1 − (1 − α)ⁿ with α = 1 − e^(−Δt/τ); off,
/// it passes the velocity through exactly; bad time constants are refused.
#[test]
fn track_filter_is_a_first_order_low_pass() {
    use actor::env::track_filter;
    let x = [0.5, -0.2, 0.3];
    assert_eq!(track_filter([0.1, 0.2, 0.3], x, 1.0), x);
    let (dt, tau) = (0.01f64, 0.5f64);
    let alpha = 1.0 - (-dt / tau).exp();
    let mut y = [0.0; 3];
    for n in 1..=100 {
        y = track_filter(y, x, alpha);
        let want = 1.0 - (1.0 - alpha).powi(n);
        for k in 0..3 {
            assert!((y[k] - x[k] * want).abs() < 1e-12, "step {n}: {y:?}");
        }
    }
    // After τ (50 steps of 10 ms) the response is 1 − 1/e of the step.
    let mut y = [0.0; 3];
    for _ in 0..50 {
        y = track_filter(y, [1.0; 3], alpha);
    }
    assert!((y[0] - (1.0 - (-1.0f64).exp())).abs() < 1e-12);
    for toml in [
        "track_filter_s = -0.1\n",
        "track_filter_s = nan\n",
        "track_filter_s = 11.0\n",
    ] {
        let e = EnvConfig::from_toml_str(toml).unwrap_err().to_string();
        assert!(e.contains("track_filter_s"), "{toml}: {e}");
    }
    assert!(EnvConfig::from_toml_str("track_filter_s = 0.5\n").is_ok());
}

/// `cpg.nominal_prob`: that share of episodes runs at the nominal (h, g_c), the rest
/// draw both from their ranges; nominal settings outside the ranges are refused.
#[test]
fn nominal_prob_puts_a_share_of_episodes_at_the_nominal_setting() {
    let cfg = EnvConfig::from_toml_str("[cpg]\nnominal_prob = 0.5\n").unwrap();
    assert_eq!(cfg.cpg.nominal_h_g_c, [0.30, 0.07]);
    let n = 16;
    let mut b = EnvBatch::new(Arc::new(cfg.clone()), model(), n, 0, 3);
    let (mut nominal, mut drawn) = (0, Vec::new());
    for round in 0..8 {
        for i in 0..n {
            if round > 0 {
                b.reset_env(i);
            }
            let f = b.envs[i].ctrl.config.foot;
            if f.h == 0.30 && f.g_c == 0.07 {
                nominal += 1;
            } else {
                assert!(f.h >= cfg.cpg.h[0] && f.h <= cfg.cpg.h[1], "h {}", f.h);
                assert!(
                    f.g_c >= cfg.cpg.g_c[0] && f.g_c <= cfg.cpg.g_c[1],
                    "g_c {}",
                    f.g_c
                );
                drawn.push(f.h);
            }
        }
    }
    // 128 episodes at p = 0.5: 64 ± 5.7 nominal; [40, 88] is beyond 4 standard deviations.
    assert!((40..=88).contains(&nominal), "{nominal} of 128 nominal");
    assert!(drawn.iter().any(|h| (h - drawn[0]).abs() > 1e-3));
    for toml in [
        "[cpg]\nnominal_prob = 1.5\n",
        "[cpg]\nnominal_prob = 0.5\nnominal_h_g_c = [0.35, 0.07]\n",
        "[cpg]\nnominal_prob = 0.5\nnominal_h_g_c = [0.30, 0.05]\n",
    ] {
        let e = EnvConfig::from_toml_str(toml).unwrap_err().to_string();
        assert!(e.contains("cpg.nominal"), "{toml}: {e}");
    }
}

/// `command.feedback`: the policy's observation carries command + trim, the trim is the
/// clamped integral of k·(command − measured)·dt over the robot's own states, and the
/// physics and the reward (scored against the drawn command) are untouched — with the
/// same actions the batch with the loop steps bit for bit like the one without.
#[test]
fn command_feedback_trims_only_the_observed_command() {
    let open = EnvConfig {
        command: CommandConfig {
            vx: [0.3, 0.3],
            yaw_rate: [0.4, 0.4],
            ..CommandConfig::FORWARD
        },
        ..EnvConfig::default()
    };
    let fb = deploy::feedback::FeedbackConfig {
        k_i: [1.0, 0.5, 2.0],
        b_max: [0.3, 0.3, 0.05],
        reset_on_change: 0.05,
        c_max: [1.0; 3],
    };
    let mut closed = open.clone();
    closed.command.feedback = Some(fb);
    let n = 2;
    let mut a = EnvBatch::new(Arc::new(open), model(), n, 0, 9);
    let mut b = EnvBatch::new(Arc::new(closed), model(), n, 0, 9);
    let d = a.obs_dim();
    let (mut ba, mut bb) = (bufs(n, d), bufs(n, d));
    // The open-loop trot (the zero network's setpoints): it walks at ≈ 0.5 m/s, so the
    // vx trim winds down to its limit.
    let u = CpgActionMap::PAPER.unmap(&CpgSetpoints {
        mu: [1.5; 4],
        omega_hz: [2.25; 4],
        psi_hz: [0.0; 4],
    });
    let act: Vec<f32> = (0..n).flat_map(|_| u).collect();
    let (mut ea, mut eb) = (Vec::new(), Vec::new());
    let pdt = EnvConfig::default().policy_dt();
    let mut expect = vec![[0.0f64; 3]; n];
    // The command is the first term of obs_full, scaled by (2, 2, 0.25).
    let scale = [2.0f64, 2.0, 0.25];
    for _ in 0..300 {
        step!(a, &act, ba, &mut ea);
        step!(b, &act, bb, &mut eb);
        assert_eq!(ba.reward, bb.reward);
        assert_eq!(ba.terminated, bb.terminated);
        for i in 0..n {
            let e = &b.envs[i];
            let v = e.state.base_lin_vel;
            let m = [v[0], v[1], e.state.base_ang_vel[2]];
            for k in 0..3 {
                expect[i][k] = (expect[i][k] + fb.k_i[k] * (e.command[k] - m[k]) * pdt)
                    .clamp(-fb.b_max[k], fb.b_max[k]);
            }
            let trim = e.feedback.as_ref().unwrap().trim();
            for k in 0..3 {
                assert!(
                    (trim[k] - expect[i][k]).abs() < 1e-12,
                    "{trim:?} {:?}",
                    expect[i]
                );
                let (oa, ob) = (ba.obs[i * d + k] as f64, bb.obs[i * d + k] as f64);
                assert!(
                    (ob - oa - scale[k] * trim[k]).abs() < 1e-5,
                    "obs {oa} {ob} trim {trim:?}"
                );
            }
            // Every other observation entry is the same.
            assert_eq!(
                ba.obs[i * d + 3..(i + 1) * d],
                bb.obs[i * d + 3..(i + 1) * d]
            );
        }
    }
    let trim = b.envs[0].feedback.as_ref().unwrap().trim();
    assert_eq!(
        trim[0], -0.3,
        "walking faster than 0.3 m/s trims vx down: {trim:?}"
    );
    assert!(trim[2].abs() <= 0.05, "the yaw trim's limit: {trim:?}");
}

#[test]
fn command_feedback_config_is_validated() {
    let e = refusal("[command.feedback]\nk_i = [1.0, 1.0, -1.0]\n");
    assert!(e.contains("command.feedback"), "{e}");
    let e = refusal("[command.feedback]\ngain = 1.0\n");
    assert!(e.contains("gain"), "{e}");
    let c = EnvConfig::from_toml_str("[command.feedback]\nk_i = [0.0, 0.0, 1.0]\n").unwrap();
    assert_eq!(c.command.feedback.unwrap().b_max, [0.3; 3]);
}

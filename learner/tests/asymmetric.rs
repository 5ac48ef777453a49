//! Asymmetric actor-critic (`[env] critic_obs`): the environment's rows carry the
//! critic-only terms after the policy's, the actor reads only the policy's part (in the
//! learner and in the exported file), the critic reads the whole row, checkpoints keep
//! the split, and a resume into a different split is refused.

use actor::config::EnvConfig;
use actor::vec_env::VecEnv;
use deploy::obs::ObsSpace;
use deploy::policy::Mlp;
use learner::runner::{Runner, TrainConfig};

fn tiny(dir: &std::path::Path, critic: bool) -> TrainConfig {
    let critic_obs = if critic { "critic_obs = \"full\"" } else { "" };
    crate::common::tiny_config(
        dir,
        "asym",
        2,
        1,
        &format!(
            r#"
[env]
obs = "minimal"
{critic_obs}
[env.command]
vx = [0.5, 0.5]
[ppo]
obs_normalization = true
"#
        ),
    )
}

#[test]
fn rows_are_the_policy_observation_then_the_critic_only_terms() {
    let base = EnvConfig {
        obs: ObsSpace::Minimal,
        ..EnvConfig::default()
    };
    let asym = EnvConfig {
        critic_obs: Some(ObsSpace::Full),
        ..base.clone()
    };
    let mut a = VecEnv::from_config(base, 3, 1, 7).unwrap();
    let mut b = VecEnv::from_config(asym, 3, 1, 7).unwrap();
    let p = ObsSpace::Minimal.layout().dim();
    assert_eq!(a.obs_dim(), p);
    assert_eq!(b.policy_obs_dim(), p);
    // Minimal ⊂ full: the row holds every full term once.
    assert_eq!(b.obs_dim(), ObsSpace::Full.layout().dim());
    let actions = vec![0.1f32; 3 * 12];
    for _ in 0..20 {
        a.step(&actions);
        b.step(&actions);
        for (ra, rb) in a.buf.obs.chunks(p).zip(b.buf.obs.chunks(b.obs_dim())) {
            assert_eq!(ra, &rb[..p], "the policy's part is the plain observation");
        }
        assert_eq!(
            a.buf.reward, b.buf.reward,
            "dynamics do not depend on the critic"
        );
    }
    // The tail is the critic's extra state, not padding: the base velocity and gravity
    // are in it and move.
    assert!(b
        .buf
        .obs
        .chunks(b.obs_dim())
        .any(|r| r[p..].iter().any(|v| *v != 0.0)));
}

#[test]
fn critic_obs_that_adds_nothing_is_refused() {
    let e = EnvConfig::from_toml_str("obs = \"full\"\ncritic_obs = \"medium\"\n").unwrap_err();
    assert!(e.to_string().contains("critic_obs"), "{e}");
    assert!(EnvConfig::from_toml_str("obs = \"minimal\"\ncritic_obs = \"medium\"\n").is_ok());
}

#[test]
fn the_actor_reads_its_part_the_critic_the_row_and_a_resume_keeps_the_split() {
    let dir = std::env::temp_dir().join(format!("cpgrl-asym-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut r = Runner::new(tiny(&dir, true), false).unwrap();
    let (d, p) = (r.venv.obs_dim(), r.venv.policy_obs_dim());
    assert!(p < d);
    let first_in = |l: &learner::model::Linear| l.weight.as_tensor().dims2().unwrap().1;
    assert_eq!(first_in(&r.ppo.model.actor.layers[0]), p);
    assert_eq!(first_in(&r.ppo.model.critic.layers[0]), d);
    r.train(false).unwrap();

    // The exported file is a minimal-observation policy and computes the learner's mean.
    let file = deploy::policy::PolicyFile::load(dir.join("policy.safetensors")).unwrap();
    assert_eq!(file.obs_mean.len(), p);
    assert_eq!(file.meta.obs_layout().unwrap(), ObsSpace::Minimal.layout());
    let rows = r.venv.buf.obs.clone();
    let means = r.ppo.action_means(&rows).unwrap();
    let mut mlp = Mlp::new(&file).unwrap();
    let mut a = [0.0f32; 12];
    for (row, m) in rows.chunks(d).zip(means.chunks(12)) {
        mlp.act(&row[..p], &mut a);
        for (x, y) in a.iter().zip(m) {
            assert!((x - y).abs() < 1e-4, "file {x} vs learner {y}");
        }
    }
    // Changing only the critic-only part moves the value and not the action.
    let mut moved = rows[..d].to_vec();
    for v in &mut moved[p..] {
        *v += 1.0;
    }
    let both = [rows[..d].to_vec(), moved].concat();
    let v = r.ppo.values(&both).unwrap();
    assert!(
        (v[0] - v[1]).abs() > 1e-6,
        "the critic ignores its extra inputs: {v:?}"
    );
    let m = r.ppo.action_means(&both).unwrap();
    assert_eq!(m[..12], m[12..], "the actor reads the critic-only part");

    // `eval --config <this run's config>`: the evaluation drops the critic-only terms.
    let spec = learner::eval::EvalSpec {
        seeds: 1,
        duration_s: 1.0,
        measure_from_s: 0.5,
        ..Default::default()
    };
    let (res, _) = learner::eval::evaluate(&file, &tiny(&dir, true).env, &spec).unwrap();
    assert!(res.vx.is_finite());

    // A warm start of an asymmetric run from the file computes the file's policy.
    let dir2 = dir.join("warm");
    let mut cfg = tiny(&dir2, true);
    cfg.init_policy = Some(dir.join("policy.safetensors"));
    let w = Runner::new(cfg, false).unwrap();
    // Inputs the short run saw constant (a foot always in contact) are dropped by design
    // (`warm_start` module doc): hold them at that constant.
    let eps = w.ppo.cfg.normalizer_eps as f32;
    let mut rows = rows;
    for row in rows.chunks_mut(d) {
        for j in 0..p {
            if file.obs_std[j] - eps < 1e-4 {
                row[j] = file.obs_mean[j];
            }
        }
    }
    let means = w.ppo.action_means(&rows).unwrap();
    for (row, m) in rows.chunks(d).zip(means.chunks(12)) {
        mlp.act(&row[..p], &mut a);
        for (x, y) in a.iter().zip(m) {
            assert!((x - y).abs() < 1e-4, "warm start {y} vs file {x}");
        }
    }

    // The checkpoint keeps the split.
    let mut cfg = tiny(&dir, true);
    cfg.max_iterations = 3;
    let mut r2 = Runner::new(cfg, true).unwrap();
    assert_eq!(r2.ppo.model.num_actor_obs, p);
    assert_eq!(
        r2.ppo.values(&both).unwrap(),
        v,
        "same critic after the round trip"
    );
    r2.train(false).unwrap();
    assert_eq!(r2.ppo.policy_version, 3);

    // Resuming it without critic_obs is refused with the reason.
    let Err(e) = Runner::new(tiny(&dir, false), true) else {
        panic!("a resume into a symmetric run must be refused");
    };
    assert!(e.to_string().contains("critic_obs"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

//! The command curriculum end to end in-process: `rollout::collect` tells the environments
//! the acting policy version, so commands drawn during a collection come from the
//! curriculum's ranges at that version; an evaluation ignores the curriculum and
//! `command.zero_prob` (and the training ψ drift).

use actor::config::{CommandConfig, CommandCurriculum, EnvConfig};
use actor::rollout::{collect, Chunk, GaussianPolicy};
use actor::vec_env::VecEnv;
use deploy::policy::{ActionSpace, PolicyMeta};
use learner::eval::{self, EvalSpec};

fn config() -> EnvConfig {
    let cfg = EnvConfig {
        command: CommandConfig {
            // a new command every 5 policy steps
            resample_s: 0.05,
            curriculum: Some(CommandCurriculum {
                vx: [0.5, 0.5],
                vy: [0.0, 0.0],
                yaw_rate: [0.0, 0.0],
                iterations: 10,
            }),
            ..CommandConfig::OMNI
        },
        ..EnvConfig::default()
    };
    cfg.validate().unwrap();
    cfg
}

/// The zero-output network for `cfg`'s observation layout.
fn zero_policy(cfg: &EnvConfig) -> deploy::policy::PolicyFile {
    let layout = actor::env::obs_layout(cfg.obs, cfg.action_space);
    eval::zero_policy(
        PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec()),
        layout.dim(),
    )
}

fn commands(venv: &VecEnv) -> Vec<[f64; 3]> {
    venv.batches()
        .iter()
        .flat_map(|b| b.envs.iter().map(|e| e.command))
        .collect()
}

#[test]
fn collect_draws_commands_at_the_policy_versions_ranges() {
    let cfg = config();
    let policy = zero_policy(&cfg);
    let mut venv = VecEnv::from_config(cfg, 16, 1, 3).unwrap();
    let std = [0.0f32; 12];
    let mut samplers = GaussianPolicy::per_thread(&policy, std, 1, 1).unwrap();
    let mut chunk = Chunk::default();

    collect(&mut venv, &mut samplers, 6, 0, &std, &mut chunk);
    for c in commands(&venv) {
        assert_eq!(c, [0.5, 0.0, 0.0], "version 0 draws the start ranges");
    }
    collect(&mut venv, &mut samplers, 6, 5, &std, &mut chunk);
    let mid = commands(&venv);
    assert!(mid
        .iter()
        .all(|c| c[1].abs() <= 0.5 && c[2].abs() <= 0.5 && c[0] >= -0.25));
    assert!(mid.iter().any(|c| c[1].abs() > 0.1), "{mid:?}");
    collect(&mut venv, &mut samplers, 6, 10, &std, &mut chunk);
    let full = commands(&venv);
    assert!(
        full.iter().any(|c| c[1].abs() > 0.5 || c[2].abs() > 0.5),
        "{full:?}"
    );
}

#[test]
fn an_evaluation_ignores_the_curriculum_zero_prob_and_the_psi_drift() {
    let mut cfg = config();
    cfg.command.zero_prob = [1.0; 3];
    cfg.cpg.psi_drift = Some(actor::config::PsiDrift {
        sigma_hz: 0.1,
        tau_s: 1.0,
    });
    let policy = zero_policy(&cfg);
    let spec = EvalSpec {
        command: [0.0, 0.5, 0.0],
        ..EvalSpec::default()
    };
    let e = eval::env_config_for(&policy, &cfg, &spec).unwrap();
    assert_eq!(e.command.curriculum, None);
    assert_eq!(e.cpg.psi_drift, None, "a training disturbance");
    assert_eq!(e.command.ranges_at(0), [[0.0; 2], [0.5; 2], [0.0; 2]]);
    // zero_prob 1 in training would turn the asked 0.5 m/s into a standing command
    assert_eq!(e.command.zero_prob, [0.0; 3]);
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    assert_eq!(
        actor::env::draw_command(&e.command, 0, &mut rng),
        [0.0, 0.5, 0.0]
    );
}

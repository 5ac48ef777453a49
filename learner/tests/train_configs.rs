//! Every shipped training config parses, validates and builds its model; unknown keys
//! and inconsistent sizes are refused.

use learner::runner::TrainConfig;

#[test]
fn shipped_train_configs_are_valid() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/train");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).expect("configs/train") {
        let p = e.expect("entry").path();
        if p.extension().and_then(|x| x.to_str()) != Some("toml") {
            continue;
        }
        let c = TrainConfig::from_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        let per = &c.ppo.model.init_noise_std_per_action;
        assert!(per.is_empty() || per.len() == 12, "{}", p.display());
        assert!(per.iter().all(|s| *s > 0.0), "{}", p.display());
        // A warm start names a shipped policy (relative to the workspace root) that fits.
        if let Some(init) = &c.init_policy {
            let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
            let file = deploy::policy::PolicyFile::load(root.join(init))
                .unwrap_or_else(|e| panic!("{}: init_policy: {e}", p.display()));
            let layout = actor::env::obs_layout(c.env.obs, c.env.action_space);
            let meta = learner::runner::policy_meta(&c.env, &layout);
            let d = layout.dim();
            let mut ppo =
                learner::ppo::Ppo::new(d, 12, c.ppo.clone(), &candle_core::Device::Cpu).unwrap();
            learner::warm_start::warm_start(
                &mut ppo,
                &file,
                &meta,
                learner::warm_start::PRIOR_SAMPLES,
            )
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        }
        n += 1;
    }
    assert!(
        n >= 2,
        "expected forward.toml and forward_cpu.toml, found {n}"
    );
}

#[test]
fn unknown_keys_are_refused() {
    let s = "name = \"x\"\n[ppo]\nvalue_warmup = 3\n";
    let err = TrainConfig::from_toml_str(s).unwrap_err().to_string();
    assert!(err.contains("value_warmup"), "{err}");
    let s = "[ppo.model]\ninit_noise_std_per_actions = [1.0]\n";
    assert!(TrainConfig::from_toml_str(s).is_err());
}

#[test]
fn per_action_std_is_checked() {
    let s = "[ppo.model]\ninit_noise_std_per_action = [0.3, 0.3]\n";
    let err = TrainConfig::from_toml_str(s).unwrap_err().to_string();
    assert!(err.contains("init_noise_std_per_action"), "{err}");
}

#[test]
fn action_scale_is_checked() {
    let s = "[ppo.model]\naction_scale = [1.0, 0.1]\n";
    let err = TrainConfig::from_toml_str(s).unwrap_err().to_string();
    assert!(err.contains("action_scale"), "{err}");
    let s = format!(
        "[ppo.model]\naction_scale = [{}]\n",
        ["1.0"; 11].join(", ") + ", -0.1"
    );
    let err = TrainConfig::from_toml_str(&s).unwrap_err().to_string();
    assert!(err.contains("action_scale"), "{err}");
}

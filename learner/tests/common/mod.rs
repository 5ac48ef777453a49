//! Helpers shared by the `learner` integration tests: the tiny run configuration the
//! runner tests train on.
#![allow(dead_code)]

use learner::runner::TrainConfig;
use std::path::Path;

/// A tiny run writing to `dir`: `name`, 4 environments × 8 steps on 2 threads,
/// `max_iterations`, a checkpoint every `save_interval`, 32-32 actor and critic; `tables`
/// (TOML tables) configures the rest.
pub fn tiny_config(
    dir: &Path,
    name: &str,
    max_iterations: u64,
    save_interval: u64,
    tables: &str,
) -> TrainConfig {
    let mut c = TrainConfig::from_toml_str(&format!(
        r#"
name = "{name}"
num_envs = 4
num_steps_per_env = 8
threads = 2
max_iterations = {max_iterations}
save_interval = {save_interval}
{tables}
[ppo.model]
actor_hidden_dims = [32, 32]
critic_hidden_dims = [32, 32]
"#
    ))
    .unwrap();
    c.out_dir = Some(dir.to_path_buf());
    c
}

//! The run configuration: everything a training run is built from, one nested TOML
//! (unknown keys refused). A file may start with `extends = "base.toml"` (a path relative
//! to the file): the base is read first and the file's keys override it, tables merged key
//! by key and every other value (arrays included) replaced whole, so a task config holds
//! only what differs from its recipe (legged_gym's config inheritance).

use super::RunnerError;
use crate::ppo::PpoConfig;
use crate::selection::SelectionConfig;
use actor::config::EnvConfig;
use deploy::action::NUM_ACTIONS;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How deep `extends` chains may go (a cycle is refused long before).
const MAX_EXTENDS_DEPTH: usize = 8;

/// Everything a training run is built from (TOML, unknown keys refused).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Run name (output directory `runs/<name>` unless `out_dir` is set).
    pub name: String,
    /// Output directory.
    pub out_dir: Option<PathBuf>,
    /// Environment.
    pub env: EnvConfig,
    /// PPO and networks.
    pub ppo: PpoConfig,
    /// Environments.
    pub num_envs: usize,
    /// Steps per environment per iteration (24).
    pub num_steps_per_env: usize,
    /// Environment threads.
    pub threads: usize,
    /// Iterations.
    pub max_iterations: u64,
    /// Stop after this many minutes of wall-clock time (0 = no limit).
    pub max_minutes: f64,
    /// Seed (environments; the PPO seed is `ppo.seed`).
    pub seed: u64,
    /// Checkpoint and policy export period (iterations).
    pub save_interval: u64,
    /// Also keep every exported policy as `snapshots/policy_<iteration>.safetensors`
    /// (rsl_rl's `model_<it>.pt`), so snapshots along a run can be evaluated afterwards
    /// (default false: only `policy_latest.safetensors`, overwritten).
    pub keep_snapshots: bool,
    /// Export the uniform weight average of the policies at the last `average_snapshots`
    /// save points (iterations that are multiples of `save_interval`) as
    /// `policy.safetensors` — stochastic weight averaging over the late snapshots; the
    /// last iteration's own policy is then `policy_final.safetensors`. 0 (default) = off;
    /// otherwise ≥ 2. Those save points are kept in `snapshots/` (older ones removed
    /// unless `keep_snapshots`), so a resumed run averages them too. With `[eval]` on, each
    /// evaluation scores this average at its iteration (what the run would export if it
    /// ended there), and `export_best` exports the best of those averages.
    pub average_snapshots: usize,
    /// Start episodes at random lengths (rsl_rl `init_at_random_ep_len`).
    pub stagger_episodes: bool,
    /// Start the actor from this policy file (path relative to the working directory;
    /// [`crate::warm_start`]); ignored when resuming from a checkpoint.
    pub init_policy: Option<PathBuf>,
    /// How many samples the `init_policy` file's observation statistics count as
    /// (default [`crate::warm_start::PRIOR_SAMPLES`], ≈ 4 iterations: the new task's
    /// statistics take over). A warm start into the same observations under another
    /// command distribution wants the file's own `trained_env_steps` instead: the
    /// normalizer then moves as slowly as a resumed run's, and the policy's function
    /// does not drift while the fresh critic warms up.
    pub init_policy_prior_samples: Option<u64>,
    /// Deterministic evaluation during training and the best snapshot
    /// ([`crate::selection`]); off unless `eval.interval > 0`.
    pub eval: SelectionConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            name: "forward".into(),
            out_dir: None,
            env: EnvConfig::default(),
            ppo: PpoConfig::default(),
            num_envs: 64,
            num_steps_per_env: 24,
            threads: 2,
            max_iterations: 500,
            max_minutes: 0.0,
            seed: 1,
            save_interval: 25,
            keep_snapshots: false,
            average_snapshots: 0,
            stagger_episodes: true,
            init_policy: None,
            init_policy_prior_samples: None,
            eval: SelectionConfig::default(),
        }
    }
}

impl TrainConfig {
    /// Parse and validate TOML; an `extends` key names a base file, resolved against the
    /// working directory ([`TrainConfig::from_file`] resolves it against the file's own).
    pub fn from_toml_str(s: &str) -> Result<Self, RunnerError> {
        Self::from_toml_in(s, Path::new("."))
    }

    /// Read, resolve (`extends`), parse and validate a TOML file.
    pub fn from_file(path: &Path) -> Result<Self, RunnerError> {
        Self::from_value(resolve_file(path, 0)?)
    }

    fn from_toml_in(s: &str, dir: &Path) -> Result<Self, RunnerError> {
        let table: toml::Table =
            toml::from_str(s).map_err(|e| RunnerError::Config(e.to_string()))?;
        Self::from_value(resolve_extends(table, dir, 0)?)
    }

    fn from_value(table: toml::Table) -> Result<Self, RunnerError> {
        let c: Self = toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| RunnerError::Config(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Check every value.
    pub fn validate(&self) -> Result<(), RunnerError> {
        self.env
            .validate()
            .map_err(|e| RunnerError::Config(e.to_string()))?;
        let bad = |m: &str| Err(RunnerError::Config(m.to_string()));
        if self.init_policy_prior_samples == Some(0) {
            return bad("init_policy_prior_samples must be at least 1");
        }
        if self.num_envs == 0 || self.threads == 0 || self.threads > self.num_envs {
            return bad("need 1 ≤ threads ≤ num_envs");
        }
        if self.num_steps_per_env == 0 {
            return bad("num_steps_per_env must be ≥ 1");
        }
        if !(self.num_envs * self.num_steps_per_env).is_multiple_of(self.ppo.num_mini_batches) {
            return bad("num_envs × num_steps_per_env must be a multiple of ppo.num_mini_batches");
        }
        if !(self.max_minutes.is_finite() && self.max_minutes >= 0.0) {
            return bad("max_minutes must be ≥ 0");
        }
        if self.save_interval == 0 {
            return bad("save_interval must be ≥ 1");
        }
        if self.average_snapshots == 1 {
            return bad("average_snapshots must be 0 (off) or ≥ 2");
        }
        if self.average_snapshots >= 2
            && self.eval.interval > 0
            && !self.eval.interval.is_multiple_of(self.save_interval)
        {
            return bad(
                "with average_snapshots, [eval] interval must be a multiple of save_interval \
                 (an evaluation scores the average of the save points up to it)",
            );
        }
        if let Some(lr) = self.ppo.critic_learning_rate {
            if !lr.is_finite() || lr <= 0.0 {
                return bad("ppo.critic_learning_rate must be finite and > 0");
            }
        }
        // Per-action vectors: empty (off) or one finite value > 0 per action.
        let per_action_ok = |v: &[f64]| {
            v.is_empty() || (v.len() == NUM_ACTIONS && v.iter().all(|s| s.is_finite() && *s > 0.0))
        };
        if !per_action_ok(&self.ppo.model.init_noise_std_per_action) {
            return bad("ppo.model.init_noise_std_per_action needs 12 finite values > 0");
        }
        if !per_action_ok(&self.ppo.model.action_scale) {
            return bad("ppo.model.action_scale needs 12 finite values > 0");
        }
        if self.name.is_empty() || self.name.contains(['/', '\\']) {
            return bad("name must be a plain non-empty string");
        }
        self.eval
            .validate()
            .map_err(|e| RunnerError::Config(e.to_string()))?;
        Ok(())
    }

    /// Output directory.
    pub fn out_dir(&self) -> PathBuf {
        self.out_dir
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs").join(&self.name))
    }
}

/// Read `path` and resolve its `extends` chain into one table.
fn resolve_file(path: &Path, depth: usize) -> Result<toml::Table, RunnerError> {
    let s = std::fs::read_to_string(path)
        .map_err(|e| RunnerError::Config(format!("{}: {e}", path.display())))?;
    let table: toml::Table =
        toml::from_str(&s).map_err(|e| RunnerError::Config(format!("{}: {e}", path.display())))?;
    resolve_extends(table, path.parent().unwrap_or(Path::new(".")), depth)
}

/// Merge `table` over the base its `extends` key names (relative to `dir`), recursively.
fn resolve_extends(
    mut table: toml::Table,
    dir: &Path,
    depth: usize,
) -> Result<toml::Table, RunnerError> {
    let Some(base) = table.remove("extends") else {
        return Ok(table);
    };
    let toml::Value::String(base) = base else {
        return Err(RunnerError::Config(
            "extends must be a path (a string)".into(),
        ));
    };
    if depth >= MAX_EXTENDS_DEPTH {
        return Err(RunnerError::Config(format!(
            "extends {base}: more than {MAX_EXTENDS_DEPTH} levels (a cycle?)"
        )));
    }
    let mut merged = resolve_file(&dir.join(&base), depth + 1)?;
    merge(&mut merged, table);
    Ok(merged)
}

/// `over`'s keys into `base`: tables merged key by key, any other value replaced.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// One key of a resolved config beside the code default (`learner config --print`).
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedKey {
    /// Dotted path, e.g. `ppo.model.action_scale`.
    pub key: String,
    /// The value in TOML syntax (`None`: unset).
    pub value: Option<String>,
    /// The code default in TOML syntax (`None`: unset).
    pub default: Option<String>,
}

impl TrainConfig {
    /// Every key of this config and of the code default, sorted by dotted path.
    pub fn resolved_keys(&self) -> Result<Vec<ResolvedKey>, RunnerError> {
        let flat =
            |c: &TrainConfig| -> Result<std::collections::BTreeMap<String, String>, RunnerError> {
                let v = toml::Value::try_from(c).map_err(|e| RunnerError::Config(e.to_string()))?;
                let mut out = std::collections::BTreeMap::new();
                flatten("", &v, &mut out);
                Ok(out)
            };
        let (mine, default) = (flat(self)?, flat(&TrainConfig::default())?);
        let mut keys: Vec<&String> = mine.keys().chain(default.keys()).collect();
        keys.sort();
        keys.dedup();
        Ok(keys
            .into_iter()
            .map(|k| ResolvedKey {
                key: k.clone(),
                value: mine.get(k).cloned(),
                default: default.get(k).cloned(),
            })
            .collect())
    }
}

fn flatten(prefix: &str, v: &toml::Value, out: &mut std::collections::BTreeMap<String, String>) {
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, out);
            }
        }
        v => {
            out.insert(prefix.to_string(), v.to_string());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn tmp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("cpgrl-extends-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(d.join("base")).unwrap();
        d
    }

    #[test]
    fn extends_merges_tables_and_replaces_other_values() {
        let d = tmp("merge");
        write(
            &d,
            "base/recipe.toml",
            "num_envs = 8\nthreads = 2\n[ppo]\nlearning_rate = 1e-4\nentropy_coef = 0.0\n\
             [env.command]\nvx = [0.2, 1.0]\nyaw_rate = [0.0, 0.0]\n",
        );
        let task = write(
            &d,
            "task.toml",
            "extends = \"base/recipe.toml\"\nname = \"task\"\nnum_envs = 16\n\
             [ppo]\nentropy_coef = 0.01\n[env.command]\nvx = [0.5, 0.5]\n",
        );
        let c = TrainConfig::from_file(&task).unwrap();
        assert_eq!((c.name.as_str(), c.num_envs, c.threads), ("task", 16, 2));
        assert_eq!((c.ppo.learning_rate, c.ppo.entropy_coef), (1e-4, 0.01));
        assert_eq!(c.env.command.vx, [0.5, 0.5]);
        assert_eq!(c.env.command.yaw_rate, [0.0, 0.0]);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn extends_refuses_cycles_missing_files_and_unknown_keys() {
        let d = tmp("bad");
        let a = write(&d, "a.toml", "extends = \"b.toml\"\nname = \"a\"\n");
        write(&d, "b.toml", "extends = \"a.toml\"\n");
        let e = TrainConfig::from_file(&a).unwrap_err().to_string();
        assert!(e.contains("levels"), "{e}");
        let m = write(&d, "m.toml", "extends = \"nope.toml\"\n");
        let e = TrainConfig::from_file(&m).unwrap_err().to_string();
        assert!(e.contains("nope.toml"), "{e}");
        let u = write(&d, "u.toml", "extends = \"base/k.toml\"\n");
        write(&d, "base/k.toml", "num_envz = 3\n");
        let e = TrainConfig::from_file(&u).unwrap_err().to_string();
        assert!(e.contains("num_envz"), "{e}");
        let n = write(&d, "n.toml", "extends = 3\n");
        assert!(TrainConfig::from_file(&n).is_err());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn resolved_keys_show_values_beside_defaults() {
        let c = TrainConfig {
            num_envs: 7,
            ..TrainConfig::default()
        };
        let keys = c.resolved_keys().unwrap();
        let get = |k: &str| keys.iter().find(|r| r.key == k).unwrap().clone();
        let n = get("num_envs");
        assert_eq!(
            (n.value.as_deref(), n.default.as_deref()),
            (Some("7"), Some("64"))
        );
        let lr = get("ppo.learning_rate");
        assert_eq!(lr.value, lr.default);
        assert!(keys.windows(2).all(|w| w[0].key < w[1].key));
    }
}

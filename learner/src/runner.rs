//! The on-policy runner (rsl_rl `runners/on_policy_runner.py`): collect → values and
//! returns → PPO update → log → export / checkpoint, for the CPG-RL environments.
//!
//! This is the in-process form: the learner drives a [`VecEnv`] whose worker threads run
//! the deploy crate's policy inference ([`actor::rollout`]), exactly as an actor process
//! does. Each iteration the learner exports its actor to a policy file (version v), the
//! workers load it, collect T steps of N environments (a [`Chunk`]), and the learner
//! computes V with its critic, GAE and the update.

use crate::checkpoint;
use crate::metrics::{IterationMetrics, MetricsLog};
use crate::ppo::{Ppo, PpoConfig, PpoError};
use crate::selection::{SelectionConfig, Selector};
use crate::storage::{RolloutStorage, Transition};
use actor::config::{ActionSpaceKind, EnvConfig};
use actor::reward::MAX_TERMS;
use actor::rollout::{collect, Chunk, GaussianPolicy};
use actor::vec_env::{VecEnv, VecEnvError};
use candle_core::Device;
use deploy::action::NUM_ACTIONS;
use deploy::policy::{ActionSpace, PolicyError, PolicyFile, PolicyMeta};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;
use thiserror::Error;

/// Runner errors.
#[derive(Debug, Error)]
pub enum RunnerError {
    /// PPO.
    #[error(transparent)]
    Ppo(#[from] PpoError),
    /// Environments.
    #[error(transparent)]
    Env(#[from] VecEnvError),
    /// Policy file.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// Checkpoint.
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    /// Metrics.
    #[error(transparent)]
    Metrics(#[from] crate::metrics::MetricsError),
    /// Storage.
    #[error(transparent)]
    Storage(#[from] crate::storage::StorageError),
    /// `init_policy` does not fit.
    #[error(transparent)]
    WarmStart(#[from] crate::warm_start::WarmStartError),
    /// The evaluation during training.
    #[error(transparent)]
    Selection(#[from] crate::selection::SelectionError),
    /// `average_snapshots`.
    #[error(transparent)]
    Average(#[from] crate::blend::BlendError),
    /// Config.
    #[error("config: {0}")]
    Config(String),
    /// I/O.
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
}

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
    /// unless `keep_snapshots`), so a resumed run averages them too.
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
    /// Parse and validate TOML.
    pub fn from_toml_str(s: &str) -> Result<Self, RunnerError> {
        let c: Self = toml::from_str(s).map_err(|e| RunnerError::Config(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Read, parse and validate a TOML file.
    pub fn from_file(path: &Path) -> Result<Self, RunnerError> {
        let s = std::fs::read_to_string(path)
            .map_err(|e| RunnerError::Config(format!("{}: {e}", path.display())))?;
        Self::from_toml_str(&s)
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
        if (self.num_envs * self.num_steps_per_env) % self.ppo.num_mini_batches != 0 {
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

/// Policy-file metadata describing this run's environment (layout, mapping, controller).
pub fn policy_meta(env: &EnvConfig, layout: &deploy::obs::ObsLayout) -> PolicyMeta {
    let space = match env.action_space {
        ActionSpaceKind::Cpg => ActionSpace::Cpg,
        ActionSpaceKind::JointPd => ActionSpace::JointPd,
    };
    let mut meta = PolicyMeta::a1(space, layout.terms().to_vec());
    meta.cpg.a = env.cpg.a;
    meta.cpg.d_step = env.cpg.d_step;
    meta.control.kp = env.gains.kp;
    meta.control.kd = env.gains.kd;
    meta.control.torque_limit = env.gains.torque_limit;
    meta.control.pd_hz = (1.0 / env.sim.dt).round() as u32;
    meta.control.policy_hz = (1.0 / env.policy_dt()).round() as u32;
    if space == ActionSpace::JointPd {
        meta.action.scale = Some(env.joint_pd_scale);
    }
    meta
}

/// Load `path` and warm-start `ppo` from it ([`crate::warm_start`]).
pub fn init_from_policy(
    ppo: &mut Ppo,
    path: &Path,
    meta: &PolicyMeta,
    prior_samples: u64,
) -> Result<(), RunnerError> {
    let f = deploy::policy::PolicyFile::load(path)
        .map_err(|e| RunnerError::Config(format!("init_policy {}: {e}", path.display())))?;
    let w = crate::warm_start::warm_start(ppo, &f, meta, prior_samples)?;
    tracing::info!(
        path = %path.display(),
        from_version = w.from_version,
        from_env_steps = w.from_env_steps,
        new_inputs = ?w.new_inputs,
        "actor warm-started from a policy file"
    );
    Ok(())
}

/// A fresh learner for rows of `num_obs` values of which the policy reads the first
/// `num_actor_obs` (asymmetric when they differ), warm-started from `cfg.init_policy`.
pub fn fresh_learner(
    cfg: &TrainConfig,
    num_obs: usize,
    num_actor_obs: usize,
    meta: &PolicyMeta,
) -> Result<Ppo, RunnerError> {
    let mut p = Ppo::new_asymmetric(
        num_obs,
        num_actor_obs,
        NUM_ACTIONS,
        cfg.ppo.clone(),
        &Device::Cpu,
    )?;
    if let Some(path) = &cfg.init_policy {
        let prior = cfg
            .init_policy_prior_samples
            .unwrap_or(crate::warm_start::PRIOR_SAMPLES);
        init_from_policy(&mut p, path, meta, prior)?;
    }
    Ok(p)
}

/// Why a resumed learner does not fit this run's environment (row width and the
/// actor's input), or `None`.
pub fn resume_mismatch(ppo: &Ppo, num_obs: usize, num_actor_obs: usize) -> Option<String> {
    let m = &ppo.model;
    (m.num_obs != num_obs || m.num_actor_obs != num_actor_obs).then(|| {
        format!(
            "checkpoint obs dims (row {}, actor {}) ≠ this run's (row {num_obs}, actor \
             {num_actor_obs}): was critic_obs or obs changed?",
            m.num_obs, m.num_actor_obs
        )
    })
}

/// Outcome of a run.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
    /// Final policy file.
    pub policy_path: PathBuf,
    /// Metrics of every iteration.
    pub history: Vec<IterationMetrics>,
    /// Wall-clock seconds.
    pub wall_s: f64,
}

/// A training run in one process.
pub struct Runner {
    /// Configuration.
    pub cfg: TrainConfig,
    /// The learner.
    pub ppo: Ppo,
    /// Environments.
    pub venv: VecEnv,
    meta: PolicyMeta,
    storage: RolloutStorage,
    chunk: Chunk,
    out: PathBuf,
}

impl Runner {
    /// Build a fresh run, or resume the learner from `out_dir/checkpoint.safetensors`.
    pub fn new(cfg: TrainConfig, resume: bool) -> Result<Self, RunnerError> {
        cfg.validate()?;
        let out = cfg.out_dir();
        std::fs::create_dir_all(&out)?;
        let mut venv = VecEnv::from_config(cfg.env.clone(), cfg.num_envs, cfg.threads, cfg.seed)?;
        if cfg.stagger_episodes {
            venv.stagger_episodes();
        }
        let layout = venv.batches()[0].layout().clone();
        let meta = policy_meta(&cfg.env, &layout);
        let d = venv.obs_dim();
        let ckpt = out.join("checkpoint.safetensors");
        let ppo = if resume {
            let (p, _) = checkpoint::load(&ckpt, &Device::Cpu)?;
            if let Some(why) = resume_mismatch(&p, d, venv.policy_obs_dim()) {
                return Err(RunnerError::Config(why));
            }
            tracing::info!(
                iteration = p.iteration,
                version = p.policy_version,
                "resumed"
            );
            p
        } else {
            fresh_learner(&cfg, d, venv.policy_obs_dim(), &meta)?
        };
        let storage = RolloutStorage::new(cfg.num_steps_per_env, cfg.num_envs, d, NUM_ACTIONS);
        Ok(Self {
            cfg,
            ppo,
            venv,
            meta,
            storage,
            chunk: Chunk::default(),
            out,
        })
    }

    /// Output directory.
    pub fn out_dir(&self) -> &Path {
        &self.out
    }

    /// The current policy as a file.
    pub fn export(&self) -> Result<PolicyFile, RunnerError> {
        Ok(self.ppo.export_policy(self.meta.clone())?)
    }

    fn std12(&self) -> Result<[f32; NUM_ACTIONS], RunnerError> {
        let v = self.ppo.model.std_vec().map_err(PpoError::from)?;
        let mut s = [0.0f32; NUM_ACTIONS];
        for (d, x) in s.iter_mut().zip(v) {
            // A std that PPO drove to ≤ 0 would make sampling degenerate; keep it tiny.
            *d = x.max(1e-6);
        }
        Ok(s)
    }

    /// One iteration: collect, evaluate, update. Returns its metrics.
    pub fn iteration(&mut self, started: Instant) -> Result<IterationMetrics, RunnerError> {
        let (t_steps, n) = (self.cfg.num_steps_per_env, self.cfg.num_envs);
        let policy = self.export()?;
        let std = self.std12()?;
        let seed = self.cfg.seed ^ self.ppo.iteration.wrapping_mul(0x2545_F491_4F6C_DD1D);
        let mut samplers = GaussianPolicy::per_thread(&policy, std, seed, self.cfg.threads)?;
        let t0 = Instant::now();
        collect(
            &mut self.venv,
            &mut samplers,
            t_steps,
            self.ppo.policy_version,
            &std,
            &mut self.chunk,
        );
        let collect_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        // Values of every observation with the learner's critic.
        let values = self.ppo.values(&self.chunk.obs)?;
        let d = self.chunk.obs_dim;
        let sigma: Vec<f32> = (0..n).flat_map(|_| std).collect();
        self.storage.clear();
        let c = &self.chunk;
        for t in 0..t_steps {
            let (a, b) = (t * n, (t + 1) * n);
            let terminated: Vec<bool> = c.terminated[a..b].iter().map(|x| *x != 0).collect();
            let truncated: Vec<bool> = c.truncated[a..b].iter().map(|x| *x != 0).collect();
            self.storage.add(&Transition {
                obs: &c.obs[a * d..b * d],
                actions: &c.actions[a * NUM_ACTIONS..b * NUM_ACTIONS],
                log_probs: &c.log_probs[a..b],
                values: &values[a..b],
                mu: &c.mu[a * NUM_ACTIONS..b * NUM_ACTIONS],
                sigma: &sigma,
                rewards: &c.rewards[a..b],
                terminated: &terminated,
                truncated: &truncated,
                timeout_obs: &c.timeout_obs[a * d..b * d],
            })?;
        }
        self.ppo
            .compute_returns(&mut self.storage, &c.bootstrap_obs)?;
        let stats = self.ppo.update(&self.storage)?;
        let update_s = t1.elapsed().as_secs_f64();
        let samples = (t_steps * n) as f64;
        let eps = &self.chunk.episodes;
        let ne = eps.len() as f64;
        let pdt = self.cfg.env.policy_dt();
        let mean = |f: &dyn Fn(&actor::env::EpisodeInfo) -> f64| {
            if eps.is_empty() {
                f64::NAN
            } else {
                eps.iter().map(f).sum::<f64>() / ne
            }
        };
        let names = self.cfg.env.reward.term_names();
        let mut terms = BTreeMap::new();
        for (k, name) in names.iter().enumerate().take(MAX_TERMS) {
            terms.insert(name.to_string(), self.chunk.term_sums[k] / samples);
        }
        Ok(IterationMetrics {
            iteration: self.ppo.iteration,
            policy_version: self.ppo.policy_version,
            env_steps: self.ppo.env_steps,
            wall_s: started.elapsed().as_secs_f64(),
            mean_return: mean(&|e| e.ret),
            mean_episode_s: mean(&|e| e.len as f64 * pdt),
            fall_rate: mean(&|e| e.terminated as u8 as f64),
            episodes: eps.len() as u64,
            mean_reward: self.chunk.rewards.iter().map(|r| *r as f64).sum::<f64>() / samples,
            vx_error: mean(&|e| e.vx_error),
            terms,
            kl: stats.kl,
            learning_rate: stats.learning_rate,
            entropy: stats.entropy,
            action_std: std.iter().map(|s| *s as f64).sum::<f64>() / NUM_ACTIONS as f64,
            value_loss: stats.value_loss,
            surrogate_loss: stats.surrogate_loss,
            grad_cosine: stats.grad_cosine,
            collect_samples_per_s: samples / collect_s,
            update_samples_per_s: samples / update_s,
            collect_s,
            update_s,
        })
    }

    /// Save the checkpoint and the current policy (`policy_latest.safetensors`).
    pub fn save(&self) -> Result<(), RunnerError> {
        checkpoint::save(
            self.out.join("checkpoint.safetensors"),
            &self.ppo,
            serde_json::json!({"config": self.cfg}),
        )?;
        let policy = self.export()?;
        policy.write_atomic(self.out.join("policy_latest.safetensors"))?;
        keep_snapshot(&self.cfg, &policy, &self.out, self.ppo.iteration)?;
        Ok(())
    }

    /// Train until `max_iterations` or `max_minutes`, with a progress bar; writes the
    /// metrics (CSV, MCAP, PNG), checkpoints and the final `policy.safetensors`.
    pub fn train(&mut self, progress: bool) -> Result<TrainOutcome, RunnerError> {
        self.train_until(progress, &AtomicBool::new(false))
    }

    /// [`Runner::train`] that also ends when `stop` is set (a signal): the iteration in
    /// progress finishes, then the checkpoint and the final policy are written as at the
    /// limits, so a stopped run resumes from its last iteration.
    pub fn train_until(
        &mut self,
        progress: bool,
        stop: &AtomicBool,
    ) -> Result<TrainOutcome, RunnerError> {
        let started = Instant::now();
        // A resumed run continues its metrics.csv instead of starting it over.
        let mut log = MetricsLog::open(&self.out, self.ppo.iteration)?;
        std::fs::write(
            self.out.join("config.toml"),
            toml::to_string(&self.cfg).unwrap_or_default(),
        )?;
        let mut sel = Selector::open(
            self.cfg.eval.clone(),
            self.cfg.env.clone(),
            &self.out,
            self.ppo.iteration,
        )?;
        let todo = self.cfg.max_iterations.saturating_sub(self.ppo.iteration);
        let bar = if progress {
            indicatif::ProgressBar::new(todo)
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} it  ETA {eta}  {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        while self.ppo.iteration < self.cfg.max_iterations {
            if self.cfg.max_minutes > 0.0
                && started.elapsed().as_secs_f64() > 60.0 * self.cfg.max_minutes
            {
                tracing::info!("time limit reached");
                break;
            }
            if stop.load(Ordering::Relaxed) {
                tracing::info!(iteration = self.ppo.iteration, "stopped by signal");
                break;
            }
            let m = self.iteration(started)?;
            bar.set_message(format!(
                "ret {:.3}  |vx err| {:.3}  ep {:.1}s  falls {:.0}%  {:.0}+{:.0} samples/s",
                m.mean_return,
                m.vx_error,
                m.mean_episode_s,
                100.0 * m.fall_rate,
                m.collect_samples_per_s,
                m.update_samples_per_s
            ));
            tracing::debug!(?m, "iteration");
            log.push(m)?;
            bar.inc(1);
            if self.ppo.iteration % self.cfg.save_interval == 0 {
                self.save()?;
            }
            if sel.due(self.ppo.iteration) {
                sel.evaluate(&self.export()?, self.ppo.iteration, log.wall_s())?;
            }
        }
        bar.finish();
        self.save()?;
        if sel.due_final(self.ppo.iteration) {
            sel.evaluate(&self.export()?, self.ppo.iteration, log.wall_s())?;
        }
        let policy_path = self.out.join("policy.safetensors");
        write_final_policy(&self.cfg, &self.out, self.ppo.iteration, &self.export()?)?;
        let png = log.finish()?;
        tracing::info!(policy = %policy_path.display(), plot = %png.display(), "training done");
        Ok(TrainOutcome {
            policy_path,
            history: log.history.clone(),
            wall_s: started.elapsed().as_secs_f64(),
        })
    }
}

/// After a save: keep `policy` under `snapshots/` when `keep_snapshots`, or when it is
/// a save point `average_snapshots` will average (then removing the save points older
/// than the last `average_snapshots`, unless `keep_snapshots`).
pub fn keep_snapshot(
    cfg: &TrainConfig,
    policy: &PolicyFile,
    out: &Path,
    iteration: u64,
) -> Result<(), RunnerError> {
    let save_point = iteration % cfg.save_interval == 0;
    if cfg.keep_snapshots || (cfg.average_snapshots >= 2 && save_point) {
        write_snapshot(policy, out, iteration)?;
    }
    if cfg.average_snapshots >= 2 && !cfg.keep_snapshots {
        let points = save_point_snapshots(out, cfg.save_interval, u64::MAX)?;
        let old = points.len().saturating_sub(cfg.average_snapshots);
        for (_, path) in &points[..old] {
            std::fs::remove_file(path)?;
        }
    }
    Ok(())
}

/// The snapshots in `<out>/snapshots/` at save points (iterations that are multiples of
/// `save_interval`) up to `up_to`, oldest first.
pub fn save_point_snapshots(
    out: &Path,
    save_interval: u64,
    up_to: u64,
) -> Result<Vec<(u64, PathBuf)>, RunnerError> {
    let dir = out.join("snapshots");
    let mut found = Vec::new();
    let entries = match std::fs::read_dir(&dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(found),
        Err(e) => return Err(e.into()),
    };
    for entry in entries {
        let path = entry?.path();
        let it = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("policy_"))
            .and_then(|n| n.strip_suffix(".safetensors"))
            .and_then(|n| n.parse::<u64>().ok());
        if let Some(it) = it {
            if it % save_interval == 0 && it <= up_to {
                found.push((it, path));
            }
        }
    }
    found.sort();
    Ok(found)
}

/// With `average_snapshots` ≥ 2: the uniform weight average ([`crate::blend::average`])
/// of the policies at the last `average_snapshots` save points up to `iteration`; None
/// when off or when fewer than two save points exist yet.
pub fn averaged_policy(
    cfg: &TrainConfig,
    out: &Path,
    iteration: u64,
) -> Result<Option<PolicyFile>, RunnerError> {
    if cfg.average_snapshots < 2 {
        return Ok(None);
    }
    let points = save_point_snapshots(out, cfg.save_interval, iteration)?;
    let last = &points[points.len().saturating_sub(cfg.average_snapshots)..];
    if last.len() < 2 {
        tracing::warn!(
            save_points = last.len(),
            "average_snapshots: fewer than two save points, exporting the last policy"
        );
        return Ok(None);
    }
    let files = last
        .iter()
        .map(|(_, p)| PolicyFile::load(p))
        .collect::<Result<Vec<_>, _>>()?;
    let refs: Vec<&PolicyFile> = files.iter().collect();
    let avg = crate::blend::average(&refs)?;
    tracing::info!(
        iterations = ?last.iter().map(|(i, _)| *i).collect::<Vec<_>>(),
        "policy.safetensors is the weight average of these save points"
    );
    Ok(Some(avg))
}

/// Write the run's `policy.safetensors` at the end of training: `last` (the last
/// iteration's policy), or with `average_snapshots` the average of the last save points
/// ([`averaged_policy`]), `last` then going to `policy_final.safetensors`. Returns the
/// average when there is one (what `policy.safetensors` now holds instead of `last`).
pub fn write_final_policy(
    cfg: &TrainConfig,
    out: &Path,
    iteration: u64,
    last: &PolicyFile,
) -> Result<Option<PolicyFile>, RunnerError> {
    let policy_path = out.join("policy.safetensors");
    let avg = averaged_policy(cfg, out, iteration)?;
    match &avg {
        Some(avg) => {
            last.write_atomic(out.join("policy_final.safetensors"))?;
            avg.write_atomic(&policy_path)?;
        }
        None => last.write_atomic(&policy_path)?,
    }
    Ok(avg)
}

/// Write `policy` as `<out>/snapshots/policy_<iteration, 6 digits>.safetensors`
/// (atomically; `keep_snapshots`). Returns the path.
pub fn write_snapshot(
    policy: &PolicyFile,
    out: &Path,
    iteration: u64,
) -> Result<PathBuf, PolicyError> {
    let dir = out.join("snapshots");
    std::fs::create_dir_all(&dir)?;
    let path = dir.join(format!("policy_{iteration:06}.safetensors"));
    policy.write_atomic(&path)?;
    Ok(path)
}

//! Atomic, bit-exact checkpoints of the whole learner.
//!
//! One safetensors file (written to a temporary file in the same directory, fsynced,
//! renamed) holding:
//! - tensors: every variable under its [`crate::model::ActorCritic::named_vars`] name
//!   (`actor.{i}.weight|bias`, `critic.{i}.weight|bias`, `std`), Adam's moments
//!   `adam.m.<name>` / `adam.v.<name>`, and, with normalization on, `obs_norm.mean` /
//!   `obs_norm.m2` in f64 — all raw little-endian bytes, so nothing is rounded;
//! - `__metadata__["cpgrl-checkpoint"]` = JSON [`CheckpointMeta`]: the full
//!   [`PpoConfig`], dimensions, Adam's step count and learning rate, the RNG state
//!   (seed, stream, word position), the normalizer count, the counters (iteration, env
//!   steps, policy version) and a caller-defined `extra` value (e.g. environment state).
//!
//! Loading rebuilds a [`Ppo`] that continues exactly as the saved one would have.

use crate::normalizer::Normalizer;
use crate::ppo::{Ppo, PpoConfig, PpoError};
use candle_core::{DType, Device, Tensor};
use deploy::policy::write_atomic_bytes;
use rand_chacha::ChaCha8Rng;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;
use thiserror::Error;

/// Metadata key.
pub const METADATA_KEY: &str = "cpgrl-checkpoint";
/// Format version.
pub const FORMAT_VERSION: u32 = 1;

/// Checkpoint errors.
#[derive(Debug, Error)]
pub enum CheckpointError {
    /// File I/O.
    #[error("checkpoint I/O: {0}")]
    Io(#[from] std::io::Error),
    /// Not a readable safetensors file.
    #[error("checkpoint is not valid safetensors: {0}")]
    Safetensors(#[from] safetensors::SafeTensorError),
    /// Missing or malformed metadata.
    #[error("checkpoint metadata: {0}")]
    Metadata(String),
    /// A tensor is missing or has the wrong dtype / size.
    #[error("checkpoint tensor `{0}` missing or malformed")]
    Tensor(String),
    /// Rebuilding the learner failed.
    #[error("rebuilding the learner: {0}")]
    Ppo(#[from] PpoError),
    /// Tensor operation.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

/// A ChaCha8 RNG's exact position.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RngState {
    /// Seed, hex.
    pub seed: String,
    /// Stream.
    pub stream: u64,
    /// Word position (u128 as decimal string; JSON numbers cannot hold it).
    pub word_pos: String,
}

impl RngState {
    /// Capture.
    pub fn of(rng: &ChaCha8Rng) -> Self {
        Self {
            seed: rng.get_seed().iter().map(|b| format!("{b:02x}")).collect(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    /// Rebuild (panics on a malformed state; use [`Self::try_to_rng`] for untrusted input).
    pub fn to_rng(&self) -> ChaCha8Rng {
        self.try_to_rng().expect("valid RNG state")
    }

    /// Rebuild.
    pub fn try_to_rng(&self) -> Result<ChaCha8Rng, CheckpointError> {
        use rand::SeedableRng;
        let bad = || CheckpointError::Metadata(format!("bad RNG state {self:?}"));
        if self.seed.len() != 64 {
            return Err(bad());
        }
        let mut seed = [0u8; 32];
        for (i, b) in seed.iter_mut().enumerate() {
            *b = u8::from_str_radix(&self.seed[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
        }
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(self.word_pos.parse::<u128>().map_err(|_| bad())?);
        Ok(rng)
    }
}

/// The JSON part of a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointMeta {
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Full configuration.
    pub config: PpoConfig,
    /// Observation row width (the critic's input).
    pub num_obs: usize,
    /// The actor's input width (a prefix of the row); absent in checkpoints written
    /// before the asymmetric actor-critic, which means `num_obs`.
    #[serde(default)]
    pub num_actor_obs: Option<usize>,
    /// Action dimension.
    pub num_actions: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Adam step count.
    pub adam_step: u64,
    /// Each Adam variable's own step count, in variable order; absent in checkpoints
    /// written before per-variable counts, which means `adam_step` for every variable.
    #[serde(default)]
    pub adam_param_steps: Option<Vec<u64>>,
    /// Learner RNG.
    pub rng: RngState,
    /// Normalizer sample count (None when off).
    pub normalizer_count: Option<u64>,
    /// Updates done.
    pub iteration: u64,
    /// Env steps consumed.
    pub env_steps: u64,
    /// Policy version.
    pub policy_version: u64,
    /// Caller state (e.g. the environments').
    pub extra: serde_json::Value,
}

fn f32_bytes(t: &Tensor) -> Result<(Vec<usize>, Vec<u8>), CheckpointError> {
    let v = t.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()?;
    Ok((
        t.dims().to_vec(),
        v.iter().flat_map(|x| x.to_le_bytes()).collect(),
    ))
}

/// Serialize the learner (and `extra`) to bytes.
pub fn to_bytes(ppo: &Ppo, extra: serde_json::Value) -> Result<Vec<u8>, CheckpointError> {
    let mut owned: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    for p in &ppo.optimizer.params {
        let (s, b) = f32_bytes(p.var.as_tensor())?;
        owned.push((p.name.clone(), Dtype::F32, s, b));
        let (s, b) = f32_bytes(&p.m)?;
        owned.push((format!("adam.m.{}", p.name), Dtype::F32, s, b));
        let (s, b) = f32_bytes(&p.v)?;
        owned.push((format!("adam.v.{}", p.name), Dtype::F32, s, b));
    }
    if let Some(n) = &ppo.normalizer {
        let le = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        owned.push((
            "obs_norm.mean".into(),
            Dtype::F64,
            vec![n.dim()],
            le(&n.mean),
        ));
        owned.push(("obs_norm.m2".into(), Dtype::F64, vec![n.dim()], le(&n.m2)));
    }
    let meta = CheckpointMeta {
        format_version: FORMAT_VERSION,
        config: ppo.cfg.clone(),
        num_obs: ppo.model.num_obs,
        num_actor_obs: Some(ppo.model.num_actor_obs),
        num_actions: ppo.model.num_actions,
        learning_rate: ppo.optimizer.lr,
        adam_step: ppo.optimizer.step_t,
        adam_param_steps: Some(ppo.optimizer.params.iter().map(|p| p.step).collect()),
        rng: RngState::of(&ppo.rng),
        normalizer_count: ppo.normalizer.as_ref().map(|n| n.count),
        iteration: ppo.iteration,
        env_steps: ppo.env_steps,
        policy_version: ppo.policy_version,
        extra,
    };
    let json =
        serde_json::to_string(&meta).map_err(|e| CheckpointError::Metadata(e.to_string()))?;
    let views = owned
        .iter()
        .map(|(n, dt, s, d)| Ok((n.as_str(), TensorView::new(*dt, s.clone(), d)?)))
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
    Ok(safetensors::serialize(
        views,
        Some(HashMap::from([(METADATA_KEY.to_string(), json)])),
    )?)
}

/// Save atomically (temporary file, fsync, rename).
pub fn save(
    path: impl AsRef<Path>,
    ppo: &Ppo,
    extra: serde_json::Value,
) -> Result<(), CheckpointError> {
    let bytes = to_bytes(ppo, extra)?;
    write_atomic_bytes(path.as_ref(), &bytes)?;
    tracing::info!(path = %path.as_ref().display(), iteration = ppo.iteration, "checkpoint saved");
    Ok(())
}

/// Rebuild a learner from bytes on `device`; returns it and the `extra` value.
pub fn from_bytes(
    bytes: &[u8],
    device: &Device,
) -> Result<(Ppo, serde_json::Value), CheckpointError> {
    let st = SafeTensors::deserialize(bytes)?;
    let (_, header) = SafeTensors::read_metadata(bytes)?;
    let json = header
        .metadata()
        .as_ref()
        .and_then(|m| m.get(METADATA_KEY))
        .ok_or_else(|| CheckpointError::Metadata(format!("no `{METADATA_KEY}` entry")))?;
    let meta: CheckpointMeta =
        serde_json::from_str(json).map_err(|e| CheckpointError::Metadata(e.to_string()))?;
    if meta.format_version != FORMAT_VERSION {
        return Err(CheckpointError::Metadata(format!(
            "unsupported format_version {}",
            meta.format_version
        )));
    }
    let mut ppo = Ppo::new_asymmetric(
        meta.num_obs,
        meta.num_actor_obs.unwrap_or(meta.num_obs),
        meta.num_actions,
        meta.config.clone(),
        device,
    )?;
    let f32_tensor = |name: &str, like: &Tensor| -> Result<Tensor, CheckpointError> {
        let t = st
            .tensor(name)
            .map_err(|_| CheckpointError::Tensor(name.to_string()))?;
        if t.dtype() != Dtype::F32 || t.shape() != like.dims() {
            return Err(CheckpointError::Tensor(name.to_string()));
        }
        let v: Vec<f32> = t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        Ok(Tensor::from_vec(v, like.dims(), device)?.to_dtype(like.dtype())?)
    };
    let steps = match &meta.adam_param_steps {
        Some(s) if s.len() != ppo.optimizer.params.len() => {
            return Err(CheckpointError::Metadata(format!(
                "adam_param_steps has {} entries for {} variables",
                s.len(),
                ppo.optimizer.params.len()
            )))
        }
        Some(s) => s.clone(),
        None => vec![meta.adam_step; ppo.optimizer.params.len()],
    };
    for (p, step) in ppo.optimizer.params.iter_mut().zip(steps) {
        p.step = step;
        p.var.set(&f32_tensor(&p.name, p.var.as_tensor())?)?;
        p.m = f32_tensor(&format!("adam.m.{}", p.name), &p.m)?;
        p.v = f32_tensor(&format!("adam.v.{}", p.name), &p.v)?;
    }
    ppo.optimizer.lr = meta.learning_rate;
    ppo.optimizer.step_t = meta.adam_step;
    ppo.rng = meta.rng.try_to_rng()?;
    ppo.iteration = meta.iteration;
    ppo.env_steps = meta.env_steps;
    ppo.policy_version = meta.policy_version;
    match (&mut ppo.normalizer, meta.normalizer_count) {
        (Some(n), Some(count)) => {
            let f64s = |name: &str| -> Result<Vec<f64>, CheckpointError> {
                let t = st
                    .tensor(name)
                    .map_err(|_| CheckpointError::Tensor(name.to_string()))?;
                if t.dtype() != Dtype::F64 || t.shape() != [meta.num_obs] {
                    return Err(CheckpointError::Tensor(name.to_string()));
                }
                Ok(t.data()
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
                    .collect())
            };
            *n = Normalizer {
                mean: f64s("obs_norm.mean")?,
                m2: f64s("obs_norm.m2")?,
                count,
                eps: meta.config.normalizer_eps,
            };
        }
        (None, None) => {}
        _ => {
            return Err(CheckpointError::Metadata(
                "normalizer state does not match obs_normalization".into(),
            ))
        }
    }
    Ok((ppo, meta.extra))
}

/// Load from a file.
pub fn load(
    path: impl AsRef<Path>,
    device: &Device,
) -> Result<(Ppo, serde_json::Value), CheckpointError> {
    let bytes = std::fs::read(path.as_ref())?;
    from_bytes(&bytes, device)
}

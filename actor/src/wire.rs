//! The one place where a rollout [`Chunk`] becomes a wire [`TrajectoryChunk`] and back.
//!
//! Mapping (T steps × N envs, flat index `t·N + n` on both sides):
//! - `obs`, `actions`, `log_probs`, `rewards`, `bootstrap_obs`: copied;
//! - `values`: zeros (the learner evaluates its own critic);
//! - flags: [`FLAG_TERMINATED`] / [`FLAG_TRUNCATED`] from `terminated` / `truncated`;
//! - time-outs: every truncated step sends its final observation (`timeout_index`,
//!   `timeout_obs`, sparse) — the dense `Chunk::timeout_obs` is zero elsewhere on decode;
//! - `reward_term_sums` = the chunk's [`MAX_TERMS`] weighted term sums, then
//!   [`EXTRA_STATS`] (Σ |vx error| of the episodes that finished in the chunk);
//! - finished episodes: returns and lengths; whether an episode fell is recovered from the
//!   flags (one terminated flag per fall), its vx error from the extra statistic. Episode
//!   env indices and per-episode term sums are not sent.
//! - `mu` and `sigma` are not sent: the learner recomputes the behaviour means with the
//!   exact policy version the header names and knows its std.

use crate::env::EpisodeInfo;
use crate::reward::MAX_TERMS;
use crate::rollout::Chunk;
use broker::msg::{TrajectoryChunk, FLAG_TERMINATED, FLAG_TRUNCATED};
use deploy::action::NUM_ACTIONS;
use thiserror::Error;

/// Statistics appended after the reward terms in `reward_term_sums`.
pub const EXTRA_STATS: [&str; 1] = ["stat/episode_vx_error_sum"];

/// Length of `reward_term_sums` this build sends.
pub const NUM_TERM_SUMS: usize = MAX_TERMS + EXTRA_STATS.len();

/// A decoded chunk that this learner cannot use (the codec already checked consistency).
#[derive(Debug, Error, PartialEq)]
pub enum WireError {
    /// Shape differs from what the run expects.
    #[error("chunk shape: {0}")]
    Shape(String),
}

/// The `reward_term_sums` names for a reward config's term names.
pub fn term_sum_names(terms: &[&str]) -> Vec<String> {
    (0..MAX_TERMS)
        .map(|k| {
            terms
                .get(k)
                .map_or(format!("unused_{k}"), |s| s.to_string())
        })
        .chain(EXTRA_STATS.iter().map(|s| s.to_string()))
        .collect()
}

/// Fill `out` from `c` (buffers reused).
pub fn chunk_to_wire(c: &Chunk, out: &mut TrajectoryChunk) {
    let m = c.len();
    let d = c.obs_dim;
    out.n_steps = c.num_steps as u32;
    out.n_envs = c.num_envs as u32;
    out.obs_dim = d as u32;
    out.act_dim = NUM_ACTIONS as u32;
    out.obs.clear();
    out.obs.extend_from_slice(&c.obs[..m * d]);
    out.actions.clear();
    out.actions.extend_from_slice(&c.actions[..m * NUM_ACTIONS]);
    out.log_probs.clear();
    out.log_probs.extend_from_slice(&c.log_probs[..m]);
    out.values.clear();
    out.values.resize(m, 0.0);
    out.rewards.clear();
    out.rewards.extend_from_slice(&c.rewards[..m]);
    out.reward_term_sums.clear();
    out.reward_term_sums
        .extend((0..MAX_TERMS).map(|k| c.term_sums.get(k).copied().unwrap_or(0.0) as f32));
    out.reward_term_sums
        .push(c.episodes.iter().map(|e| e.vx_error).sum::<f64>() as f32);
    out.flags.clear();
    out.timeout_index.clear();
    out.timeout_obs.clear();
    for i in 0..m {
        let mut f = 0u8;
        if c.terminated[i] != 0 {
            f |= FLAG_TERMINATED;
        }
        if c.truncated[i] != 0 {
            f |= FLAG_TRUNCATED;
            out.timeout_index.push(i as u32);
            out.timeout_obs
                .extend_from_slice(&c.timeout_obs[i * d..(i + 1) * d]);
        }
        out.flags.push(f);
    }
    out.bootstrap_obs.clear();
    out.bootstrap_obs.extend_from_slice(&c.bootstrap_obs);
    out.episode_returns.clear();
    out.episode_lengths.clear();
    for e in &c.episodes {
        out.episode_returns.push(e.ret as f32);
        out.episode_lengths
            .push(e.len.clamp(1, u32::MAX as u64) as u32);
    }
}

/// A [`Chunk`] from a decoded wire chunk of policy version `policy_version`; `mu` and
/// `sigma` are left empty. Refuses chunks whose action dimension is not 12.
pub fn wire_to_chunk(w: &TrajectoryChunk, policy_version: u64) -> Result<Chunk, WireError> {
    if w.act_dim as usize != NUM_ACTIONS {
        return Err(WireError::Shape(format!(
            "act_dim {} ≠ {NUM_ACTIONS}",
            w.act_dim
        )));
    }
    let (t, n, d) = (w.n_steps as usize, w.n_envs as usize, w.obs_dim as usize);
    let m = t * n;
    let mut timeout_obs = vec![0.0; m * d];
    for (k, &ix) in w.timeout_index.iter().enumerate() {
        let ix = ix as usize;
        timeout_obs[ix * d..(ix + 1) * d].copy_from_slice(&w.timeout_obs[k * d..(k + 1) * d]);
    }
    let falls = w.flags.iter().filter(|f| *f & FLAG_TERMINATED != 0).count();
    let ne = w.episode_returns.len();
    let vx_sum = w.reward_term_sums.get(MAX_TERMS).copied().unwrap_or(0.0) as f64;
    let episodes = w
        .episode_returns
        .iter()
        .zip(&w.episode_lengths)
        .enumerate()
        .map(|(i, (r, l))| EpisodeInfo {
            env: 0,
            ret: *r as f64,
            len: *l as u64,
            terms: [0.0; MAX_TERMS],
            vx_error: if ne > 0 { vx_sum / ne as f64 } else { 0.0 },
            terminated: i < falls,
        })
        .collect();
    Ok(Chunk {
        num_steps: t,
        num_envs: n,
        obs_dim: d,
        policy_version,
        obs: w.obs.clone(),
        actions: w.actions.clone(),
        mu: Vec::new(),
        sigma: Vec::new(),
        log_probs: w.log_probs.clone(),
        rewards: w.rewards.clone(),
        terminated: w.flags.iter().map(|f| f & FLAG_TERMINATED).collect(),
        truncated: w
            .flags
            .iter()
            .map(|f| u8::from(f & FLAG_TRUNCATED != 0))
            .collect(),
        timeout_obs,
        bootstrap_obs: w.bootstrap_obs.clone(),
        episodes,
        term_sums: (0..MAX_TERMS)
            .map(|k| w.reward_term_sums.get(k).copied().unwrap_or(0.0) as f64)
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use broker::msg::{Codec, Limits, Meta, Payload};

    fn sample_chunk() -> Chunk {
        let (t, n, d) = (3, 2, 5);
        let m = t * n;
        let mut c = Chunk {
            num_steps: t,
            num_envs: n,
            obs_dim: d,
            policy_version: 4,
            obs: (0..m * d).map(|i| i as f32 * 0.1).collect(),
            actions: (0..m * NUM_ACTIONS).map(|i| i as f32 * -0.01).collect(),
            mu: vec![0.0; m * NUM_ACTIONS],
            sigma: vec![1.0; NUM_ACTIONS],
            log_probs: vec![-3.0; m],
            rewards: (0..m).map(|i| i as f32).collect(),
            terminated: vec![0; m],
            truncated: vec![0; m],
            timeout_obs: vec![0.0; m * d],
            bootstrap_obs: vec![0.5; n * d],
            episodes: vec![],
            term_sums: (0..MAX_TERMS).map(|k| k as f64).collect(),
        };
        c.terminated[1] = 1;
        c.truncated[4] = 1;
        for x in &mut c.timeout_obs[4 * d..5 * d] {
            *x = 7.0;
        }
        for (i, term) in [(0usize, true), (1, false)] {
            c.episodes.push(EpisodeInfo {
                env: i,
                ret: 2.5,
                len: 10,
                terms: [0.0; MAX_TERMS],
                vx_error: 0.2,
                terminated: term,
            });
        }
        c
    }

    #[test]
    fn round_trip_through_the_codec_keeps_what_the_learner_uses() {
        let c = sample_chunk();
        let mut w = TrajectoryChunk::default();
        chunk_to_wire(&c, &mut w);
        assert_eq!(w.reward_term_sums.len(), NUM_TERM_SUMS);
        w.validate(&Limits::default()).unwrap();
        let codec = Codec::new("r", Limits::default());
        let bytes = codec.encode_to_vec(&Meta::default(), &w).unwrap();
        let (_, w2) = codec.decode_as::<TrajectoryChunk>(&bytes).unwrap();
        let back = wire_to_chunk(&w2, 4).unwrap();
        assert_eq!(back.obs, c.obs);
        assert_eq!(back.actions, c.actions);
        assert_eq!(back.log_probs, c.log_probs);
        assert_eq!(back.rewards, c.rewards);
        assert_eq!(back.terminated, c.terminated);
        assert_eq!(back.truncated, c.truncated);
        assert_eq!(back.timeout_obs, c.timeout_obs);
        assert_eq!(back.bootstrap_obs, c.bootstrap_obs);
        assert_eq!(back.term_sums, c.term_sums);
        assert_eq!(back.episodes.len(), 2);
        assert_eq!(back.episodes.iter().filter(|e| e.terminated).count(), 1);
        assert!((back.episodes[0].vx_error - 0.2).abs() < 1e-6);
        let mut bad = w2.clone();
        bad.act_dim = 11;
        assert!(wire_to_chunk(&bad, 0).is_err());
    }
}

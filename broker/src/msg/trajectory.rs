//! The [`TrajectoryChunk`] payload: `T` steps of `N` environments from one actor, with its
//! shape arithmetic and content checks.

use super::bytes::{check_finite, put_f32s, put_u32, put_u32s};
use super::reject::bad_shape;
use super::{DecodeError, Kind, Limits, Payload, Reader};

/// Bit 0 of a trajectory flag byte: the episode ended in a terminal state (no bootstrap).
pub const FLAG_TERMINATED: u8 = 1;
/// Bit 1 of a trajectory flag byte: the episode was cut by a time limit (bootstrap from the
/// observation in `timeout_obs` if present).
pub const FLAG_TRUNCATED: u8 = 2;
const FLAG_MASK: u8 = FLAG_TERMINATED | FLAG_TRUNCATED;

/// `T` steps of `N` environments from one actor, plus what the learner needs to bootstrap.
///
/// Arrays are time-major: element `(t, n)` (and its `d`-th component) is at flat index
/// `(t·N + n)·dim + d`. Checks on both encode and decode:
/// - `1 ≤ T ≤ max_steps`, `1 ≤ N ≤ max_envs`, `1 ≤ obs_dim ≤ max_obs_dim`,
///   `1 ≤ act_dim ≤ max_act_dim`, `R ≤ max_reward_terms`; every array has its exact length;
/// - every f32 is finite;
/// - `flags[i]` uses only [`FLAG_TERMINATED`] and [`FLAG_TRUNCATED`];
/// - `timeout_index` is strictly increasing, `< T·N`, and every listed step has the truncated
///   flag. `timeout_obs[k]` is the observation *after* step `timeout_index[k]` (the last state
///   before the auto-reset) for bootstrapping `V(s')` at time-outs. It is optional per step: an
///   actor may send none (`K = 0`) and the learner then falls back to its approximation;
/// - at most `T·N` finished episodes; `episode_lengths[i] ≥ 1`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrajectoryChunk {
    /// T.
    pub n_steps: u32,
    /// N.
    pub n_envs: u32,
    /// Observation dimension.
    pub obs_dim: u32,
    /// Action dimension.
    pub act_dim: u32,
    /// Observations fed to the policy at each step, `[T·N·obs_dim]`.
    pub obs: Vec<f32>,
    /// Actions taken (pre-clip samples), `[T·N·act_dim]`.
    pub actions: Vec<f32>,
    /// Behaviour log-probabilities, `[T·N]`.
    pub log_probs: Vec<f32>,
    /// Value estimates at each step, `[T·N]` (may be zeros if the learner recomputes).
    pub values: Vec<f32>,
    /// Rewards, `[T·N]`.
    pub rewards: Vec<f32>,
    /// Optional per-term reward sums over the chunk, `[R]` (R = 0: absent); names come from the run spec.
    pub reward_term_sums: Vec<f32>,
    /// Per step flags, `[T·N]`.
    pub flags: Vec<u8>,
    /// Observation after the last step, `[N·obs_dim]`.
    pub bootstrap_obs: Vec<f32>,
    /// Flat step indices `t·N + n` that timed out and carry a final observation, `[K]`.
    pub timeout_index: Vec<u32>,
    /// Final observations for those steps, `[K·obs_dim]`.
    pub timeout_obs: Vec<f32>,
    /// Undiscounted returns of the episodes that finished in this chunk, `[E]`.
    pub episode_returns: Vec<f32>,
    /// Their lengths in steps, `[E]`.
    pub episode_lengths: Vec<u32>,
}

/// Checked `a·b` for shape arithmetic.
fn mul(field: &'static str, a: usize, b: usize) -> Result<usize, DecodeError> {
    a.checked_mul(b)
        .ok_or_else(|| bad_shape(field, format!("{a}·{b} overflows")))
}

struct ChunkDims {
    tn: usize,
    obs: usize,
    act: usize,
    n_obs: usize,
    r: usize,
    k: usize,
    e: usize,
}

impl ChunkDims {
    #[allow(clippy::too_many_arguments)]
    fn check(
        l: &Limits,
        t: u32,
        n: u32,
        obs: u32,
        act: u32,
        r: u32,
        k: u32,
        e: u32,
    ) -> Result<ChunkDims, DecodeError> {
        let dim = |field, v: u32, max: u32| {
            if v == 0 || v > max {
                Err(bad_shape(field, format!("{v} not in 1..={max}")))
            } else {
                Ok(v as usize)
            }
        };
        let t = dim("chunk.n_steps", t, l.max_steps)?;
        let n = dim("chunk.n_envs", n, l.max_envs)?;
        let obs = dim("chunk.obs_dim", obs, l.max_obs_dim)?;
        let act = dim("chunk.act_dim", act, l.max_act_dim)?;
        if r > l.max_reward_terms {
            return Err(bad_shape(
                "chunk.reward_terms",
                format!("{r} > {}", l.max_reward_terms),
            ));
        }
        let tn = mul("chunk.T·N", t, n)?;
        let (k, e) = (k as usize, e as usize);
        if k > tn {
            return Err(bad_shape("chunk.timeouts", format!("{k} > T·N = {tn}")));
        }
        if e > tn {
            return Err(bad_shape("chunk.episodes", format!("{e} > T·N = {tn}")));
        }
        Ok(ChunkDims {
            tn,
            obs,
            act,
            n_obs: n,
            r: r as usize,
            k,
            e,
        })
    }

    /// Exact payload bytes for these dims (all arithmetic checked).
    fn payload_len(&self) -> Result<usize, DecodeError> {
        let f = "chunk.length";
        // (element count, element size) of every section after the seven u32 counts.
        let sections = [
            (mul(f, self.tn, self.obs)?, 4),
            (mul(f, self.tn, self.act)?, 4),
            (mul(f, self.tn, 3)?, 4),
            (self.r, 4),
            (self.tn, 1),
            (mul(f, self.n_obs, self.obs)?, 4),
            (self.k, 4),
            (mul(f, self.k, self.obs)?, 4),
            (self.e, 4),
            (self.e, 4),
        ];
        let mut total = 7 * 4usize;
        for (count, size) in sections {
            total = total
                .checked_add(mul(f, count, size)?)
                .ok_or_else(|| bad_shape(f, "overflow"))?;
        }
        Ok(total)
    }
}

impl TrajectoryChunk {
    fn dims(&self, l: &Limits) -> Result<ChunkDims, DecodeError> {
        let as_u32 = |field, v: usize| {
            u32::try_from(v).map_err(|_| bad_shape(field, format!("{v} entries")))
        };
        ChunkDims::check(
            l,
            self.n_steps,
            self.n_envs,
            self.obs_dim,
            self.act_dim,
            as_u32("chunk.reward_terms", self.reward_term_sums.len())?,
            as_u32("chunk.timeouts", self.timeout_index.len())?,
            as_u32("chunk.episodes", self.episode_returns.len())?,
        )
    }

    fn check_contents(&self, d: &ChunkDims) -> Result<(), DecodeError> {
        let len = |field: &'static str, got: usize, expected: usize| {
            if got == expected {
                Ok(())
            } else {
                Err(bad_shape(
                    field,
                    format!("length {got}, expected {expected}"),
                ))
            }
        };
        len("obs", self.obs.len(), d.tn * d.obs)?;
        len("actions", self.actions.len(), d.tn * d.act)?;
        len("log_probs", self.log_probs.len(), d.tn)?;
        len("values", self.values.len(), d.tn)?;
        len("rewards", self.rewards.len(), d.tn)?;
        len("flags", self.flags.len(), d.tn)?;
        len("bootstrap_obs", self.bootstrap_obs.len(), d.n_obs * d.obs)?;
        len("timeout_obs", self.timeout_obs.len(), d.k * d.obs)?;
        len("episode_lengths", self.episode_lengths.len(), d.e)?;
        for (field, xs) in [
            ("obs", &self.obs),
            ("actions", &self.actions),
            ("log_probs", &self.log_probs),
            ("values", &self.values),
            ("rewards", &self.rewards),
            ("reward_term_sums", &self.reward_term_sums),
            ("bootstrap_obs", &self.bootstrap_obs),
            ("timeout_obs", &self.timeout_obs),
            ("episode_returns", &self.episode_returns),
        ] {
            check_finite(field, xs)?;
        }
        if let Some(i) = self.flags.iter().position(|f| f & !FLAG_MASK != 0) {
            return Err(bad_shape(
                "flags",
                format!("unknown bits {:#04x} at {i}", self.flags[i]),
            ));
        }
        let mut prev: Option<u32> = None;
        for &ix in &self.timeout_index {
            let flag = self.flags.get(ix as usize).copied();
            if prev.is_some_and(|p| ix <= p) {
                return Err(bad_shape("timeout_index", "not strictly increasing"));
            }
            match flag {
                None => return Err(bad_shape("timeout_index", format!("{ix} ≥ T·N = {}", d.tn))),
                Some(f) if f & FLAG_TRUNCATED == 0 => {
                    return Err(bad_shape(
                        "timeout_index",
                        format!("step {ix} is not flagged truncated"),
                    ))
                }
                Some(_) => {}
            }
            prev = Some(ix);
        }
        if let Some(i) = self.episode_lengths.iter().position(|&l| l == 0) {
            return Err(bad_shape("episode_lengths", format!("zero length at {i}")));
        }
        Ok(())
    }
}

impl Payload for TrajectoryChunk {
    const KIND: Kind = Kind::TrajectoryChunk;
    fn encoded_len(&self) -> usize {
        7 * 4
            + 4 * (self.obs.len()
                + self.actions.len()
                + self.log_probs.len()
                + self.values.len()
                + self.rewards.len()
                + self.reward_term_sums.len()
                + self.bootstrap_obs.len()
                + self.timeout_index.len()
                + self.timeout_obs.len()
                + self.episode_returns.len()
                + self.episode_lengths.len())
            + self.flags.len()
    }
    fn validate(&self, limits: &Limits) -> Result<(), DecodeError> {
        let d = self.dims(limits)?;
        // Proves every shape product fits in usize (limits are user-configurable).
        d.payload_len()?;
        self.check_contents(&d)
    }
    fn write(&self, out: &mut Vec<u8>) {
        for x in [
            self.n_steps,
            self.n_envs,
            self.obs_dim,
            self.act_dim,
            self.reward_term_sums.len() as u32,
            self.timeout_index.len() as u32,
            self.episode_returns.len() as u32,
        ] {
            put_u32(out, x);
        }
        put_f32s(out, &self.obs);
        put_f32s(out, &self.actions);
        put_f32s(out, &self.log_probs);
        put_f32s(out, &self.values);
        put_f32s(out, &self.rewards);
        put_f32s(out, &self.reward_term_sums);
        out.extend_from_slice(&self.flags);
        put_f32s(out, &self.bootstrap_obs);
        put_u32s(out, &self.timeout_index);
        put_f32s(out, &self.timeout_obs);
        put_f32s(out, &self.episode_returns);
        put_u32s(out, &self.episode_lengths);
    }
    fn read(r: &mut Reader<'_>, limits: &Limits) -> Result<Self, DecodeError> {
        let t = r.u32("chunk.n_steps")?;
        let n = r.u32("chunk.n_envs")?;
        let obs = r.u32("chunk.obs_dim")?;
        let act = r.u32("chunk.act_dim")?;
        let nr = r.u32("chunk.reward_terms")?;
        let k = r.u32("chunk.timeouts")?;
        let e = r.u32("chunk.episodes")?;
        let d = ChunkDims::check(limits, t, n, obs, act, nr, k, e)?;
        // The counts fix the exact payload length: check it before allocating anything.
        let expected = d.payload_len()?;
        let have = r.remaining() + 7 * 4;
        if have != expected {
            return Err(bad_shape(
                "chunk.length",
                format!("payload is {have} bytes, shape needs {expected}"),
            ));
        }
        let c = TrajectoryChunk {
            n_steps: t,
            n_envs: n,
            obs_dim: obs,
            act_dim: act,
            obs: r.f32s("obs", d.tn * d.obs)?,
            actions: r.f32s("actions", d.tn * d.act)?,
            log_probs: r.f32s("log_probs", d.tn)?,
            values: r.f32s("values", d.tn)?,
            rewards: r.f32s("rewards", d.tn)?,
            reward_term_sums: r.f32s("reward_term_sums", d.r)?,
            flags: r.take("flags", d.tn)?.to_vec(),
            bootstrap_obs: r.f32s("bootstrap_obs", d.n_obs * d.obs)?,
            timeout_index: r.u32s("timeout_index", d.k)?,
            timeout_obs: r.f32s("timeout_obs", d.k * d.obs)?,
            episode_returns: r.f32s("episode_returns", d.e)?,
            episode_lengths: r.u32s("episode_lengths", d.e)?,
        };
        c.check_contents(&d)?;
        Ok(c)
    }
}

//! The learner's inbox: the trajectory subscriber and the liveliness subscriber write into
//! one shared state (members, pending chunks, accounting); the training loop takes
//! batches of whole chunks out of it.

use crate::metrics::IterationMetrics;
use broker::msg::{Codec, RejectCounters, RejectSnapshot, SeqFilter, TrajectoryChunk};
use broker::RunKeys;
use deploy::action::NUM_ACTIONS;
use serde::Serialize;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use zenoh::sample::SampleKind;

/// Trajectory accounting (see the module doc for the identity).
#[derive(Debug, Clone, Default, Serialize, PartialEq, Eq)]
pub struct Counters {
    /// Samples that reached the trajectory subscriber.
    pub received: u64,
    /// Used in a batch.
    pub consumed: u64,
    /// Older than `max_policy_lag`.
    pub dropped_stale: u64,
    /// Malformed or unusable.
    pub rejected: u64,
    /// From a dead / unknown / superseded incarnation.
    pub discarded_dead: u64,
    /// Waiting in the buffer.
    pub pending: u64,
    /// Credits given back after `credit_timeout` (chunks presumed lost in flight).
    pub credits_reclaimed: u64,
    /// Largest policy lag of a consumed chunk.
    pub max_consumed_lag: u64,
    /// Σ lag of consumed chunks (mean = / consumed).
    pub sum_consumed_lag: u64,
}

impl Counters {
    /// Whether the accounting identity holds.
    pub fn balanced(&self) -> bool {
        self.received
            == self.consumed
                + self.dropped_stale
                + self.rejected
                + self.discarded_dead
                + self.pending
    }
}

/// A live actor incarnation (state kept after it dies, so a revived session of the same
/// incarnation continues its cumulative grant).
#[derive(Debug, Clone)]
pub(super) struct Member {
    pub(super) arrived: u64,
    pub(super) in_pending: u64,
    pub(super) reclaimed: u64,
    pub(super) sent_grant: u64,
    pub(super) last_sent: Option<Instant>,
    pub(super) last_arrival: Instant,
    /// Environments in this incarnation's last chunk (None before its first).
    pub(super) chunk_envs: Option<u32>,
}

impl Member {
    pub(super) fn new() -> Self {
        Self {
            arrived: 0,
            in_pending: 0,
            reclaimed: 0,
            sent_grant: 0,
            last_sent: None,
            last_arrival: Instant::now(),
            chunk_envs: None,
        }
    }
    pub(super) fn grant(&self, window: u64) -> u64 {
        self.arrived - self.in_pending + self.reclaimed + window
    }
    /// Credits granted whose chunk has not arrived (nor been reclaimed).
    pub(super) fn inflight(&self) -> u64 {
        self.sent_grant
            .saturating_sub(self.arrived + self.reclaimed)
    }
}

pub(super) struct Pending {
    pub(super) actor: u32,
    pub(super) incarnation: u64,
    pub(super) version: u64,
    pub(super) chunk: TrajectoryChunk,
}

pub(super) struct State {
    pub(super) live: HashMap<u32, u64>,
    pub(super) members: HashMap<(u32, u64), Member>,
    pub(super) pending: VecDeque<Pending>,
    pub(super) counters: Counters,
    pub(super) seq: SeqFilter,
    pub(super) version: u64,
    pub(super) oldest_known_version: u64,
    /// Synchronous schedule: the learner took a batch and has not yet published the
    /// version it trains from it; credits are held meanwhile.
    pub(super) updating: bool,
}

pub(super) struct Shared {
    pub(super) state: Mutex<State>,
    pub(super) cv: Condvar,
    pub(super) rejects: RejectCounters,
}

pub(super) fn lock(s: &Shared) -> MutexGuard<'_, State> {
    s.state.lock().unwrap_or_else(|e| e.into_inner())
}

/// The dimensions a chunk must have in this run.
#[derive(Debug, Clone, Copy)]
pub(super) struct Expect {
    pub(super) steps: u32,
    pub(super) obs_dim: u32,
    pub(super) max_envs: u32,
    pub(super) max_lag: u64,
}

impl State {
    pub(super) fn member_mut(&mut self, id: u32, inc: u64) -> Option<&mut Member> {
        self.members.get_mut(&(id, inc))
    }

    pub(super) fn discard_pending_of(&mut self, id: u32, inc: u64) {
        let before = self.pending.len();
        self.pending
            .retain(|p| !(p.actor == id && p.incarnation == inc));
        let n = (before - self.pending.len()) as u64;
        self.counters.discarded_dead += n;
        self.counters.pending -= n;
        if let Some(m) = self.member_mut(id, inc) {
            m.in_pending -= n;
        }
    }

    /// Drop buffered chunks that became too old.
    pub(super) fn purge_stale(&mut self, max_lag: u64) {
        let v = self.version;
        let mut dropped: Vec<(u32, u64)> = Vec::new();
        self.pending.retain(|p| {
            let keep = v.saturating_sub(p.version) <= max_lag;
            if !keep {
                dropped.push((p.actor, p.incarnation));
            }
            keep
        });
        for (id, inc) in dropped {
            self.counters.dropped_stale += 1;
            self.counters.pending -= 1;
            if let Some(m) = self.member_mut(id, inc) {
                m.in_pending -= 1;
            }
        }
    }
}

pub(super) fn on_trajectory(
    shared: &Shared,
    keys: &RunKeys,
    codec: &Codec,
    exp: Expect,
    sample: &zenoh::sample::Sample,
) {
    let bytes = sample.payload().to_bytes();
    let key_id = keys.parse_traj(sample.key_expr().as_str());
    let decoded = codec.decode_as_counted::<TrajectoryChunk>(&bytes, &shared.rejects);
    let mut st = lock(shared);
    st.counters.received += 1;
    let (h, chunk) = match (key_id, decoded) {
        (Some(id), Ok((h, c))) if h.sender == id => (h, c),
        (_, Ok(_)) | (None, Err(_)) => {
            st.counters.rejected += 1;
            return;
        }
        (Some(_), Err(_)) => {
            st.counters.rejected += 1;
            return;
        }
    };
    if let Err(e) = st.seq.check(&h) {
        shared.rejects.record(&e);
        st.counters.rejected += 1;
        return;
    }
    let (id, inc) = (h.sender, h.incarnation);
    if st.live.get(&id) != Some(&inc) {
        st.counters.discarded_dead += 1;
        return;
    }
    let version = st.version;
    let oldest = st.oldest_known_version;
    let Some(m) = st.member_mut(id, inc) else {
        // Live members always have state; treat the impossible case as unknown.
        st.counters.discarded_dead += 1;
        return;
    };
    m.arrived += 1;
    m.last_arrival = Instant::now();
    m.chunk_envs = Some(chunk.n_envs);
    let shape_ok = chunk.n_steps == exp.steps
        && chunk.obs_dim == exp.obs_dim
        && chunk.act_dim as usize == NUM_ACTIONS
        && chunk.n_envs <= exp.max_envs;
    if !shape_ok || h.policy_version > version || h.policy_version < oldest {
        // Wrong shape, or a version this learner incarnation cannot reproduce μ for.
        if shape_ok && h.policy_version < oldest {
            st.counters.dropped_stale += 1;
        } else {
            tracing::debug!(id, version = h.policy_version, "unusable chunk");
            st.counters.rejected += 1;
        }
        return;
    }
    if version - h.policy_version > exp.max_lag {
        st.counters.dropped_stale += 1;
        return;
    }
    m.in_pending += 1;
    st.counters.pending += 1;
    st.pending.push_back(Pending {
        actor: id,
        incarnation: inc,
        version: h.policy_version,
        chunk,
    });
    drop(st);
    shared.cv.notify_all();
}

pub(super) fn on_liveliness(shared: &Shared, keys: &RunKeys, sample: &zenoh::sample::Sample) {
    let Some((id, inc)) = keys.parse_alive_actor(sample.key_expr().as_str()) else {
        return;
    };
    let mut st = lock(shared);
    match sample.kind() {
        SampleKind::Put => {
            if let Some(old) = st.live.insert(id, inc) {
                if old != inc {
                    tracing::info!(
                        id,
                        old = format!("{old:016x}"),
                        new = format!("{inc:016x}"),
                        "actor restarted: new incarnation supersedes the old"
                    );
                    st.discard_pending_of(id, old);
                    st.seq.forget(id, old);
                }
            }
            st.members.entry((id, inc)).or_insert_with(Member::new);
            tracing::info!(id, incarnation = format!("{inc:016x}"), "actor alive");
        }
        SampleKind::Delete => {
            if st.live.get(&id) == Some(&inc) {
                st.live.remove(&id);
            }
            st.discard_pending_of(id, inc);
            tracing::info!(id, incarnation = format!("{inc:016x}"), "actor gone");
        }
    }
    // Keep the state of at most 64 dead incarnations.
    if st.members.len() > 64 + st.live.len() {
        let live: Vec<(u32, u64)> = st.live.iter().map(|(a, b)| (*a, *b)).collect();
        let mut dead: Vec<((u32, u64), Instant)> = st
            .members
            .iter()
            .filter(|(k, _)| !live.contains(k))
            .map(|(k, m)| (*k, m.last_arrival))
            .collect();
        dead.sort_by_key(|(_, t)| *t);
        for (k, _) in dead.iter().take(dead.len().saturating_sub(64)) {
            st.members.remove(k);
        }
    }
    drop(st);
    shared.cv.notify_all();
}

/// Status file written (atomically) after every iteration: `out_dir/cluster_status.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Status {
    /// Learner incarnation.
    pub learner_incarnation: String,
    /// Updates done.
    pub iteration: u64,
    /// Current policy version.
    pub policy_version: u64,
    /// Live actors: id → incarnation (hex).
    pub live_actors: BTreeMap<u32, String>,
    /// Trajectory accounting.
    pub counters: Counters,
    /// Decode rejections by reason.
    pub rejects: RejectSnapshot,
    /// Done (final policy written).
    pub finished: bool,
}

/// Outcome of [`super::serve()`].
#[derive(Debug, Clone)]
pub struct ServeOutcome {
    /// Final policy file.
    pub policy_path: PathBuf,
    /// Metrics of every iteration of this process.
    pub history: Vec<IterationMetrics>,
    /// Final status.
    pub status: Status,
    /// Seconds.
    pub wall_s: f64,
    /// The run reached its budget and `policy/final` was published (false: stopped by a
    /// signal; the policy file says `"final": false`).
    pub complete: bool,
}

/// Wait until the pending chunks hold at least `num_envs` environments, then take the
/// smallest run of whole chunks (arrival order) that does, counting them consumed; `None`
/// when `stop` is set first. With `sync` the state is marked `updating` (credits held
/// until the next publish). While waiting, `on_wait(state, pending_envs)` runs at least
/// every 200 ms (status file, log line).
pub(super) fn take_batch(
    shared: &Shared,
    num_envs: usize,
    max_policy_lag: u64,
    sync: bool,
    stop: &AtomicBool,
    mut on_wait: impl FnMut(&State, usize),
) -> Option<Vec<Pending>> {
    let mut st = lock(shared);
    loop {
        st.purge_stale(max_policy_lag);
        let cols: usize = st.pending.iter().map(|p| p.chunk.n_envs as usize).sum();
        if cols >= num_envs {
            let mut got = Vec::new();
            let mut n = 0usize;
            while n < num_envs {
                let Some(p) = st.pending.pop_front() else {
                    break;
                };
                n += p.chunk.n_envs as usize;
                st.counters.pending -= 1;
                st.counters.consumed += 1;
                let lag = st.version - p.version;
                st.counters.max_consumed_lag = st.counters.max_consumed_lag.max(lag);
                st.counters.sum_consumed_lag += lag;
                if let Some(m) = st.member_mut(p.actor, p.incarnation) {
                    m.in_pending -= 1;
                }
                got.push(p);
            }
            st.updating = sync;
            return Some(got);
        }
        if stop.load(Ordering::Relaxed) {
            return None;
        }
        on_wait(&st, cols);
        st = shared
            .cv
            .wait_timeout(st, Duration::from_millis(200))
            .unwrap_or_else(|e| e.into_inner())
            .0;
    }
}

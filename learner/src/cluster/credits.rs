//! Credits: a thread that re-evaluates every live actor's cumulative grant every 100 ms
//! and re-sends it every second (see the module doc of [`super`] for the rules), and the
//! synchronous schedule's top-up ([`sync_top_up`]).

use super::inbox::{lock, Shared};
use broker::msg::{Codec, Credit, Outbox};
use broker::session;
use broker::RunKeys;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How grants grow.
#[derive(Debug, Clone, Copy)]
pub(super) enum CreditRule {
    /// `grant = processed + reclaimed + window` ([`super::Schedule::Overlap`]).
    Window(u64),
    /// [`super::Schedule::Sync`]: held while the learner updates; otherwise topped up
    /// ([`sync_top_up`]) until one batch of `num_envs` environments is pending or in
    /// flight, an actor that has sent nothing yet counting `default_chunk_envs`.
    Sync {
        num_envs: usize,
        default_chunk_envs: u32,
    },
}

/// The synchronous schedule's top-up: credits to add, one at a time to the actor with
/// the fewest in flight (ties: the first), until the environments pending plus those in
/// flight (`inflight × chunk_envs` per actor) reach `num_envs`. `actors` is
/// `(inflight, chunk_envs)` per live actor; the result has one count per actor.
pub(crate) fn sync_top_up(num_envs: usize, pending_envs: usize, actors: &[(u64, u32)]) -> Vec<u64> {
    let mut add = vec![0u64; actors.len()];
    let mut have = pending_envs as u64
        + actors
            .iter()
            .map(|&(inflight, envs)| inflight * u64::from(envs))
            .sum::<u64>();
    if actors.iter().all(|&(_, envs)| envs == 0) {
        return add;
    }
    while have < num_envs as u64 {
        let Some(k) = (0..actors.len())
            .filter(|&k| actors[k].1 > 0)
            .min_by_key(|&k| (actors[k].0 + add[k], k))
        else {
            break;
        };
        add[k] += 1;
        have += u64::from(actors[k].1);
    }
    add
}

#[allow(clippy::too_many_arguments)]
pub(super) fn credit_loop(
    shared: &Shared,
    keys: &RunKeys,
    codec: &Codec,
    session: &zenoh::Session,
    rt: &tokio::runtime::Runtime,
    incarnation: u64,
    rule: CreditRule,
    timeout: Duration,
    stop: &AtomicBool,
    mut publishers: HashMap<u32, zenoh::pubsub::Publisher<'static>>,
) {
    let mut outbox = Outbox::new(codec.clone(), 0, incarnation);
    while !stop.load(Ordering::Relaxed) {
        let mut sends: Vec<(u32, Credit, u64)> = Vec::new();
        {
            let mut st = lock(shared);
            let version = st.version;
            let mut live: Vec<(u32, u64)> = st.live.iter().map(|(a, b)| (*a, *b)).collect();
            live.sort_unstable();
            let mut reclaimed = 0;
            // Sync: the credits to add per live actor (none while the learner updates).
            let top_up: HashMap<u32, u64> = match rule {
                CreditRule::Sync {
                    num_envs,
                    default_chunk_envs,
                } if !st.updating => {
                    let pending_envs: usize =
                        st.pending.iter().map(|p| p.chunk.n_envs as usize).sum();
                    let actors: Vec<(u64, u32)> = live
                        .iter()
                        .map(|&(id, inc)| {
                            st.members.get(&(id, inc)).map_or((0, 0), |m| {
                                (m.inflight(), m.chunk_envs.unwrap_or(default_chunk_envs))
                            })
                        })
                        .collect();
                    let add = sync_top_up(num_envs, pending_envs, &actors);
                    live.iter().map(|l| l.0).zip(add).collect()
                }
                _ => HashMap::new(),
            };
            for (id, inc) in live {
                let Some(m) = st.member_mut(id, inc) else {
                    continue;
                };
                let inflight = m.sent_grant.saturating_sub(m.arrived + m.reclaimed);
                if inflight > 0 && m.in_pending == 0 && m.last_arrival.elapsed() > timeout {
                    tracing::warn!(id, inflight, "no chunk for too long: reclaiming credits");
                    m.reclaimed += inflight;
                    m.last_arrival = Instant::now();
                    reclaimed += inflight;
                }
                let grant = match rule {
                    CreditRule::Window(window) => m.grant(window),
                    CreditRule::Sync { .. } => m.sent_grant + top_up.get(&id).copied().unwrap_or(0),
                };
                let due = m
                    .last_sent
                    .is_none_or(|t| t.elapsed() > Duration::from_secs(1));
                if grant != m.sent_grant || due {
                    if grant > m.sent_grant && m.inflight() == 0 {
                        // The reclaim timeout counts from the first credit of an idle
                        // actor, not from its last chunk before the wait.
                        m.last_arrival = Instant::now();
                    }
                    m.sent_grant = grant;
                    m.last_sent = Some(Instant::now());
                    sends.push((
                        id,
                        Credit {
                            actor_id: id,
                            grant,
                            learner_incarnation: incarnation,
                        },
                        version,
                    ));
                }
            }
            st.counters.credits_reclaimed += reclaimed;
        }
        for (id, credit, version) in sends {
            if let std::collections::hash_map::Entry::Vacant(e) = publishers.entry(id) {
                match rt.block_on(session::credit_publisher(session, keys.credit(id))) {
                    Ok(p) => {
                        e.insert(p);
                    }
                    Err(err) => {
                        tracing::warn!(error = %err, "credit publisher");
                        continue;
                    }
                }
            }
            if let (Some(p), Ok(bytes)) =
                (publishers.get(&id), outbox.encode_to_vec(version, &credit))
            {
                if let Err(e) = p.put(bytes).wait() {
                    tracing::debug!(error = %e, "credit put failed");
                }
            }
        }
        let st = lock(shared);
        let _ = shared
            .cv
            .wait_timeout(st, Duration::from_millis(100))
            .unwrap_or_else(|e| e.into_inner());
    }
}

#[cfg(test)]
mod tests {
    use super::sync_top_up;

    #[test]
    fn top_up_fills_one_batch_evenly() {
        // Two idle actors of 256 envs, a batch of 512: one credit each.
        assert_eq!(sync_top_up(512, 0, &[(0, 256), (0, 256)]), vec![1, 1]);
        // One actor already has a chunk in flight: the other gets the credit.
        assert_eq!(sync_top_up(512, 0, &[(1, 256), (0, 256)]), vec![0, 1]);
        // Enough pending or in flight: nothing.
        assert_eq!(sync_top_up(512, 512, &[(0, 256), (0, 256)]), vec![0, 0]);
        assert_eq!(sync_top_up(512, 256, &[(1, 256), (0, 256)]), vec![0, 0]);
        // One actor left: it gets the whole batch.
        assert_eq!(sync_top_up(512, 0, &[(0, 256)]), vec![2]);
        // Uneven chunks, 100 + 300 envs for 512: alternating until covered (800).
        assert_eq!(sync_top_up(512, 0, &[(0, 100), (0, 300)]), vec![2, 2]);
        // No actor that can send anything: no credits, no loop.
        assert_eq!(sync_top_up(512, 0, &[(0, 0)]), vec![0]);
        assert!(sync_top_up(512, 0, &[]).is_empty());
    }
}

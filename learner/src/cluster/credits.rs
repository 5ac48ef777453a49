//! Credits: a thread that re-evaluates every live actor's cumulative grant every 100 ms
//! and re-sends it every second (see the module doc of [`super`] for the rule).

use super::inbox::{lock, Shared};
use broker::msg::{Codec, Credit, Outbox};
use broker::session;
use broker::RunKeys;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use zenoh::Wait;

#[allow(clippy::too_many_arguments)]
pub(super) fn credit_loop(
    shared: &Shared,
    keys: &RunKeys,
    codec: &Codec,
    session: &zenoh::Session,
    rt: &tokio::runtime::Runtime,
    incarnation: u64,
    window: u64,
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
            let live: Vec<(u32, u64)> = st.live.iter().map(|(a, b)| (*a, *b)).collect();
            let mut reclaimed = 0;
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
                let grant = m.grant(window);
                let due = m
                    .last_sent
                    .is_none_or(|t| t.elapsed() > Duration::from_secs(1));
                if grant != m.sent_grant || due {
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

//! The zenoh rollout source: batches come out of the inbox ([`super::inbox`]) as whole
//! chunks, their behaviour means recomputed with the exact policy version each names;
//! every new version is broadcast ([`super::broadcast`]); after each iteration the
//! accounting goes to `cluster.csv`, `cluster_status.json` and the `metrics` key; at the
//! end `policy/final` is put.

use super::broadcast::Broadcaster;
use super::inbox::{lock, take_batch, Pending, Shared, State, Status};
use super::options::{zerr, ClusterError};
use crate::metrics::IterationMetrics;
use crate::ppo::Ppo;
use crate::train::{Batch, RolloutSource, RunnerError};
use actor::reward::MAX_TERMS;
use actor::wire::wire_to_chunk;
use broker::msg::{Codec, Outbox};
use broker::RunKeys;
use deploy::action::NUM_ACTIONS;
use deploy::policy::{write_atomic_bytes, PolicyFile};
use std::io::Write as _;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::Wait;

/// The zenoh side of a distributed run.
pub struct ZenohSource {
    pub(super) session: zenoh::Session,
    pub(super) keys: RunKeys,
    pub(super) codec: Codec,
    pub(super) incarnation: u64,
    pub(super) shared: Arc<Shared>,
    pub(super) bc: Broadcaster,
    pub(super) num_envs: usize,
    pub(super) max_policy_lag: u64,
    /// [`super::Schedule::Sync`].
    pub(super) sync: bool,
    pub(super) out: PathBuf,
    pub(super) metrics_pub: zenoh::pubsub::Publisher<'static>,
    pub(super) counters_csv: std::io::BufWriter<std::fs::File>,
    pub(super) credit_stop: Arc<AtomicBool>,
    pub(super) credit_thread: Option<JoinHandle<()>>,
    /// Whether the first version was published (the inbox's version window moves only
    /// with later ones).
    pub(super) published: bool,
    /// Chunks and environments of the last batch.
    pub(super) last_batch: (usize, u32),
    pub(super) last_status: Instant,
    pub(super) last_wait_log: Instant,
}

fn source_err(e: ClusterError) -> RunnerError {
    match e {
        ClusterError::Runner(r) => r,
        e => RunnerError::Source(e.to_string()),
    }
}

impl ZenohSource {
    /// The status of this learner incarnation.
    pub fn status(&self, ppo: &Ppo, finished: bool) -> Status {
        status_from(
            &lock(&self.shared),
            &self.shared,
            self.incarnation,
            ppo,
            finished,
        )
    }

    /// Write `cluster_status.json` (atomically).
    pub fn write_status(&self, s: &Status) -> Result<(), ClusterError> {
        write_status(&self.out, s)
    }

    fn stop_credits(&mut self) {
        self.credit_stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.credit_thread.take() {
            let _ = t.join();
        }
    }

    /// The batch from `taken`: time-major, chunks side by side along N; μ recomputed with
    /// the version that produced each chunk, σ that version's.
    fn assemble(
        &self,
        taken: &[Pending],
        t_steps: usize,
        batch: &mut Batch,
    ) -> Result<(), ClusterError> {
        let a = NUM_ACTIONS;
        let d = taken.first().map_or(0, |p| p.chunk.obs_dim as usize);
        let nb: usize = taken.iter().map(|p| p.chunk.n_envs as usize).sum();
        let m = t_steps * nb;
        let b = &mut batch.chunk;
        b.num_steps = t_steps;
        b.num_envs = nb;
        b.obs_dim = d;
        for (v, len) in [
            (&mut b.obs, m * d),
            (&mut b.actions, m * a),
            (&mut b.mu, m * a),
            (&mut b.log_probs, m),
            (&mut b.rewards, m),
            (&mut b.timeout_obs, m * d),
            (&mut b.bootstrap_obs, nb * d),
            (&mut batch.sigma, m * a),
        ] {
            v.clear();
            v.resize(len, 0.0);
        }
        for v in [&mut b.terminated, &mut b.truncated] {
            v.clear();
            v.resize(m, 0);
        }
        b.episodes.clear();
        b.term_sums = vec![0.0; MAX_TERMS];
        let mut off = 0usize;
        for p in taken {
            let c = wire_to_chunk(&p.chunk, p.version)
                .map_err(|e| ClusterError::Options(e.to_string()))?;
            let n = c.num_envs;
            // Behaviour μ and σ of the version that produced the chunk.
            let (_, mlp, std) =
                self.bc
                    .ring
                    .iter()
                    .find(|r| r.0 == p.version)
                    .ok_or_else(|| {
                        ClusterError::Options(format!("no policy {} in the ring", p.version))
                    })?;
            let mut mlp = mlp.clone();
            let mut mu_c = vec![0.0f32; t_steps * n * a];
            mlp.act_batch_rows(&c.obs, t_steps * n, c.obs_dim, &mut mu_c);
            for t in 0..t_steps {
                let (src, dst) = (t * n, t * nb + off);
                b.obs[dst * d..(dst + n) * d].copy_from_slice(&c.obs[src * d..(src + n) * d]);
                b.timeout_obs[dst * d..(dst + n) * d]
                    .copy_from_slice(&c.timeout_obs[src * d..(src + n) * d]);
                b.actions[dst * a..(dst + n) * a]
                    .copy_from_slice(&c.actions[src * a..(src + n) * a]);
                b.mu[dst * a..(dst + n) * a].copy_from_slice(&mu_c[src * a..(src + n) * a]);
                for k in 0..n {
                    batch.sigma[(dst + k) * a..(dst + k + 1) * a].copy_from_slice(std);
                    b.terminated[dst + k] = c.terminated[src + k];
                    b.truncated[dst + k] = c.truncated[src + k];
                }
                b.log_probs[dst..dst + n].copy_from_slice(&c.log_probs[src..src + n]);
                b.rewards[dst..dst + n].copy_from_slice(&c.rewards[src..src + n]);
            }
            b.bootstrap_obs[off * d..(off + n) * d].copy_from_slice(&c.bootstrap_obs);
            for (s, v) in b.term_sums.iter_mut().zip(&c.term_sums) {
                *s += v;
            }
            b.episodes.extend(c.episodes);
            off += n;
        }
        b.policy_version = taken.iter().map(|p| p.version).max().unwrap_or(0);
        b.sigma = self.bc.ring.back().map_or_else(Vec::new, |r| r.2.to_vec());
        Ok(())
    }
}

impl Drop for ZenohSource {
    fn drop(&mut self) {
        self.stop_credits();
    }
}

/// The status from the inbox state.
fn status_from(st: &State, shared: &Shared, incarnation: u64, ppo: &Ppo, finished: bool) -> Status {
    Status {
        learner_incarnation: format!("{incarnation:016x}"),
        iteration: ppo.iteration,
        policy_version: ppo.policy_version,
        live_actors: st
            .live
            .iter()
            .map(|(k, v)| (*k, format!("{v:016x}")))
            .collect(),
        counters: st.counters.clone(),
        rejects: shared.rejects.snapshot(),
        finished,
    }
}

/// Write `out/cluster_status.json` atomically.
fn write_status(out: &std::path::Path, s: &Status) -> Result<(), ClusterError> {
    let json = serde_json::to_vec_pretty(s).map_err(|e| ClusterError::Options(e.to_string()))?;
    write_atomic_bytes(&out.join("cluster_status.json"), &json)?;
    Ok(())
}

impl RolloutSource for ZenohSource {
    fn publish(&mut self, ppo: &Ppo) -> Result<(), RunnerError> {
        if !self.published {
            self.published = true;
            return self.bc.publish(ppo).map(|_| ()).map_err(source_err);
        }
        {
            let mut st = lock(&self.shared);
            st.version = ppo.policy_version;
            st.oldest_known_version = ppo
                .policy_version
                .saturating_sub(self.max_policy_lag)
                .max(self.bc.ring.front().map_or(0, |r| r.0));
        }
        self.bc.publish(ppo).map_err(source_err)?;
        {
            let mut st = lock(&self.shared);
            st.oldest_known_version = self.bc.ring.front().map_or(0, |r| r.0);
            // Sync: the new version is out; release the credits for the next batch.
            st.updating = false;
        }
        self.shared.cv.notify_all();
        Ok(())
    }

    fn next_batch(
        &mut self,
        ppo: &Ppo,
        stop: &AtomicBool,
        batch: &mut Batch,
    ) -> Result<bool, RunnerError> {
        let (shared, incarnation, out) = (self.shared.clone(), self.incarnation, self.out.clone());
        let (last_status, last_wait_log) = (&mut self.last_status, &mut self.last_wait_log);
        let num_envs = self.num_envs;
        let taken = take_batch(
            &shared,
            num_envs,
            self.max_policy_lag,
            self.sync,
            stop,
            |st, cols| {
                // Keep the status file current while training waits (membership changes).
                if last_status.elapsed() > Duration::from_millis(500) {
                    let _ = write_status(&out, &status_from(st, &shared, incarnation, ppo, false));
                    *last_status = Instant::now();
                }
                if last_wait_log.elapsed() > Duration::from_secs(10) {
                    tracing::info!(
                        live = st.live.len(),
                        pending_envs = cols,
                        need = num_envs,
                        "waiting for trajectories"
                    );
                    *last_wait_log = Instant::now();
                }
            },
        );
        let Some(taken) = taken else {
            return Ok(false);
        };
        self.shared.cv.notify_all();
        let t_steps = taken.first().map_or(0, |p| p.chunk.n_steps as usize);
        self.assemble(&taken, t_steps, batch).map_err(source_err)?;
        self.last_batch = (taken.len(), taken.iter().map(|p| p.chunk.n_envs).sum());
        Ok(true)
    }

    fn after_iteration(&mut self, ppo: &Ppo, m: &IterationMetrics) -> Result<String, RunnerError> {
        let status = self.status(ppo, false);
        let c = &status.counters;
        let (batch_chunks, batch_envs) = self.last_batch;
        writeln!(
            self.counters_csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{:.4},{:.4}",
            ppo.iteration,
            ppo.policy_version,
            status.live_actors.len(),
            c.received,
            c.consumed,
            c.dropped_stale,
            c.rejected,
            c.discarded_dead,
            c.pending,
            c.max_consumed_lag,
            batch_chunks,
            batch_envs,
            m.collect_s,
            m.update_s
        )?;
        self.counters_csv.flush()?;
        self.write_status(&status).map_err(source_err)?;
        if let Ok(json) = serde_json::to_string(&status) {
            let enc = Outbox::new(self.codec.clone(), 0, self.incarnation)
                .encode_to_vec(ppo.policy_version, &broker::msg::Metrics { json });
            if let Ok(b) = enc {
                let _ = self.metrics_pub.put(b).wait();
            }
        }
        Ok(format!(
            "  actors {}  lag≤{}  dropped {}",
            status.live_actors.len(),
            c.max_consumed_lag,
            c.dropped_stale
        ))
    }

    fn mode(&self) -> Option<&'static str> {
        Some("cluster")
    }

    fn finish(
        &mut self,
        ppo: &Ppo,
        average: Option<&PolicyFile>,
        complete: bool,
    ) -> Result<(), RunnerError> {
        self.stop_credits();
        let (_, mut policy) = self.bc.publish(ppo).map_err(source_err)?;
        if !complete {
            // An interrupted run (SIGTERM, preemption) is not the run's final policy: a
            // robot waiting on `policy/final` must not take it. `--resume` finishes the run.
            tracing::warn!(
                key = %self.keys.policy_final(),
                "run interrupted: policy/final not published"
            );
        } else {
            // `policy/final`: the last version, or with `average_snapshots` the weight
            // average of the last save points (the last version's own file is
            // `policy_final`).
            if let Some(avg) = average {
                policy.file = avg.to_bytes()?;
                (policy.signature, policy.signer_key_id) = self.bc.sign(&policy.file);
            }
            let enc = self
                .bc
                .outbox
                .encode_to_vec(ppo.policy_version, &policy)
                .map_err(|e| source_err(e.into()))?;
            self.session
                .put(self.keys.policy_final(), enc)
                .congestion_control(CongestionControl::Block)
                .priority(Priority::DataHigh)
                .wait()
                .map_err(|e| source_err(zerr(e)))?;
            tracing::info!(key = %self.keys.policy_final(), version = ppo.policy_version, "final policy published");
        }
        let status = self.status(ppo, true);
        self.write_status(&status).map_err(source_err)?;
        tracing::info!(counters = ?status.counters, "distributed run done");
        Ok(())
    }
}

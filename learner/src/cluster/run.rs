//! `learner serve`: set up the zenoh side of a run (spec, policy queryable, trajectory and
//! liveliness subscribers, credits) and train it with [`crate::train::train`].

use super::broadcast::Broadcaster;
use super::credits::{credit_loop, CreditRule};
use super::inbox::{on_liveliness, on_trajectory, Counters, Expect, ServeOutcome, Shared, State};
use super::options::{actor_spec, open_session, zerr, ClusterError, Schedule, ServeOptions};
use super::source::ZenohSource;
use crate::runner::{policy_meta, RunnerError};
use crate::train;
use broker::msg::{
    new_incarnation, Codec, Limits, Outbox, RejectCounters, RunSpec, SeqFilter, SpecEncoding,
};
use broker::signing::PolicySigner;
use broker::RunKeys;
use std::collections::{HashMap, VecDeque};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Instant;
use zenoh::Wait;

/// Train one run with remote actors until `max_iterations`, `max_minutes` or `stop`.
pub fn serve(opts: ServeOptions) -> Result<ServeOutcome, ClusterError> {
    let cfg = opts.cfg.clone();
    cfg.validate()?;
    if opts.credit_window == 0 {
        return Err(ClusterError::Options("credit_window must be ≥ 1".into()));
    }
    if opts.listen.is_empty() == opts.connect.is_empty() {
        return Err(ClusterError::Options(
            "give exactly one of listen (host the router) or connect".into(),
        ));
    }
    let started = Instant::now();
    let out = cfg.out_dir();
    std::fs::create_dir_all(&out)?;
    let spec = actor_spec(&opts)?;
    let keys = RunKeys::new(&opts.run_id)?;
    let codec = Codec::new(&opts.run_id, Limits::default());
    let incarnation = new_incarnation();
    let signer = opts
        .signing_key
        .as_ref()
        .map(PolicySigner::from_file)
        .transpose()?;

    // PPO: fresh or resumed; the obs dim from a probe environment.
    let probe = actor::vec_env::VecEnv::from_config(cfg.env.clone(), 1, 1, cfg.seed)
        .map_err(RunnerError::from)?;
    let d = probe.obs_dim();
    let d_actor = probe.policy_obs_dim();
    let layout = probe.batches()[0].layout().clone();
    drop(probe);
    let meta = policy_meta(&cfg.env, &layout);
    let resumed = opts.resume && out.join("checkpoint.safetensors").exists();
    let mut ppo = train::start::start_learner(&cfg, &out, opts.resume, true, d, d_actor, &meta)?;
    if resumed {
        // Versions stay monotonic across restarts.
        let published = std::fs::read_to_string(out.join("published_version"))
            .ok()
            .and_then(|s| s.trim().parse::<u64>().ok());
        if let Some(v) = published {
            ppo.policy_version = ppo.policy_version.max(v + 1);
        }
        tracing::info!(version = ppo.policy_version, "versions continue from here");
    }

    let session = open_session(&opts)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let shared = Arc::new(Shared {
        state: Mutex::new(State {
            live: HashMap::new(),
            members: HashMap::new(),
            pending: VecDeque::new(),
            counters: Counters::default(),
            seq: SeqFilter::new(),
            version: ppo.policy_version,
            oldest_known_version: ppo.policy_version,
            updating: false,
        }),
        cv: Condvar::new(),
        rejects: RejectCounters::new(),
    });
    let exp = Expect {
        steps: cfg.num_steps_per_env as u32,
        obs_dim: d as u32,
        max_envs: cfg.num_envs.max(opts.envs_per_actor) as u32 * 4,
        max_lag: opts.max_policy_lag,
    };

    // Spec: put + queryable.
    let spec_bytes = Outbox::new(codec.clone(), 0, incarnation).encode_to_vec(
        ppo.policy_version,
        &RunSpec {
            encoding: SpecEncoding::Json,
            text: spec.to_json()?,
        },
    )?;
    let _spec_q = {
        let (bytes, key) = (spec_bytes.clone(), keys.spec());
        session
            .declare_queryable(keys.spec())
            .callback(move |q| {
                if let Err(e) = q.reply(key.clone(), bytes.clone()).wait() {
                    tracing::debug!(error = %e, "spec reply failed");
                }
            })
            .wait()
            .map_err(zerr)?
    };
    session.put(keys.spec(), spec_bytes).wait().map_err(zerr)?;
    let latest: Arc<Mutex<Option<Vec<u8>>>> = Arc::new(Mutex::new(None));
    let _latest_q = {
        let (latest, key) = (latest.clone(), keys.policy_latest());
        session
            .declare_queryable(keys.policy_latest())
            .callback(move |q| {
                let bytes = latest.lock().unwrap_or_else(|e| e.into_inner()).clone();
                if let Some(b) = bytes {
                    if let Err(e) = q.reply(key.clone(), b).wait() {
                        tracing::debug!(error = %e, "policy/latest reply failed");
                    }
                }
            })
            .wait()
            .map_err(zerr)?
    };
    let _traj_sub = {
        let (shared, keys2, codec) = (shared.clone(), keys.clone(), codec.clone());
        session
            .declare_subscriber(keys.traj_all())
            .callback(move |s| on_trajectory(&shared, &keys2, &codec, exp, &s))
            .wait()
            .map_err(zerr)?
    };
    let alive_sub = {
        let (shared, keys2) = (shared.clone(), keys.clone());
        session
            .liveliness()
            .declare_subscriber(keys.alive_actors())
            .history(true)
            .callback(move |s| on_liveliness(&shared, &keys2, &s))
            .wait()
            .map_err(zerr)?
    };

    let bc = Broadcaster {
        session: session.clone(),
        keys: keys.clone(),
        outbox: Outbox::new(codec.clone(), 0, incarnation),
        latest,
        signer,
        meta: meta.clone(),
        ring: VecDeque::new(),
        ring_len: opts.max_policy_lag as usize + 1,
        out: out.clone(),
        publish_times: opts.publish_times.clone(),
    };

    // Credits: a thread that re-evaluates grants every 100 ms.
    let credit_stop = Arc::new(AtomicBool::new(false));
    let credit_thread = {
        let (shared, keys, codec, session) =
            (shared.clone(), keys.clone(), codec.clone(), session.clone());
        let rule = match opts.schedule {
            Schedule::Overlap => CreditRule::Window(opts.credit_window),
            Schedule::Sync => CreditRule::Sync {
                num_envs: cfg.num_envs,
                default_chunk_envs: opts.envs_per_actor as u32,
            },
        };
        let (timeout, stop) = (opts.credit_timeout, credit_stop.clone());
        std::thread::Builder::new()
            .name("credits".into())
            .spawn(move || {
                credit_loop(
                    &shared,
                    &keys,
                    &codec,
                    &session,
                    &rt,
                    incarnation,
                    rule,
                    timeout,
                    &stop,
                    HashMap::new(),
                )
            })?
    };

    let mut counters_csv = std::io::BufWriter::new(std::fs::File::create(out.join("cluster.csv"))?);
    use std::io::Write as _;
    writeln!(
        counters_csv,
        "iteration,policy_version,live_actors,received,consumed,dropped_stale,rejected,discarded_dead,pending,max_consumed_lag,batch_chunks,batch_envs,wait_s,update_s"
    )?;
    let metrics_pub = session
        .declare_publisher(keys.metrics())
        .congestion_control(zenoh::qos::CongestionControl::Drop)
        .priority(zenoh::qos::Priority::DataLow)
        .wait()
        .map_err(zerr)?;
    let mut source = ZenohSource {
        session: session.clone(),
        keys,
        codec,
        incarnation,
        shared,
        bc,
        num_envs: cfg.num_envs,
        max_policy_lag: opts.max_policy_lag,
        sync: opts.schedule == Schedule::Sync,
        out: out.clone(),
        metrics_pub,
        counters_csv,
        credit_stop,
        credit_thread: Some(credit_thread),
        published: false,
        last_batch: (0, 0),
        last_status: Instant::now(),
        last_wait_log: Instant::now(),
    };
    source.write_status(&source.status(&ppo, false))?;
    let outcome = train::train(
        &cfg,
        &mut ppo,
        &meta,
        &out,
        &mut source,
        opts.progress,
        &opts.stop,
    )?;
    let status = source.status(&ppo, true);
    drop(source);
    drop(alive_sub);
    let _ = session.close().wait();
    Ok(ServeOutcome {
        policy_path: outcome.policy_path,
        history: outcome.history,
        status,
        wall_s: started.elapsed().as_secs_f64(),
        complete: outcome.complete,
    })
}

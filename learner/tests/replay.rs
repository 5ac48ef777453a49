//! The distributed learner fed a fixed sequence of trajectory chunks over a real zenoh
//! session (one scripted actor, lag 0) must produce the same policy bytes every time: a
//! golden test that pins the zenoh training path through refactors.
//!
//! The chunks are generated from a seed (observations, actions, behaviour log-probs,
//! rewards, flags, time-outs, finished episodes), sent for the version the learner just
//! published, two chunks per batch; the learner recomputes μ, values, GAE and the update.

use broker::msg::{
    new_incarnation, Codec, Credit, Limits, Outbox, Policy, RejectCounters, TrajectoryChunk,
    FLAG_TERMINATED, FLAG_TRUNCATED,
};
use broker::{session, RunKeys};
use learner::cluster::{serve, ServeOptions};
use learner::runner::TrainConfig;
use rand::{Rng, SeedableRng};
use sha2::{Digest, Sha256};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// sha256 of `policy.safetensors` after the scripted run below, recorded from the learner
/// before its training loop was shared with the in-process run. A change that alters the
/// zenoh training path's arithmetic changes it (re-record it only for an intended change,
/// and say so in the commit).
const GOLDEN_POLICY_SHA256: &str =
    "34ae7a716ad591cd3043ddc10d94fe45d80a7af17dda7329e32dc27ca55c1826";

const ENVS_PER_CHUNK: u32 = 16;
const CHUNKS_PER_BATCH: usize = 2;
const ITERATIONS: u64 = 4;

fn chunk(rng: &mut rand_chacha::ChaCha8Rng, t: u32, obs_dim: u32, terms: usize) -> TrajectoryChunk {
    let (n, d, a) = (ENVS_PER_CHUNK as usize, obs_dim as usize, 12usize);
    let m = t as usize * n;
    let mut flags = vec![0u8; m];
    let mut timeout_index = Vec::new();
    let mut timeout_obs = Vec::new();
    for (i, f) in flags.iter_mut().enumerate() {
        let u: f32 = rng.random();
        if u < 0.01 {
            *f = FLAG_TERMINATED;
        } else if u < 0.02 {
            *f = FLAG_TRUNCATED;
            timeout_index.push(i as u32);
            timeout_obs.extend((0..d).map(|_| rng.random_range(-1.0f32..1.0)));
        }
    }
    let episodes = flags.iter().filter(|f| **f != 0).count();
    TrajectoryChunk {
        n_steps: t,
        n_envs: ENVS_PER_CHUNK,
        obs_dim,
        act_dim: a as u32,
        obs: (0..m * d).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
        actions: (0..m * a).map(|_| rng.random_range(-0.5f32..0.5)).collect(),
        log_probs: (0..m).map(|_| rng.random_range(-8.0f32..-2.0)).collect(),
        values: vec![0.0; m],
        rewards: (0..m).map(|_| rng.random_range(0.0f32..0.02)).collect(),
        reward_term_sums: (0..terms).map(|_| rng.random_range(0.0f32..1.0)).collect(),
        flags,
        bootstrap_obs: (0..n * d).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
        timeout_index,
        timeout_obs,
        episode_returns: (0..episodes)
            .map(|_| rng.random_range(0.0f32..5.0))
            .collect(),
        episode_lengths: (0..episodes)
            .map(|_| rng.random_range(1u32..2000))
            .collect(),
    }
}

fn policy_sha_after_replay(tag: &str) -> String {
    let path = actor::resolve_path(std::path::Path::new("configs/train/forward_cpu.toml"));
    let mut cfg = TrainConfig::from_file(&path).expect("config");
    cfg.num_envs = ENVS_PER_CHUNK as usize * CHUNKS_PER_BATCH;
    cfg.threads = 1;
    cfg.max_iterations = ITERATIONS;
    cfg.max_minutes = 0.0;
    cfg.save_interval = 1;
    cfg.average_snapshots = 3;
    cfg.eval = Default::default();
    cfg.ppo.value_warmup_iterations = 1;
    // The golden was recorded with rsl_rl's update; forward_cpu's decoupled one is the same
    // on lag-0 data only up to rounding (`proximal.rs`).
    cfg.ppo.proximal_policy = learner::ppo::ProximalPolicy::Behaviour;
    // …and with the full preset's observation alone (forward_cpu adds h and g_c).
    cfg.env.obs_extra.clear();
    let out = std::env::temp_dir().join(format!("cpgrl-replay-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    cfg.out_dir = Some(out.clone());
    let run = format!("replay-{tag}-{}", std::process::id());
    let mut o = ServeOptions::new(cfg.clone());
    o.run_id = run.clone();
    let port = learner::local::free_port().expect("port");
    let ep = format!("tcp/127.0.0.1:{port}");
    o.listen = vec![ep.clone()];
    o.max_policy_lag = 0;
    let learner = std::thread::spawn(move || serve(o));

    // The scripted actor.
    let probe = actor::vec_env::VecEnv::from_config(cfg.env.clone(), 1, 1, 1).expect("probe");
    let obs_dim = probe.obs_dim() as u32;
    drop(probe);
    let keys = RunKeys::new(&run).unwrap();
    let codec = Codec::new(&run, Limits::default());
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    let s = loop {
        let c = session::client_config(&[ep.as_str()]).unwrap();
        match zenoh::open(c).wait() {
            Ok(s) => break s,
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(100)),
            Err(e) => panic!("connect: {e}"),
        }
    };
    let incarnation = new_incarnation();
    let (credit_tx, credit_rx) = mpsc::channel::<u64>();
    let _credits = {
        let codec = codec.clone();
        s.declare_subscriber(keys.credit(0))
            .callback(move |smp| {
                let c = RejectCounters::new();
                if let Ok((h, _)) = codec.decode_as_counted::<Credit>(&smp.payload().to_bytes(), &c)
                {
                    let _ = credit_tx.send(h.policy_version);
                }
            })
            .wait()
            .unwrap()
    };
    let (ver_tx, ver_rx) = mpsc::channel::<u64>();
    let _versions = {
        let codec = codec.clone();
        s.declare_subscriber(keys.policy_versions())
            .callback(move |smp| {
                let c = RejectCounters::new();
                if let Ok((h, _)) = codec.decode_as_counted::<Policy>(&smp.payload().to_bytes(), &c)
                {
                    let _ = ver_tx.send(h.policy_version);
                }
            })
            .wait()
            .unwrap()
    };
    let _token = rt
        .block_on(session::declare_alive(&s, keys.alive_actor(0, incarnation)))
        .unwrap();
    // Live once the learner grants credits; the first grant names its version.
    let mut version = credit_rx
        .recv_timeout(Duration::from_secs(60))
        .expect("no credit from the learner");
    let publisher = rt
        .block_on(session::trajectory_publisher(&s, keys.traj(0)))
        .unwrap();
    let mut outbox = Outbox::new(codec.clone(), 0, incarnation);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let terms = actor::wire::NUM_TERM_SUMS;
    for _ in 0..ITERATIONS {
        for _ in 0..CHUNKS_PER_BATCH {
            let c = chunk(&mut rng, cfg.num_steps_per_env as u32, obs_dim, terms);
            publisher
                .put(outbox.encode_to_vec(version, &c).unwrap())
                .wait()
                .unwrap();
        }
        // Wait for the next version before sending its batch (lag 0, so arrival timing
        // cannot change which chunks form a batch).
        let next = version + 1;
        loop {
            let v = ver_rx
                .recv_timeout(Duration::from_secs(120))
                .expect("no new policy version");
            if v >= next {
                version = v;
                break;
            }
        }
    }
    let outcome = learner.join().unwrap().expect("serve");
    assert_eq!(outcome.history.len() as u64, ITERATIONS);
    assert_eq!(
        outcome.status.counters.consumed,
        ITERATIONS * CHUNKS_PER_BATCH as u64
    );
    assert_eq!(outcome.status.counters.rejected, 0);
    assert_eq!(outcome.status.counters.dropped_stale, 0);
    let bytes = std::fs::read(out.join("policy.safetensors")).unwrap();
    let _ = std::fs::remove_dir_all(&out);
    format!("{:x}", Sha256::digest(&bytes))
}

#[test]
fn zenoh_learner_replay_gives_the_recorded_policy_bytes() {
    let a = policy_sha_after_replay("a");
    let b = policy_sha_after_replay("b");
    assert_eq!(
        a, b,
        "the zenoh learner is not deterministic on a fixed chunk sequence"
    );
    assert_eq!(
        a, GOLDEN_POLICY_SHA256,
        "the zenoh learner's output changed"
    );
}

//! Real zenoh sessions on 127.0.0.1 (bounded in time): trajectory put → subscribe → decode
//! through an in-process router, the `policy/latest` queryable for late joiners, liveliness of a
//! killed child process, a client that starts before its router, and the `broker` binary.

use crate::common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use broker::keys::RunKeys;
use broker::msg::{
    new_incarnation, Codec, Limits, Outbox, Policy, RejectCounters, TrajectoryChunk, FLAG_TRUNCATED,
};
use broker::session;
use common::*;
use zenoh::pubsub::Publisher;
use zenoh::sample::SampleKind;

const RUN: &str = "live-test";

/// Wait until `publisher` sees a matching subscriber (declarations propagated).
async fn wait_matching(publisher: &Publisher<'_>) {
    within(10, async {
        loop {
            if publisher.matching_status().await.unwrap().matching() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await
}

fn typical_chunk(t: u32, n: u32, obs: u32, act: u32) -> TrajectoryChunk {
    let tn = (t * n) as usize;
    let mut flags = vec![0u8; tn];
    flags[tn / 2] = FLAG_TRUNCATED;
    TrajectoryChunk {
        n_steps: t,
        n_envs: n,
        obs_dim: obs,
        act_dim: act,
        obs: (0..tn * obs as usize)
            .map(|i| (i % 97) as f32 * 0.01)
            .collect(),
        actions: (0..tn * act as usize)
            .map(|i| (i % 13) as f32 * -0.1)
            .collect(),
        log_probs: vec![-1.5; tn],
        values: vec![0.7; tn],
        rewards: vec![0.01; tn],
        reward_term_sums: vec![1.0, 2.0, 3.0],
        flags,
        bootstrap_obs: vec![0.5; (n * obs) as usize],
        timeout_index: vec![(tn / 2) as u32],
        timeout_obs: vec![0.25; obs as usize],
        episode_returns: vec![10.0],
        episode_lengths: vec![1000],
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trajectory_chunk_is_received_and_decoded_through_a_router() {
    within(30, async {
        let port = free_port();
        let _router = router(port).await;
        let actor = client(port).await;
        let learner = client(port).await;
        let keys = RunKeys::new(RUN).unwrap();
        let codec = Codec::new(RUN, Limits::default());

        let sub = learner.declare_subscriber(keys.traj_all()).await.unwrap();
        let publisher = session::trajectory_publisher(&actor, keys.traj(5))
            .await
            .unwrap();
        wait_matching(&publisher).await;

        let chunk = typical_chunk(24, 64, 80, 12);
        let mut outbox = Outbox::new(codec.clone(), 5, new_incarnation());
        let bytes = outbox.encode_to_vec(3, &chunk).unwrap();
        assert!(bytes.len() > 500_000, "chunk must need fragmentation");
        publisher.put(bytes).await.unwrap();

        let sample = within(10, sub.recv_async()).await.unwrap();
        assert_eq!(keys.parse_traj(sample.key_expr().as_str()), Some(5));
        let counters = RejectCounters::new();
        let (h, got) = codec
            .decode_as_counted::<TrajectoryChunk>(&sample.payload().to_bytes(), &counters)
            .unwrap();
        assert_eq!((h.sender, h.policy_version, h.seq), (5, 3, 0));
        assert_eq!(h.incarnation, outbox.incarnation());
        assert_eq!(got, chunk);
        assert_eq!(counters.accepted(), 1);
    })
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn policy_latest_queryable_answers_a_late_joiner() {
    within(30, async {
        let port = free_port();
        let _router = router(port).await;
        let learner = client(port).await;
        let keys = RunKeys::new(RUN).unwrap();
        let codec = Codec::new(RUN, Limits::default());
        let mut outbox = Outbox::new(codec.clone(), 0, new_incarnation());
        let policy = Policy {
            signature: [1; 64],
            signer_key_id: [2; 32],
            action_std: vec![1.0; 12],
            file: vec![42; 100_000],
        };
        let latest = outbox.encode_to_vec(12, &policy).unwrap();

        // The learner publishes v12 before anyone listens, and serves it as policy/latest.
        let publisher = session::policy_publisher(&learner, keys.policy_version(12))
            .await
            .unwrap();
        publisher.put(latest.clone()).await.unwrap();
        let queryable = learner
            .declare_queryable(keys.policy_latest())
            .await
            .unwrap();
        let serve_key = keys.policy_latest();
        let served = latest.clone();
        let server = tokio::spawn(async move {
            while let Ok(query) = queryable.recv_async().await {
                query
                    .reply(serve_key.clone(), served.clone())
                    .await
                    .unwrap();
            }
        });

        // A late-joining actor fetches it.
        let actor = client(port).await;
        let deadline = Instant::now() + Duration::from_secs(10);
        let got = loop {
            let replies = actor
                .get(keys.policy_latest())
                .timeout(Duration::from_secs(2))
                .await
                .unwrap();
            if let Ok(reply) = replies.recv_async().await {
                break reply.into_result().unwrap();
            }
            assert!(Instant::now() < deadline, "no reply to policy/latest");
            tokio::time::sleep(Duration::from_millis(50)).await;
        };
        let (h, p) = codec
            .decode_as::<Policy>(&got.payload().to_bytes())
            .unwrap();
        assert_eq!(h.policy_version, 12);
        assert_eq!(p, policy);
        server.abort();
    })
    .await
}

/// Child half of the liveliness test: only does anything when spawned by the parent.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn liveliness_child_process() {
    let Ok(spec) = std::env::var("CPGRL_LIVELINESS_CHILD") else {
        return; // normal test run: nothing to do
    };
    let (port, actor, inc) = {
        let v: Vec<&str> = spec.split(':').collect();
        (
            v[0].parse::<u16>().unwrap(),
            v[1].parse::<u32>().unwrap(),
            v[2].parse::<u64>().unwrap(),
        )
    };
    let s = client(port).await;
    let keys = RunKeys::new(RUN).unwrap();
    let _token = session::declare_alive(&s, keys.alive_actor(actor, inc))
        .await
        .unwrap();
    // Hold the token until killed; give up after 60 s so a lost child can't linger.
    tokio::time::sleep(Duration::from_secs(60)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn liveliness_token_of_a_killed_child_process_goes_put_then_delete() {
    within(40, async {
        let port = free_port();
        let _router = router(port).await;
        let learner = client(port).await;
        let keys = RunKeys::new(RUN).unwrap();
        let sub = session::subscribe_alive(&learner, keys.alive_actors())
            .await
            .unwrap();
        let inc = new_incarnation();
        let mut child = Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "live::liveliness_child_process", "--nocapture"])
            .env("CPGRL_LIVELINESS_CHILD", format!("{port}:7:{inc}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();

        let put = within(15, sub.recv_async()).await.unwrap();
        assert_eq!(put.kind(), SampleKind::Put);
        assert_eq!(
            keys.parse_alive_actor(put.key_expr().as_str()),
            Some((7, inc))
        );

        child.kill().unwrap(); // SIGKILL: no chance to undeclare
        child.wait().unwrap();
        let t0 = Instant::now();
        let del = within(15, sub.recv_async()).await.unwrap();
        assert_eq!(del.kind(), SampleKind::Delete);
        assert_eq!(
            keys.parse_alive_actor(del.key_expr().as_str()),
            Some((7, inc))
        );
        assert!(t0.elapsed() < Duration::from_secs(session::DEFAULT_LEASE_MS / 1000 + 2));
    })
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn client_started_before_its_router_connects_when_the_router_appears() {
    within(30, async {
        let port = free_port();
        let cfg = session::client_config(&[tcp(port)]).unwrap();
        let pending = tokio::spawn(session::open(cfg));
        tokio::time::sleep(Duration::from_millis(700)).await;
        assert!(!pending.is_finished(), "client must wait, not exit");
        let _router = router(port).await;
        let s = within(15, pending).await.unwrap().unwrap();
        assert!(!s.is_closed());
    })
    .await
}

/// SIGTERM via the `kill` CLI (no libc dependency needed).
fn sigterm(pid: u32) {
    let st = Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .unwrap();
    assert!(st.success());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn router_binary_routes_between_clients_and_exits_on_sigterm() {
    let port = free_port();
    let config = repo_root().join("configs/zenoh/router-tcp.json5");
    let mut child = Command::new(env!("CARGO_BIN_EXE_broker"))
        .args(["--listen", &tcp(port), "--config"])
        .arg(&config)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let result = tokio::time::timeout(Duration::from_secs(30), async {
        let a = client(port).await;
        let b = client(port).await;
        let keys = RunKeys::new(RUN).unwrap();
        let sub = b.declare_subscriber(keys.metrics()).await.unwrap();
        let publisher = a.declare_publisher(keys.metrics()).await.unwrap();
        wait_matching(&publisher).await;
        publisher.put("{\"ok\":1}").await.unwrap();
        let s = within(10, sub.recv_async()).await.unwrap();
        assert_eq!(s.payload().to_bytes().as_ref(), b"{\"ok\":1}");
    })
    .await;
    if result.is_err() {
        let _ = child.kill();
        panic!("router binary test timed out");
    }
    sigterm(pid);
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("broker did not exit within 10 s of SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut log = String::new();
    if let Some(mut e) = child.stderr.take() {
        use std::io::Read;
        let _ = e.read_to_string(&mut log);
    }
    assert!(status.success(), "exit status {status:?}\n{log}");
    assert!(log.contains("SIGTERM"), "{log}");
}

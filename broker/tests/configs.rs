//! The JSON5 files in `configs/zenoh/` load with the pinned zenoh, the TLS+ACL file is
//! secured (mTLS, TLS only, default deny) and — with runtime-generated certificates — the ACL
//! does what it promises on a live TLS router on 127.0.0.1, the router's policy store
//! included. (That the file's ACL equals the one generated from `cluster.toml` is checked by
//! the end-to-end tests, which can read the cluster file.)

use crate::common;

use std::time::Duration;

use std::sync::Arc;

use broker::keys::RunKeys;
use broker::msg::{Codec, Limits, Outbox, Policy};
use broker::session::{self, AclSpec};
use broker::store::{self, PolicyStore, Slot};
use common::*;
use serde_json::Value;
use zenoh::Session;

fn config_files() -> Vec<std::path::PathBuf> {
    let dir = repo_root().join("configs/zenoh");
    let mut v: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json5"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_config_file_loads_with_the_pinned_zenoh() {
    let files = config_files();
    let names: Vec<_> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for required in ["router-tcp.json5", "router-tls-acl.json5"] {
        assert!(names.iter().any(|n| n == required), "missing {required}");
    }
    for f in &files {
        let cfg = session::load_config(f).unwrap_or_else(|e| panic!("{e}"));
        // and the string path agrees
        let text = std::fs::read_to_string(f).unwrap();
        session::parse_config(&text).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert_eq!(
            cfg.get_json("scouting/multicast/enabled").unwrap(),
            "false",
            "{}",
            f.display()
        );
        assert_eq!(
            cfg.get_json("transport/unicast/lowlatency").unwrap(),
            "false",
            "{}",
            f.display()
        );
    }
}

#[test]
fn unknown_keys_are_errors() {
    assert!(session::parse_config("{ mode: \"router\", not_a_key: 1 }").is_err());
    assert!(session::parse_config(
        "{ transport: { link: { tls: { server_private_key: \"x\" } } } }"
    )
    .is_err());
}

#[test]
fn tls_acl_file_is_secured_and_renders_from_its_base() {
    let file =
        session::load_config(repo_root().join("configs/zenoh/router-tls-acl.json5")).unwrap();
    let a: Value = serde_json::from_str(&file.get_json("access_control").unwrap()).unwrap();
    assert_eq!(a["enabled"], true);
    assert_eq!(a["default_permission"], "deny");
    // The renderer's output is a config zenoh loads, with exactly the spec's ACL.
    let spec = AclSpec::conventional(&[0, 1, 2], &["a1"]);
    let base = std::fs::read_to_string(repo_root().join("configs/zenoh/router-tls.json5")).unwrap();
    let text = session::render_router_config(&spec, &base, &["header"]).unwrap();
    let rendered = session::parse_config(&text).unwrap();
    let b: Value = serde_json::from_str(&rendered.get_json("access_control").unwrap()).unwrap();
    let mut direct = session::router_config(&["tls/127.0.0.1:7447"]).unwrap();
    session::apply_acl(&mut direct, &spec).unwrap();
    let c: Value = serde_json::from_str(&direct.get_json("access_control").unwrap()).unwrap();
    assert_eq!(b, c);
    assert!(session::render_router_config(&spec, "{ mode: \"router\"", &[]).is_err());
    assert_eq!(
        file.get_json("transport/link/tls/enable_mtls").unwrap(),
        "true"
    );
    assert_eq!(
        file.get_json("transport/link/protocols").unwrap(),
        r#"["tls"]"#
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn router_tcp_file_opens_a_working_router() {
    within(30, async {
        let port = free_port();
        let mut cfg =
            session::load_config(repo_root().join("configs/zenoh/router-tcp.json5")).unwrap();
        session::set_listen(&mut cfg, &[tcp(port)]).unwrap();
        let _router = session::open(cfg).await.unwrap();
        let a = client(port).await;
        let b = client(port).await;
        let sub = b.declare_subscriber("cpgrl/x/metrics").await.unwrap();
        // low_pass_filter in the file: a 5000-byte credit is dropped, a 20-byte one passes.
        let csub = b.declare_subscriber("cpgrl/x/credit/0").await.unwrap();
        tokio::time::sleep(Duration::from_millis(300)).await;
        a.put("cpgrl/x/metrics", "{}").await.unwrap();
        within(10, sub.recv_async()).await.unwrap();
        a.put("cpgrl/x/credit/0", vec![0u8; 5000]).await.unwrap();
        a.put("cpgrl/x/credit/0", vec![1u8; 20]).await.unwrap();
        let s = within(10, csub.recv_async()).await.unwrap();
        assert_eq!(
            s.payload().len(),
            20,
            "the oversized credit must be filtered"
        );
    })
    .await
}

/// A router from the shipped `router-tls-acl.json5` listening on a free 127.0.0.1 TLS
/// port with `pki`'s "router" certificate (client certificates required): its endpoint
/// and session.
async fn tls_acl_router(pki: &TestPki) -> (String, Session, Arc<PolicyStore>, store::StoreHandles) {
    let port = free_port();
    let ep = format!("tls/127.0.0.1:{port}");
    let mut cfg =
        session::load_config(repo_root().join("configs/zenoh/router-tls-acl.json5")).unwrap();
    session::set_listen(&mut cfg, &[&ep]).unwrap();
    session::apply_tls_listener(&mut cfg, &pki.files("router"), true).unwrap();
    let router = session::open(cfg).await.unwrap();
    let store = Arc::new(PolicyStore::in_memory());
    let handles = store::serve(&router, store.clone()).unwrap();
    (ep, router, store, handles)
}

/// The `Ok` replies to a query of `key` from `from`.
async fn query_ok(from: &Session, key: &str) -> Vec<Vec<u8>> {
    let replies = from.get(key).timeout(Duration::from_secs(2)).await.unwrap();
    let mut out = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result() {
            out.push(s.payload().to_bytes().to_vec());
        }
    }
    out
}

/// Receive within `ms`, or `None`.
async fn recv_within(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    ms: u64,
) -> Option<zenoh::sample::Sample> {
    tokio::time::timeout(Duration::from_millis(ms), sub.recv_async())
        .await
        .ok()
        .and_then(Result::ok)
}

/// Put `payload` on `key` from `from` every 100 ms until `sub` receives it (≤ 10 s).
async fn put_until_received(
    from: &Session,
    key: &str,
    payload: &str,
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) {
    within(10, async {
        loop {
            from.put(key, payload).await.unwrap();
            if let Some(s) = recv_within(sub, 100).await {
                assert_eq!(s.key_expr().as_str(), key);
                assert_eq!(s.payload().try_to_string().unwrap(), payload);
                // drain duplicates of the retries
                while recv_within(sub, 150).await.is_some() {}
                return;
            }
        }
    })
    .await
}

/// Put `key` a few times from `from` and assert `sub` sees nothing within 1.5 s.
async fn denied(
    from: &Session,
    key: &str,
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) {
    for _ in 0..3 {
        from.put(key, "forbidden").await.unwrap();
    }
    if let Some(s) = recv_within(sub, 1500).await {
        panic!(
            "ACL let {} through: {:?}",
            s.key_expr(),
            s.payload().try_to_string()
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_acl_router_enforces_who_may_put_and_subscribe() {
    if std::process::Command::new("openssl")
        .arg("version")
        .output()
        .is_err()
    {
        eprintln!("SKIP tls_acl_router_enforces_who_may_put_and_subscribe: no openssl CLI and rcgen is not in the lockfile");
        return;
    }
    let pki = match TestPki::generate(&[
        "router",
        "learner",
        "actor-0",
        "actor-1",
        "deploy-a1",
        "stranger",
    ]) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("SKIP tls_acl_router_enforces_who_may_put_and_subscribe: {e}");
            return;
        }
    };
    init_log();
    within(60, async {
        let (ep, _router, store, _store_handles) = tls_acl_router(&pki).await;
        let open_as = |cn: &str| {
            let mut c = session::client_config(&[&ep]).unwrap();
            session::apply_tls_client(&mut c, &pki.files(cn)).unwrap();
            async move { session::open(bounded(c)).await.unwrap() }
        };
        let learner = open_as("learner").await;
        let actor0 = open_as("actor-0").await;
        let actor1 = open_as("actor-1").await;
        let deploy = open_as("deploy-a1").await;
        let stranger = open_as("stranger").await; // valid cert, no policy: may do nothing
        let keys = RunKeys::new("acl-run").unwrap();

        // Policy versions: learner may put, an actor may not.
        let pol_sub = actor1
            .declare_subscriber(keys.policy_versions())
            .await
            .unwrap();
        put_until_received(&learner, &keys.policy_version(1), "v1", &pol_sub).await;
        denied(&actor0, &keys.policy_version(2), &pol_sub).await;
        denied(&stranger, &keys.policy_version(3), &pol_sub).await;

        // Trajectories: actor 0 may put on traj/0 only.
        let traj_sub = learner.declare_subscriber(keys.traj_all()).await.unwrap();
        put_until_received(&actor0, &keys.traj(0), "chunk", &traj_sub).await;
        denied(&actor0, &keys.traj(1), &traj_sub).await;
        put_until_received(&actor1, &keys.traj(1), "chunk", &traj_sub).await;

        // Deploy: may subscribe to policy/final (and gets it), but a subscription to traj/*
        // is refused by the router, so it receives nothing even though the learner does.
        let final_sub = deploy
            .declare_subscriber(keys.policy_final())
            .await
            .unwrap();
        put_until_received(&learner, &keys.policy_final(), "final", &final_sub).await;
        denied(&actor0, &keys.policy_final(), &final_sub).await;
        let snoop = deploy.declare_subscriber(keys.traj_all()).await.unwrap();
        put_until_received(&actor0, &keys.traj(0), "chunk2", &traj_sub).await;
        assert!(
            recv_within(&snoop, 1000).await.is_none(),
            "deploy must not see trajectories"
        );

        // The router's store keeps a decodable final policy: the robot's query gets it, a
        // stranger's and an actor's do not (their query is refused at ingress).
        let msg = Outbox::new(Codec::new("acl-run", Limits::default()), 0, 1)
            .encode_to_vec(
                7,
                &Policy {
                    signature: [3; 64],
                    signer_key_id: [4; 32],
                    action_std: vec![],
                    file: vec![5; 64],
                },
            )
            .unwrap();
        within(10, async {
            while store.get("acl-run", Slot::Final).map(|s| s.bytes) != Some(msg.clone()) {
                learner.put(keys.policy_final(), msg.clone()).await.unwrap();
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        })
        .await;
        assert_eq!(
            query_ok(&deploy, &keys.policy_final()).await,
            vec![msg.clone()]
        );
        assert!(query_ok(&stranger, &keys.policy_final()).await.is_empty());
        assert!(query_ok(&actor0, &keys.policy_final()).await.is_empty());

        // A stranger's subscription to the policy is refused too.
        let stranger_sub = stranger
            .declare_subscriber(keys.policy_versions())
            .await
            .unwrap();
        put_until_received(&learner, &keys.policy_version(4), "v4", &pol_sub).await;
        assert!(
            recv_within(&stranger_sub, 1000).await.is_none(),
            "stranger must not see policies"
        );
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_router_refuses_a_client_without_a_trusted_certificate() {
    let (Ok(pki), Ok(other)) = (
        TestPki::generate(&["router"]),
        TestPki::generate(&["learner"]),
    ) else {
        eprintln!(
            "SKIP tls_router_refuses_a_client_without_a_trusted_certificate: openssl unavailable"
        );
        return;
    };
    within(30, async {
        let (ep, _router, _store, _handles) = tls_acl_router(&pki).await;
        // "learner" cert signed by a different CA: the mTLS handshake must fail. The client
        // gives up after 2 s here (zenoh's open blocks its thread, so a tokio timeout around
        // an open that retries forever could never fire).
        let mut files = other.files("learner");
        files.root_ca = pki.files("router").root_ca; // trusts the router, but isn't trusted
        let mut c = session::client_config(&[&ep]).unwrap();
        session::apply_tls_client(&mut c, &files).unwrap();
        c.insert_json5("connect/timeout_ms", "2000").unwrap();
        c.insert_json5("connect/exit_on_failure", "true").unwrap();
        let r = session::open(c).await;
        assert!(r.is_err(), "client with an untrusted certificate connected");
        // the right certificate connects to the same router
        let mut ok = session::client_config(&[&ep]).unwrap();
        session::apply_tls_client(&mut ok, &pki.files("router")).unwrap();
        ok.insert_json5("connect/timeout_ms", "5000").unwrap();
        ok.insert_json5("connect/exit_on_failure", "true").unwrap();
        session::open(ok).await.unwrap();
    })
    .await;
}

//! The robot's zenoh link (`deploy::net`) against a real zenoh router on 127.0.0.1:
//!
//! - `check_policy_sample` (no network): a learner-style signed policy passes; one changed
//!   file byte, a key the robot does not trust, an unsigned message, a tampered-and-re-signed
//!   file (SHA-256), another run, truncated bytes and another version are refused, each
//!   with its reason, and codec rejects are counted;
//! - a live session: policies put on `policy/final` arrive as accepted / refused events,
//!   a `policy/latest` queryable is found at start, `RobotCommand`s on the command key come
//!   out of the 1 kHz command source as velocity / h / g_c (or stop), and a full command
//!   queue drops and counts instead of blocking;
//! - a robot waiting for its first policy asks the store again until something answers: a
//!   `policy/final` queryable declared after the first ask still hands over the policy.

use broker::session;
use broker::signing::{PolicySigner, UNSIGNED};
use broker::{Codec, Limits, Meta, Policy, RejectCounters, RejectReason, RobotCommand, RunKeys};
use deploy::command::{Command, CommandSource};
use deploy::net::{check_policy_sample, LinkConfig, PolicyEvent, PolicySelect, Refusal, RobotLink};
use deploy::signing::SigningError;
use std::time::{Duration, Instant};
use zenoh::Wait;

const RUN: &str = "robot-net-test";

fn policy_file(version: u64, bias: f32) -> Vec<u8> {
    crate::common::pattern_policy_bytes(bias, |meta| meta.policy_version = version)
}

/// What the learner's `Broadcaster::publish` puts: signed file, the actors' std.
fn learner_policy(signer: &PolicySigner, file: Vec<u8>) -> Policy {
    let (signature, signer_key_id) = signer.sign(&file);
    Policy {
        signature,
        signer_key_id,
        action_std: vec![0.5; 12],
        file,
    }
}

fn encode(run: &str, version: u64, p: &Policy) -> Vec<u8> {
    Codec::new(run, Limits::default())
        .encode_to_vec(
            &Meta {
                sender: 0,
                incarnation: 1,
                policy_version: version,
                seq: version,
            },
            p,
        )
        .unwrap()
}

fn trusted() -> PolicySigner {
    PolicySigner::from_seed([7; 32])
}

fn other() -> PolicySigner {
    PolicySigner::from_seed([9; 32])
}

#[test]
fn policy_samples_are_checked() {
    let codec = Codec::new(RUN, Limits::default());
    let rejects = RejectCounters::new();
    let keys = [trusted().public_key()];
    let check = |bytes: &[u8], sel| check_policy_sample("k", bytes, &codec, &rejects, &keys, sel);

    let good = learner_policy(&trusted(), policy_file(3, 0.1));
    let p = check(&encode(RUN, 3, &good), PolicySelect::Final).unwrap();
    assert_eq!(p.header_version, 3);
    assert_eq!(p.file.meta.policy_version, 3);
    check(&encode(RUN, 3, &good), PolicySelect::Version(3)).unwrap();
    assert!(matches!(
        check(&encode(RUN, 3, &good), PolicySelect::Version(4)),
        Err(Refusal::NotSelected { want: 4, got: 3 })
    ));

    // One changed byte of the file, signature kept.
    let mut tampered = good.clone();
    let n = tampered.file.len();
    tampered.file[n - 1] ^= 0x01;
    let e = check(&encode(RUN, 3, &tampered), PolicySelect::Final).unwrap_err();
    assert!(
        matches!(e, Refusal::Check(SigningError::BadSignature)),
        "{e}"
    );
    // Tampered and re-signed by the trusted key: the SHA-256 of the tensors refuses it.
    let resigned = learner_policy(&trusted(), tampered.file.clone());
    let e = check(&encode(RUN, 3, &resigned), PolicySelect::Final).unwrap_err();
    assert!(matches!(e, Refusal::Check(SigningError::Policy(_))), "{e}");
    assert!(
        e.to_string().contains("SHA") || e.to_string().contains("sha"),
        "{e}"
    );
    // Validly signed, but by a key the robot does not trust.
    let wrong = learner_policy(&other(), policy_file(3, 0.1));
    let e = check(&encode(RUN, 3, &wrong), PolicySelect::Final).unwrap_err();
    assert!(
        matches!(e, Refusal::Check(SigningError::UntrustedKey(_))),
        "{e}"
    );
    // Claims the trusted key id, signed by another key.
    let mut forged = wrong.clone();
    forged.signer_key_id = trusted().public_key();
    let e = check(&encode(RUN, 3, &forged), PolicySelect::Final).unwrap_err();
    assert!(
        matches!(e, Refusal::Check(SigningError::BadSignature)),
        "{e}"
    );
    // Unsigned (what a learner without a signing key publishes).
    let mut unsigned = good.clone();
    (unsigned.signature, unsigned.signer_key_id) = UNSIGNED;
    let e = check(&encode(RUN, 3, &unsigned), PolicySelect::Final).unwrap_err();
    assert!(matches!(e, Refusal::Check(SigningError::Unsigned)), "{e}");

    // Codec rejects are counted, never a panic.
    let before = rejects.get(RejectReason::WrongRun);
    let e = check(&encode("another-run", 3, &good), PolicySelect::Final).unwrap_err();
    assert!(matches!(e, Refusal::Decode(_)), "{e}");
    assert_eq!(rejects.get(RejectReason::WrongRun), before + 1);
    let bytes = encode(RUN, 3, &good);
    for cut in [0, 10, 51, 52, 100, bytes.len() - 1] {
        assert!(matches!(
            check(&bytes[..cut], PolicySelect::Final),
            Err(Refusal::Decode(_))
        ));
    }
    assert!(rejects.get(RejectReason::Truncated) >= 6);
}

/// A zenoh router on a free 127.0.0.1 port and a robot link config for it (robot a1,
/// trusting [`trusted`]).
fn router_and_link(select: PolicySelect) -> (zenoh::Session, String, LinkConfig) {
    let port = crate::common::net::free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let router = zenoh::open(session::router_config(&[&ep]).unwrap())
        .wait()
        .unwrap();
    let cfg = LinkConfig {
        connect: vec![ep.clone()],
        zenoh_config: None,
        tls: None,
        run_id: RUN.into(),
        robot_id: "a1".into(),
        select,
        trusted: vec![trusted().public_key()],
        lease_ms: 3000,
        command_queue: 4,
    };
    (router, ep, cfg)
}

fn next_event(link: &RobotLink) -> PolicyEvent {
    link.recv_event(Duration::from_secs(5))
        .expect("policy event within 5 s")
}

#[test]
fn live_policy_and_command_keys() {
    let (router, ep, cfg) = router_and_link(PolicySelect::Version(5));
    let keys = RunKeys::new(RUN).unwrap();
    // A learner-style `policy/latest` queryable that exists before the robot connects.
    let latest = encode(RUN, 5, &learner_policy(&trusted(), policy_file(5, 0.2)));
    let _q = router
        .declare_queryable(keys.policy_latest())
        .callback({
            let (k, b) = (keys.policy_latest(), latest.clone());
            move |q| {
                let _ = q.reply(k.clone(), b.clone()).wait();
            }
        })
        .wait()
        .unwrap();

    let (link, cmds) = RobotLink::open(&cfg).unwrap();
    assert_eq!(link.fetch_existing(Duration::from_secs(2)), 1);
    match next_event(&link) {
        PolicyEvent::Accepted(p) => {
            assert_eq!(p.header_version, 5);
            assert_eq!(p.key, keys.policy_latest());
        }
        e => panic!("{e:?}"),
    }
    link.close();

    // Final-policy robot; a publisher in its own client session.
    let cfg = LinkConfig {
        select: PolicySelect::Final,
        ..cfg
    };
    let (link, mut cmds2) = RobotLink::open(&cfg).unwrap();
    drop(cmds);
    let publisher = zenoh::open(session::client_config(&[&ep]).unwrap())
        .wait()
        .unwrap();
    // Subscriptions propagate through the router asynchronously: retry the first put
    // until it is seen.
    let good = encode(RUN, 9, &learner_policy(&trusted(), policy_file(9, 0.3)));
    let deadline = Instant::now() + Duration::from_secs(5);
    let first = loop {
        publisher
            .put(keys.policy_final(), good.clone())
            .wait()
            .unwrap();
        if let Ok(ev) = link.recv_event(Duration::from_millis(200)) {
            break ev;
        }
        assert!(Instant::now() < deadline, "policy/final never arrived");
    };
    assert!(matches!(first, PolicyEvent::Accepted(ref p) if p.header_version == 9));
    while link.recv_event(Duration::from_millis(300)).is_ok() {}
    let mut tampered = learner_policy(&trusted(), policy_file(10, 0.3));
    tampered.file[100] ^= 0x40;
    publisher
        .put(keys.policy_final(), encode(RUN, 10, &tampered))
        .wait()
        .unwrap();
    match next_event(&link) {
        PolicyEvent::Refused { reason, .. } => assert!(reason.contains("signature"), "{reason}"),
        e => panic!("{e:?}"),
    }
    publisher
        .put(
            keys.policy_final(),
            encode(RUN, 11, &learner_policy(&other(), policy_file(11, 0.3))),
        )
        .wait()
        .unwrap();
    match next_event(&link) {
        PolicyEvent::Refused { reason, .. } => assert!(reason.contains("untrusted"), "{reason}"),
        e => panic!("{e:?}"),
    }
    publisher
        .put(keys.policy_final(), b"not a message".to_vec())
        .wait()
        .unwrap();
    assert!(matches!(next_event(&link), PolicyEvent::Refused { .. }));
    let s = link.snapshot();
    assert!(s.policies_accepted >= 1);
    assert_eq!(s.policies_refused_signature, 2);
    assert_eq!(s.policies_refused_decode, 1);

    // Commands.
    let codec = Codec::new(RUN, Limits::default());
    let cmd = |seq: u64, rc: RobotCommand| {
        codec
            .encode_to_vec(
                &Meta {
                    sender: 0,
                    incarnation: 2,
                    policy_version: 0,
                    seq,
                },
                &rc,
            )
            .unwrap()
    };
    let walk = RobotCommand {
        vx: 0.4,
        vy: 0.0,
        yaw_rate: -0.2,
        h: 0.22,
        g_c: 0.09,
        stop: false,
    };
    let key = keys.robot_cmd("a1").unwrap();
    publisher.put(key.clone(), cmd(0, walk)).wait().unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut got = Vec::new();
    while got.len() < 3 {
        assert!(Instant::now() < deadline, "command not received: {got:?}");
        match cmds2.poll() {
            Some(c) => got.push(c),
            None => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    assert_eq!(
        got,
        vec![
            Command::Velocity([0.4f32 as f64, 0.0, -0.2f32 as f64]),
            Command::Height(0.22f32 as f64),
            Command::Clearance(0.09f32 as f64)
        ]
    );
    // Other robot's key: not ours.
    publisher
        .put(keys.robot_cmd("a1-other").unwrap(), cmd(1, walk))
        .wait()
        .unwrap();
    // A bad stop byte is rejected by the codec and counted.
    let mut bad = cmd(2, walk);
    let n = bad.len();
    bad[n - 1] = 7;
    broker::msg::reseal(&mut bad);
    publisher.put(key.clone(), bad).wait().unwrap();
    publisher
        .put(key.clone(), cmd(3, RobotCommand { stop: true, ..walk }))
        .wait()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let stop = loop {
        if let Some(c) = cmds2.poll() {
            break c;
        }
        assert!(Instant::now() < deadline, "stop not received");
        std::thread::sleep(Duration::from_millis(2));
    };
    assert_eq!(stop, Command::Stop, "stop → only Stop");
    assert_eq!(cmds2.poll(), None, "the other robot's command is not ours");
    // Full queue (capacity 4, nobody polling): the rest is dropped and counted.
    for i in 0..10 {
        publisher
            .put(key.clone(), cmd(10 + i, walk))
            .wait()
            .unwrap();
    }
    let deadline = Instant::now() + Duration::from_secs(5);
    while link.snapshot().commands_queued + link.snapshot().commands_dropped_full < 12 {
        assert!(Instant::now() < deadline, "{:?}", link.snapshot());
        std::thread::sleep(Duration::from_millis(5));
    }
    let s = link.snapshot();
    assert_eq!(s.commands_queued, 2 + 4, "{s:?}");
    assert_eq!(s.commands_dropped_full, 6, "{s:?}");
    assert_eq!(s.command_rejects.get("bad_shape"), Some(&1), "{s:?}");
    let mut n = 0;
    while cmds2.poll().is_some() {
        n += 1;
    }
    assert_eq!(n, 4 * 3);
    link.close();
    let _ = publisher.close().wait();
    let _ = router.close().wait();
}

#[test]
fn a_waiting_robot_asks_the_store_again_until_it_answers() {
    let (router, _ep, cfg) = router_and_link(PolicySelect::Final);
    let keys = RunKeys::new(RUN).unwrap();
    let (link, _cmds) = RobotLink::open(&cfg).unwrap();
    // Nothing serves the final policy yet: the first ask gets nothing, and nothing is
    // published, so the subscription alone never delivers it.
    assert_eq!(link.fetch_existing(Duration::from_millis(500)), 0);
    // The store comes up: a queryable that only answers, counting the asks.
    let asks = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let good = encode(RUN, 4, &learner_policy(&trusted(), policy_file(4, 0.1)));
    let _q = router
        .declare_queryable(keys.policy_final())
        .callback({
            let (k, b, asks) = (keys.policy_final(), good.clone(), asks.clone());
            move |q| {
                asks.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let _ = q.reply(k.clone(), b.clone()).wait();
            }
        })
        .wait()
        .unwrap();
    assert!(
        link.recv_event(Duration::from_millis(1500)).is_err(),
        "a policy arrived without being asked for"
    );
    let every = Duration::from_millis(300);
    let deadline = Instant::now() + Duration::from_secs(10);
    let ev = loop {
        if let Ok(ev) = link.recv_event_asking(Duration::from_millis(100), every) {
            break ev;
        }
        assert!(Instant::now() < deadline, "the store was never asked again");
    };
    assert!(
        matches!(ev, PolicyEvent::Accepted(ref p) if p.header_version == 4),
        "{ev:?}"
    );
    // Once something answered, waiting asks no more.
    let n = asks.load(std::sync::atomic::Ordering::SeqCst);
    assert!(n >= 1);
    let t = Instant::now();
    while t.elapsed() < every * 4 {
        assert!(link
            .recv_event_asking(Duration::from_millis(100), every)
            .is_err());
    }
    assert_eq!(asks.load(std::sync::atomic::Ordering::SeqCst), n);
    link.close();
}

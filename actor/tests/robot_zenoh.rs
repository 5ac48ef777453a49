//! End to end with real processes on 127.0.0.1: the `deploy run` binary drives the `sim-a1`
//! binary over UDP, takes its policy and commands from a zenoh router in this test.
//!
//! - `zenoh_policy_refusals_walk_height_and_stop`: a tampered policy (one byte) and one
//!   signed by an untrusted key are refused (stderr reason, `/fsm` log, JSON counters);
//!   the learner-style signed `policy/final` is taken, the robot stands up and runs the
//!   policy; a `RobotCommand` with h = 0.22 lowers the height used (`/cpg` h, the
//!   simulated trunk); `stop` puts it in damping;
//! - `mcap_readback_and_fault_latency`: `deploy run --policy <signed file>` and an injected
//!   roll fault; the run's MCAP read back with the `mcap` crate: every channel with its
//!   schema, ≈ 1 kHz / 100 Hz message counts for the run's duration, and the damping
//!   transition within 10 ms (log time) of the first LowState beyond the tilt limit.
//!
//! The `deploy` binary is taken from the same target directory (built by
//! `cargo test --workspace`; built here with `$CARGO build --release -p deploy --bin
//! deploy` when missing or older than the sources). Timeouts that are not under test are
//! relaxed (`--state-timeout-ms 100`, `--policy-timeout-periods 10`): the 2-core CI box is
//! shared and not real-time.

use crate::common;
use crate::net::{free_port, tmpdir};

use broker::session;
use broker::signing::PolicySigner;
use broker::{Codec, Limits, Meta, Policy, RobotCommand, RunKeys};
use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

static SERIAL: Mutex<()> = Mutex::new(());

fn newest(p: &Path, best: &mut std::time::SystemTime) {
    if let Ok(rd) = std::fs::read_dir(p) {
        for e in rd.flatten() {
            newest(&e.path(), best);
        }
    } else if let Ok(t) = p.metadata().and_then(|m| m.modified()) {
        *best = (*best).max(t);
    }
}

fn deploy_bin() -> PathBuf {
    static BIN: Mutex<Option<PathBuf>> = Mutex::new(None);
    let mut g = BIN.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(b) = g.as_ref() {
        return b.clone();
    }
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(Path::parent).unwrap().to_path_buf();
    let bin = dir.join("deploy");
    let ws = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut src = std::time::UNIX_EPOCH;
    for c in [
        "deploy/src",
        "broker/src",
        "deploy/Cargo.toml",
        "broker/Cargo.toml",
    ] {
        newest(&ws.join(c), &mut src);
    }
    let fresh = bin
        .metadata()
        .and_then(|m| m.modified())
        .is_ok_and(|t| t >= src);
    if !fresh {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let st = Command::new(cargo)
            .args(["build", "--release", "-p", "deploy", "--bin", "deploy"])
            .arg("--manifest-path")
            .arg(ws.join("Cargo.toml"))
            .env("CARGO_TARGET_DIR", dir.parent().unwrap())
            .status()
            .expect("cargo build deploy");
        assert!(st.success(), "building deploy failed");
    }
    *g = Some(bin.clone());
    bin
}

fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut it = s.chars().peekable();
    while let Some(c) = it.next() {
        if c == '\u{1b}' {
            for d in it.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

struct DeployProc {
    child: Child,
    stdin: Option<ChildStdin>,
    stderr: Arc<Mutex<Vec<String>>>,
    stdout: Arc<Mutex<Vec<String>>>,
}

impl DeployProc {
    fn spawn(args: &[String]) -> Self {
        let mut child = Command::new(deploy_bin())
            .arg("run")
            .arg("--uncalibrated") // sim-a1 reports Newtons
            .args(args)
            .env("RUST_LOG", "info,zenoh=warn")
            .env("NO_COLOR", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn deploy");
        let stdin = child.stdin.take();
        let (stderr, stdout) = (
            Arc::new(Mutex::new(Vec::new())),
            Arc::new(Mutex::new(Vec::new())),
        );
        let (e2, o2) = (stderr.clone(), stdout.clone());
        let err = child.stderr.take().unwrap();
        let out = child.stdout.take().unwrap();
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                let l = strip_ansi(&l);
                eprintln!("deploy| {l}");
                e2.lock().unwrap().push(l);
            }
        });
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                o2.lock().unwrap().push(l);
            }
        });
        Self {
            child,
            stdin,
            stderr,
            stdout,
        }
    }

    fn count(&self, pat: &[&str]) -> usize {
        self.stderr
            .lock()
            .unwrap()
            .iter()
            .filter(|l| pat.iter().all(|p| l.contains(p)))
            .count()
    }

    /// Wait until `n` stderr lines contain every pattern of `pat`.
    fn wait_for(&mut self, pat: &[&str], n: usize, timeout_s: f64) {
        let deadline = Instant::now() + Duration::from_secs_f64(timeout_s);
        while self.count(pat) < n {
            assert!(
                Instant::now() < deadline,
                "deploy never logged {pat:?} ({n}×) within {timeout_s} s"
            );
            if let Ok(Some(st)) = self.child.try_wait() {
                panic!("deploy exited early ({st}) waiting for {pat:?}");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn line(&mut self, l: &str) {
        if let Some(i) = self.stdin.as_mut() {
            let _ = writeln!(i, "{l}");
            let _ = i.flush();
        }
    }

    /// `quit` on stdin, wait for the exit, return the final JSON line.
    fn quit(mut self) -> serde_json::Value {
        self.line("quit");
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                assert!(st.success(), "deploy exit status {st}");
                break;
            }
            assert!(Instant::now() < deadline, "deploy did not exit after quit");
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(100));
        let out = self.stdout.lock().unwrap();
        let last = out.last().expect("a JSON summary line");
        serde_json::from_str(last).expect("JSON summary")
    }
}

impl Drop for DeployProc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn common_args(sim: &common::SimProc, log: &Path) -> Vec<String> {
    [
        "--robot",
        &sim.addr.to_string(),
        "--local-ip",
        "127.0.0.1",
        "--local-port",
        "0",
        "--autostart",
        "--stand-up-s",
        "1.0",
        "--state-timeout-ms",
        "100",
        "--policy-timeout-periods",
        "10",
        "--seconds",
        "40",
        "--log",
        log.to_str().unwrap(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// One MCAP message.
struct Msg {
    topic: String,
    schema: String,
    t: f64,
    json: serde_json::Value,
}

fn read_mcap(path: &Path) -> Vec<Msg> {
    let buf = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&buf)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            Msg {
                topic: m.channel.topic.clone(),
                schema: m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                t: m.log_time as f64 * 1e-9,
                json: serde_json::from_slice(&m.data).unwrap(),
            }
        })
        .collect()
}

fn fsm_texts(msgs: &[Msg]) -> Vec<(f64, String)> {
    msgs.iter()
        .filter(|m| m.topic == "/fsm")
        .map(|m| (m.t, m.json["message"].as_str().unwrap_or("").to_string()))
        .collect()
}

const RUN: &str = "robot-e2e";

fn encode_policy(p: &Policy, version: u64) -> Vec<u8> {
    Codec::new(RUN, Limits::default())
        .encode_to_vec(
            &Meta {
                sender: 0,
                incarnation: 77,
                policy_version: version,
                seq: version,
            },
            p,
        )
        .unwrap()
}

fn encode_cmd(rc: &RobotCommand, seq: u64) -> Vec<u8> {
    Codec::new(RUN, Limits::default())
        .encode_to_vec(
            &Meta {
                sender: 0,
                incarnation: 78,
                policy_version: 0,
                seq,
            },
            rc,
        )
        .unwrap()
}

#[test]
fn zenoh_policy_refusals_walk_height_and_stop() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tmpdir("robot-zenoh");
    let sim = common::SimProc::spawn(true, 50);
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let router = zenoh::open(session::router_config(&[&ep]).unwrap())
        .wait()
        .unwrap();
    let keys = RunKeys::new(RUN).unwrap();
    let learner = PolicySigner::from_seed([3; 32]);
    let stranger = PolicySigner::from_seed([4; 32]);
    let log = dir.join("run.mcap");
    let mut args = vec![
        "--zenoh".to_string(),
        ep.clone(),
        "--run".into(),
        RUN.into(),
        "--robot-id".into(),
        "a1-test".into(),
        "--trusted-key".into(),
        broker::signing::to_hex(&learner.public_key()),
    ];
    args.extend(common_args(&sim, &log));
    let mut deploy = DeployProc::spawn(&args);
    deploy.wait_for(&["robot subscribed"], 1, 30.0);

    let mut file = common::random_policy(7);
    file.meta.policy_version = 42;
    let bytes = file.to_bytes().unwrap();
    let signed = |s: &PolicySigner, file: Vec<u8>| {
        let (signature, signer_key_id) = s.sign(&file);
        Policy {
            signature,
            signer_key_id,
            action_std: vec![0.3; 12],
            file,
        }
    };
    // One changed byte (after signing). Repeated until seen: the subscription reaches the
    // router asynchronously.
    let mut tampered = signed(&learner, bytes.clone());
    let n = tampered.file.len();
    tampered.file[n - 3] ^= 0x01;
    let deadline = Instant::now() + Duration::from_secs(10);
    while deploy.count(&["policy refused"]) == 0 {
        router
            .put(keys.policy_final(), encode_policy(&tampered, 42))
            .wait()
            .unwrap();
        assert!(Instant::now() < deadline, "no refusal seen");
        std::thread::sleep(Duration::from_millis(200));
    }
    deploy.wait_for(&["policy refused", "signature verification failed"], 1, 5.0);
    let wrong_key = signed(&stranger, bytes.clone());
    router
        .put(keys.policy_final(), encode_policy(&wrong_key, 42))
        .wait()
        .unwrap();
    deploy.wait_for(&["policy refused", "untrusted key"], 1, 5.0);
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        deploy.count(&["safety transition"]) == 0,
        "nothing runs before a verified policy"
    );

    // The good one: picked up, stands up, runs the policy.
    router
        .put(
            keys.policy_final(),
            encode_policy(&signed(&learner, bytes), 42),
        )
        .wait()
        .unwrap();
    deploy.wait_for(&["policy accepted"], 1, 5.0);
    deploy.wait_for(&["stand_up → policy"], 1, 10.0);
    std::thread::sleep(Duration::from_secs(2));
    assert_eq!(deploy.count(&["→ damping"]), 0, "no fault while walking");
    let t = sim.last_truth().unwrap();
    assert!(
        !t.fallen && t.pos[2] > 0.25,
        "standing/walking trunk {:?}",
        t.pos
    );
    let z_before = t.pos[2];

    // h 0.22 over the command key.
    let cmd_key = keys.robot_cmd("a1-test").unwrap();
    let low = RobotCommand {
        vx: 0.2,
        vy: 0.0,
        yaw_rate: 0.0,
        h: 0.22,
        g_c: 0.07,
        stop: false,
    };
    router
        .put(cmd_key.clone(), encode_cmd(&low, 0))
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_millis(2000));
    let t = sim.last_truth().unwrap();
    eprintln!("trunk z {z_before:.3} → {:.3} after h 0.22", t.pos[2]);
    assert!(!t.fallen);
    // Same band as robot_runtime's h test (trunk ≈ h + 0.02, sagging under load), and a
    // clear drop from the 0.30 stance.
    assert!(
        t.pos[2] < 0.22 + 0.05 && t.pos[2] < z_before - 0.02,
        "trunk did not lower: {z_before} → {}",
        t.pos[2]
    );
    assert_eq!(
        deploy.count(&["→ damping"]),
        0,
        "no fault after the h change"
    );

    // stop → damping.
    router
        .put(
            cmd_key.clone(),
            encode_cmd(&RobotCommand { stop: true, ..low }, 1),
        )
        .wait()
        .unwrap();
    deploy.wait_for(&["policy → damping", "operator stop"], 1, 5.0);
    let summary = deploy.quit();
    eprintln!("summary {summary}");
    let z = &summary["zenoh"];
    assert_eq!(z["policies_accepted"], 1, "{z}");
    assert!(
        z["policies_refused_signature"].as_u64().unwrap() >= 2,
        "{z}"
    );
    assert!(z["commands_queued"].as_u64().unwrap() >= 2, "{z}");
    assert_eq!(summary["policy_version"], 42);
    assert_eq!(summary["final_mode"], "damping");

    let msgs = read_mcap(&log);
    let fsm = fsm_texts(&msgs);
    eprintln!("/fsm: {fsm:?}");
    let has = |p: &str| fsm.iter().any(|(_, m)| m.contains(p));
    assert!(has("signature verification failed"), "{fsm:?}");
    assert!(has("untrusted key"), "{fsm:?}");
    assert!(has("policy v42 accepted"), "{fsm:?}");
    assert!(
        has("passive → stand_up") && has("stand_up → policy"),
        "{fsm:?}"
    );
    assert!(has("policy → damping") && has("operator stop"), "{fsm:?}");
    // The height used, from /cpg: 0.30 before the command, 0.22 (rate-limited) after.
    let cpg: Vec<(f64, f64, f64)> = msgs
        .iter()
        .filter(|m| m.topic == "/cpg")
        .map(|m| {
            (
                m.t,
                m.json["h"].as_f64().unwrap(),
                m.json["theta"][0].as_f64().unwrap(),
            )
        })
        .collect();
    let h0 = cpg.first().unwrap().1;
    let h_end = cpg.last().unwrap().1;
    assert!((h0 - 0.30).abs() < 1e-6, "h at start {h0}");
    assert!(
        (h_end - 0.22f32 as f64).abs() < 1e-6,
        "h at the end {h_end}"
    );
    // The oscillators ran while walking (θ of FR moved).
    let (lo, hi) = cpg
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), c| (a.min(c.2), b.max(c.2)));
    assert!(hi - lo > 0.5, "θ range {lo}..{hi}");
    let _ = router.close().wait();
}

#[test]
fn mcap_readback_and_fault_latency() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tmpdir("robot-mcap");
    let mut sim = common::SimProc::spawn(true, 0);
    // A policy file signed with deploy's own tools (`deploy keygen` / `deploy sign`).
    let policy = dir.join("p.safetensors");
    common::random_policy(11).write_atomic(&policy).unwrap();
    let key = deploy::signing::generate_key().unwrap();
    let pub_path = deploy::signing::write_keypair(&key, &dir.join("key")).unwrap();
    deploy::signing::sign_file(&policy, &key).unwrap();
    let log = dir.join("run.mcap");
    let mut args: Vec<String> = vec![
        "--policy".into(),
        policy.to_str().unwrap().into(),
        "--pubkey".into(),
        pub_path.to_str().unwrap().into(),
    ];
    args.extend(common_args(&sim, &log));
    let mut deploy = DeployProc::spawn(&args);
    deploy.wait_for(&["stand_up → policy"], 1, 30.0);
    std::thread::sleep(Duration::from_millis(1500));
    sim.control("tip 1.0");
    deploy.wait_for(&["policy → damping", "tilt"], 1, 5.0);
    std::thread::sleep(Duration::from_millis(300));
    let summary = deploy.quit();
    eprintln!("summary {summary}");
    let ticks = summary["ticks"].as_u64().unwrap();
    let dropped = summary["log_dropped"].as_u64().unwrap();

    let msgs = read_mcap(&log);
    let mut by_topic: BTreeMap<&str, (usize, &str, f64, f64)> = BTreeMap::new();
    for m in &msgs {
        let e = by_topic
            .entry(&m.topic)
            .or_insert((0, &m.schema, f64::MAX, f64::MIN));
        e.0 += 1;
        e.2 = e.2.min(m.t);
        e.3 = e.3.max(m.t);
    }
    for (topic, (n, schema, t0, t1)) in &by_topic {
        eprintln!("{topic}: {n} messages, schema {schema}, {t0:.3}..{t1:.3} s");
    }
    for (topic, schema) in [
        ("/lowstate", "cpgrl.LowState"),
        ("/lowcmd", "cpgrl.LowCmd"),
        ("/cpg", "cpgrl.CpgState"),
        ("/estimator", "cpgrl.Estimate"),
        ("/timing", "cpgrl.Timing"),
        ("/observation", "cpgrl.Observation"),
        ("/action", "cpgrl.Action"),
        ("/fsm", "foxglove.Log"),
        ("/tf", "foxglove.FrameTransforms"),
    ] {
        let (n, s, ..) = by_topic
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} missing"));
        assert_eq!(*s, schema, "{topic}");
        assert!(*n > 0, "{topic}");
    }
    // Counts for the duration: 1 kHz ticks (5 records per tick), /tf every 10th tick,
    // policy at 100 Hz.
    let (n_ls, _, t0, t1) = by_topic["/lowstate"];
    let dur = t1 - t0;
    let rate = n_ls as f64 / dur;
    assert!(dur > 2.0, "run of {dur} s");
    assert!(
        (850.0..=1010.0).contains(&rate),
        "/lowstate at {rate:.0} Hz"
    );
    for t in ["/lowcmd", "/cpg", "/estimator", "/timing"] {
        assert_eq!(by_topic[t].0, n_ls, "{t}: one per tick");
    }
    let n_tf = by_topic["/tf"].0;
    assert!(
        n_tf.abs_diff(n_ls.div_ceil(10)) <= 1,
        "/tf {n_tf} vs {n_ls}"
    );
    let pol = by_topic["/action"].0 as f64 / dur;
    assert!((70.0..=102.0).contains(&pol), "/action at {pol:.0} Hz");
    assert!(
        n_ls as u64 <= ticks && n_ls as u64 + dropped >= ticks,
        "{n_ls} logged ticks of {ticks} with {dropped} dropped records"
    );

    // Fault latency from log times: first LowState beyond the tilt limit → damping.
    let roll = |j: &serde_json::Value| {
        let q: Vec<f64> = (0..4)
            .map(|i| j["quaternion"][i].as_f64().unwrap())
            .collect();
        let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
        (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y))
    };
    let fault_t = msgs
        .iter()
        .find(|m| m.topic == "/lowstate" && roll(&m.json).abs() > 0.8)
        .expect("a LowState beyond the tilt limit")
        .t;
    let fsm = fsm_texts(&msgs);
    let (damp_t, why) = fsm
        .iter()
        .find(|(_, m)| m.contains("→ damping"))
        .expect("damping in /fsm")
        .clone();
    eprintln!(
        "fault at {fault_t:.4} s, damping at {damp_t:.4} s ({why}): {:.2} ms",
        (damp_t - fault_t) * 1e3
    );
    assert!(why.contains("tilt"), "{why}");
    assert!(
        damp_t >= fault_t && damp_t - fault_t <= 0.010,
        "damping {:.2} ms after the fault",
        (damp_t - fault_t) * 1e3
    );
    // After the transition every command is damping (Kp 0).
    let after: Vec<&Msg> = msgs
        .iter()
        .filter(|m| m.topic == "/lowcmd" && m.t > damp_t)
        .collect();
    assert!(!after.is_empty());
    assert!(after.iter().all(|m| m.json["kp"]
        .as_array()
        .unwrap()
        .iter()
        .all(|k| k.as_f64() == Some(0.0))));
}

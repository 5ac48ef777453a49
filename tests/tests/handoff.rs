//! The hand-offs a user meets after training, with real processes on 127.0.0.1:
//!
//! - **late robot over mTLS with the ACL on**: `broker` (the shipped TLS + ACL config, a
//!   policy store on disk), `learner local --connect` with signing, two actor processes,
//!   every process on its own certificate; the learner exits, and only then `deploy run
//!   --zenoh … --trusted-key …` (no `--policy`) gets the signed final policy from the
//!   router's store, stands and walks `sim-a1` under an operator's zenoh command — again
//!   after a router restart. An actor certificate cannot replace the final policy, a
//!   certificate the ACL does not name gets nothing, a TLS endpoint without a certificate
//!   is refused before anything is sent, an unknown run id is an error, and a tampered
//!   stored policy is refused by the robot.
//! - **preemption**: SIGTERM mid-run leaves `"final": false` and no `policy/final`;
//!   `--resume` finishes the run and publishes it once.

use broker::msg::{Codec, Limits, Outbox, Policy, RobotCommand};
use broker::session;
use cpgrl_e2e::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// A training config: the README's recipe, warm-started from the shipped forward policy so a
/// two-iteration run still walks, 64 envs.
fn warm_config(dir: &Path, iterations: u64) -> PathBuf {
    let ws = workspace();
    let text = format!(
        "extends = \"{base}\"\nname = \"handoff\"\nout_dir = \"{out}\"\nnum_envs = 64\n\
         max_iterations = {iterations}\nmax_minutes = 0\nsave_interval = 1\naverage_snapshots = 0\n\
         init_policy = \"{init}\"\n",
        base = ws.join("configs/train/forward_cpu.toml").display(),
        out = dir.join("run").display(),
        init = ws
            .join("configs/policies/forward_full.safetensors")
            .display(),
    );
    let p = dir.join("train.toml");
    std::fs::write(&p, text).expect("config");
    p
}

/// The shipped secured router config with the certificate paths of `pki`.
fn router_config(dir: &Path, pki: &broker::TlsLayout) -> PathBuf {
    let text = std::fs::read_to_string(workspace().join("configs/zenoh/router-tls-acl.json5"))
        .expect("router-tls-acl.json5");
    assert!(text.contains("/etc/cpgrl/tls/router.pem"));
    let text = text.replace("/etc/cpgrl/tls/", &format!("{}/", pki.dir.display()));
    let p = dir.join("router.json5");
    std::fs::write(&p, text).expect("router config");
    p
}

fn tls_args(pki: &broker::TlsLayout, role: &str) -> Vec<String> {
    let f = pki.files(role);
    vec![
        "--tls-ca".into(),
        f.root_ca.display().to_string(),
        "--tls-cert".into(),
        f.cert.display().to_string(),
        "--tls-key".into(),
        f.key.display().to_string(),
    ]
}

/// Publish `vx` as an operator over zenoh every 100 ms until dropped.
struct Operator {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Operator {
    fn start(cfg: zenoh::Config, run: &str, robot: &str, vx: f32) -> Operator {
        let stop = Arc::new(AtomicBool::new(false));
        let keys = broker::RunKeys::new(run).unwrap();
        let key = keys.robot_cmd(robot).unwrap();
        let codec = Codec::new(run, Limits::default());
        let thread = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let s = zenoh::open(cfg).wait().expect("operator session");
                let mut out = Outbox::new(codec, 0, broker::new_incarnation());
                while !stop.load(Ordering::Relaxed) {
                    let c = RobotCommand {
                        vx,
                        vy: 0.0,
                        yaw_rate: 0.0,
                        h: 0.30,
                        g_c: 0.07,
                        stop: false,
                    };
                    if let Ok(b) = out.encode_to_vec(0, &c) {
                        let _ = s.put(key.clone(), b).wait();
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
                let _ = s.close().wait();
            })
        };
        Operator {
            stop,
            thread: Some(thread),
        }
    }
}

impl Drop for Operator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// `sim-a1` on a free port, printing its ground truth every 500 steps.
fn sim_a1(dir: &Path, bins: &Bins, name: &str) -> (Proc, String) {
    let addr = format!("127.0.0.1:{}", free_udp_port());
    let p = Proc::spawn(
        dir,
        name,
        &bins.sim_a1,
        &args(&["--bind", &addr, "--truth-every", "500"]),
    )
    .expect("sim-a1");
    (p, addr)
}

struct Secure {
    dir: PathBuf,
    bins: Bins,
    pki: broker::TlsLayout,
    endpoint: String,
    store: PathBuf,
    router_cfg: PathBuf,
    key_pub: PathBuf,
}

impl Secure {
    fn router(&self, name: &str) -> Proc {
        let mut p = Proc::spawn(
            &self.dir,
            name,
            &self.bins.broker,
            &args(&[
                "--config",
                &self.router_cfg.display().to_string(),
                "--listen",
                &self.endpoint,
                "--store",
                &self.store.display().to_string(),
            ]),
        )
        .expect("router");
        // Its store answers queries from the moment it logs this line.
        p.wait_log("broker router up", 30).expect("router up");
        p
    }

    fn deploy(&self, name: &str, role: Option<&str>, run: &str, extra: &[&str]) -> Proc {
        let mut a = args(&[
            "run",
            // sim-a1 reports Newtons.
            "--uncalibrated",
            "--zenoh",
            &self.endpoint,
            "--run",
            run,
            "--trusted-key",
            &self.key_pub.display().to_string(),
        ]);
        if let Some(r) = role {
            a.extend(tls_args(&self.pki, r));
        }
        a.extend(args(extra));
        Proc::spawn(&self.dir, name, &self.bins.deploy, &a).expect("deploy")
    }

    fn client(&self, role: &str) -> zenoh::Config {
        let mut c = session::client_config(&[&self.endpoint]).unwrap();
        session::apply_tls_client(&mut c, &self.pki.files(role)).unwrap();
        c
    }
}

fn log_text(p: &Proc) -> String {
    std::fs::read_to_string(&p.log).unwrap_or_default()
}

/// Run a deploy that must walk the simulated A1: it stands up, runs the policy and the base
/// moves forward at least `min_m` without a fall; returns the deploy's result line.
fn walks(s: &Secure, name: &str, run: &str, min_m: f64) -> Value {
    let (mut sim, addr) = sim_a1(&s.dir, &s.bins, &format!("{name}-sim"));
    let _op = Operator::start(s.client("operator"), run, "a1", 0.5);
    let mut d = s.deploy(
        name,
        Some("deploy-a1"),
        run,
        &[
            "--robot",
            &addr,
            "--local-port",
            "0",
            "--autostart",
            "--seconds",
            "9",
            "--policy-wait",
            "20",
            // sim-a1's 1 kHz clock is a sleep loop on the same two loaded cores: a state
            // 11 ms late is a scheduling hiccup here, not the hand-off under test.
            "--state-timeout-ms",
            "100",
        ],
    );
    let st = d.wait_exit(60).expect("deploy exits");
    let out = log_text(&d);
    assert!(st.success(), "{name}: deploy failed\n{}", d.tail());
    let line = last_json(&out).unwrap_or_else(|| panic!("{name}: no result line\n{out}"));
    sim.kill9();
    let (dx, fell) = travelled(&sim.log);
    assert!(
        out.contains("policy accepted: signature and SHA-256 verified"),
        "{name}: {out}"
    );
    let tr: Vec<&str> = line["transitions"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    assert!(
        tr.iter().any(|t| t.starts_with("stand_up → policy")),
        "{name}: the policy never ran: {tr:?}"
    );
    // The only damping is the one at the end of --seconds.
    let damping: Vec<usize> = (0..tr.len())
        .filter(|&i| tr[i].contains("→ damping"))
        .collect();
    assert!(
        damping.len() <= 1 && damping.iter().all(|&i| i + 1 == tr.len()),
        "{name}: {tr:?}"
    );
    assert!(
        !fell && dx >= min_m,
        "{name}: the robot went {dx:.2} m (fell: {fell})\n{line}"
    );
    line
}

#[test]
fn late_robot_over_mtls_gets_the_stored_final_policy() {
    let _g = serial();
    let t0 = Instant::now();
    let bins = bins().expect("binaries");
    let dir = scratch("late-robot");
    let roles = [
        "router",
        "learner",
        "actor-0",
        "actor-1",
        "deploy-a1",
        "operator",
        "stranger",
    ];
    let pki = match make_certs(&dir.join("tls"), &roles) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("SKIP late_robot_over_mtls_gets_the_stored_final_policy: {e}");
            return;
        }
    };
    let key = dir.join("signing.key");
    let (st, out) = run_to_end(
        &dir,
        "keygen",
        &bins.deploy,
        &args(&["keygen", "--out", &key.display().to_string()]),
        20,
    )
    .unwrap();
    assert!(st.success(), "{out}");
    let s = Secure {
        endpoint: format!("tls/127.0.0.1:{}", free_port()),
        store: dir.join("store"),
        router_cfg: router_config(&dir, &pki),
        key_pub: dir.join("signing.key.pub"),
        dir: dir.clone(),
        bins,
        pki,
    };
    let config = warm_config(&dir, 2);
    let run = "late-robot";

    // Bad input first: nothing is opened or sent.
    let mut no_cert = s.deploy(
        "deploy-no-cert",
        None,
        run,
        &["--dry-run", "--seconds", "1"],
    );
    assert!(!no_cert.wait_exit(20).unwrap().success());
    assert!(
        log_text(&no_cert).contains("tls"),
        "no certificate: {}",
        no_cert.tail()
    );
    let mut bad_path = s.deploy(
        "deploy-bad-path",
        None,
        run,
        &[
            "--tls-ca",
            "/nonexistent/ca.pem",
            "--tls-cert",
            "/nonexistent/c.pem",
            "--tls-key",
            "/nonexistent/c.key",
            "--dry-run",
        ],
    );
    assert!(!bad_path.wait_exit(20).unwrap().success());
    assert!(
        log_text(&bad_path).contains("/nonexistent/ca.pem"),
        "{}",
        bad_path.tail()
    );

    let garbled = dir.join("garbled.json5");
    std::fs::write(&garbled, "{ connect: ").unwrap();
    for (name, file) in [
        (
            "deploy-missing-config",
            "/nonexistent/client.json5".to_string(),
        ),
        ("deploy-garbled-config", garbled.display().to_string()),
    ] {
        let mut d = s.deploy(
            name,
            Some("deploy-a1"),
            run,
            &["--zenoh-config", &file, "--dry-run"],
        );
        assert!(!d.wait_exit(20).unwrap().success());
        assert!(log_text(&d).contains(&file), "{name}: {}", d.tail());
    }

    let mut router = s.router("router");
    // Train: learner and actors each on their own certificate; the learner exits.
    let (st, out) = run_to_end(
        &dir,
        "learner",
        &s.bins.learner,
        &args(&[
            "local",
            "--config",
            &config.display().to_string(),
            "--connect",
            &s.endpoint,
            "--tls-ca",
            &s.pki.ca.display().to_string(),
            "--tls-dir",
            &s.pki.dir.display().to_string(),
            "--run",
            run,
            "--sign-key",
            &key.display().to_string(),
            "--actors",
            "2",
            "--quiet",
        ]),
        300,
    )
    .unwrap();
    assert!(st.success(), "learner failed\n{out}");
    let result = last_json(&out).expect("learner result line");
    assert_eq!(result["final"], true, "{result}");
    let final_version = result["policy_version"].as_u64().unwrap();
    assert!(final_version >= 2, "{result}");
    assert!(s.store.join(run).join("final.msg").is_file());

    // An actor certificate cannot replace the final policy (the ACL refuses its put).
    {
        let actor = zenoh::open(s.client("actor-0")).wait().unwrap();
        let keys = broker::RunKeys::new(run).unwrap();
        let forged = Outbox::new(Codec::new(run, Limits::default()), 0, 1)
            .encode_to_vec(
                final_version + 100,
                &Policy {
                    signature: [0; 64],
                    signer_key_id: [0; 32],
                    action_std: vec![],
                    file: vec![1; 64],
                },
            )
            .unwrap();
        for _ in 0..5 {
            actor
                .put(keys.policy_final(), forged.clone())
                .wait()
                .unwrap();
        }
        std::thread::sleep(Duration::from_millis(500));
        actor.close().wait().unwrap();
    }

    // The robot starts after training ended: the store hands it the signed final policy.
    let line = walks(&s, "deploy-late", run, 2.0);
    assert_eq!(
        line["policy_version"].as_u64(),
        Some(final_version),
        "{line}"
    );
    assert_eq!(line["policy_final"], true);

    // A certificate the ACL does not name: its subscription and query get nothing.
    let mut stranger = s.deploy(
        "deploy-stranger",
        Some("stranger"),
        run,
        &["--dry-run", "--policy-wait", "4"],
    );
    assert!(!stranger.wait_exit(30).unwrap().success());
    assert!(
        log_text(&stranger).contains("no verified policy within"),
        "{}",
        stranger.tail()
    );

    // An unknown run id: one line, exit non-zero, nothing sent.
    let mut unknown = s.deploy(
        "deploy-unknown",
        Some("deploy-a1"),
        "no-such-run",
        &["--dry-run"],
    );
    assert!(!unknown.wait_exit(30).unwrap().success());
    let text = log_text(&unknown);
    assert!(
        text.contains("unknown run") && text.contains(run),
        "{}",
        unknown.tail()
    );

    // Router restart: the store is read back from disk. A robot that started while the
    // router was down connects when it is back and gets the final policy from the store.
    router.signal("TERM").unwrap();
    router.wait_exit(20).unwrap();
    let mut early = s.deploy(
        "deploy-before-router",
        Some("deploy-a1"),
        run,
        &["--dry-run", "--seconds", "1", "--policy-wait", "40"],
    );
    std::thread::sleep(Duration::from_secs(1));
    assert!(early.running(), "{}", early.tail());
    let mut router = s.router("router-2");
    assert!(early.wait_exit(60).unwrap().success(), "{}", early.tail());
    let text = log_text(&early);
    assert!(
        text.contains("policy accepted: signature and SHA-256 verified"),
        "{text}"
    );
    assert_eq!(
        last_json(&text).expect("result line")["policy_version"].as_u64(),
        Some(final_version)
    );
    let line = walks(&s, "deploy-after-restart", run, 2.0);
    assert_eq!(line["policy_version"].as_u64(), Some(final_version));

    // Tamper with the stored policy (a well-formed message, one byte of the file changed):
    // the robot refuses it and sends nothing.
    router.signal("TERM").unwrap();
    router.wait_exit(20).unwrap();
    let path = s.store.join(run).join("final.msg");
    let bytes = std::fs::read(&path).unwrap();
    let codec = Codec::new(run, Limits::default());
    let (h, mut p) = codec.decode_as::<Policy>(&bytes).unwrap();
    let mid = p.file.len() / 2;
    p.file[mid] ^= 0x40;
    let tampered = Outbox::new(codec, h.sender, h.incarnation)
        .encode_to_vec(h.policy_version, &p)
        .unwrap();
    std::fs::write(&path, tampered).unwrap();
    let _router = s.router("router-3");
    let mut d = s.deploy(
        "deploy-tampered",
        Some("deploy-a1"),
        run,
        &["--dry-run", "--policy-wait", "5"],
    );
    assert!(!d.wait_exit(30).unwrap().success());
    let text = log_text(&d);
    assert!(text.contains("policy refused"), "{}", d.tail());
    assert!(!text.contains("policy accepted"), "{}", d.tail());
    eprintln!("test took {:.1} s", t0.elapsed().as_secs_f64());
}

#[test]
fn preempted_run_publishes_no_final_policy_until_resumed() {
    let _g = serial();
    let t0 = Instant::now();
    let bins = bins().expect("binaries");
    let dir = scratch("preempt");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let store = dir.join("store");
    let config = small_config(&dir, 32, 400, 1);
    let run = "preempt";
    let mut router = Proc::spawn(
        &dir,
        "router",
        &bins.broker,
        &args(&[
            "--listen",
            &endpoint,
            "--store",
            &store.display().to_string(),
        ]),
    )
    .unwrap();
    router.wait_log("broker router up", 30).unwrap();
    let learner = |name: &str, extra: &[&str]| {
        let mut a = args(&[
            "local",
            "--config",
            &config.display().to_string(),
            "--connect",
            &endpoint,
            "--run",
            run,
            "--actors",
            "2",
            "--quiet",
        ]);
        a.extend(args(extra));
        Proc::spawn(&dir, name, &bins.learner, &a).unwrap()
    };
    let run_dir = dir.join("run");
    let mut l = learner("learner", &[]);
    wait_status(&run_dir, 120, "iteration 3", |s| {
        s["iteration"].as_u64() >= Some(3)
    })
    .unwrap();
    l.signal("TERM").unwrap();
    assert!(l.wait_exit(60).unwrap().success(), "{}", l.tail());
    let meta = |p: &Path| deploy::policy::PolicyFile::load(p).unwrap().meta;
    let policy = run_dir.join("policy.safetensors");
    assert!(
        !meta(&policy).is_final(),
        "an interrupted run wrote a final policy"
    );
    let result = last_json(&log_text(&l)).expect("result line");
    assert_eq!(result["final"], false, "{result}");
    assert!(!store.join(run).join("final.msg").exists());
    assert!(store.join(run).join("latest.msg").exists());
    let stopped_at = result["iterations"].as_u64().unwrap();
    assert!(stopped_at < 400);

    // Resume with a budget just past where it stopped: it finishes and publishes once.
    let until = (stopped_at + 2).to_string();
    let mut l = learner("learner-resume", &["--resume", "--iterations", &until]);
    assert!(l.wait_exit(120).unwrap().success(), "{}", l.tail());
    let result = last_json(&log_text(&l)).expect("result line");
    assert_eq!(result["final"], true, "{result}");
    assert_eq!(result["iterations"].as_u64(), Some(stopped_at + 2));
    assert!(meta(&policy).is_final());
    assert!(store.join(run).join("final.msg").is_file());
    drop(router);
    let router_log = std::fs::read_to_string(dir.join("router.log")).unwrap();
    assert_eq!(
        router_log.matches("stored the final policy").count(),
        1,
        "{router_log}"
    );
    eprintln!("test took {:.1} s", t0.elapsed().as_secs_f64());
}

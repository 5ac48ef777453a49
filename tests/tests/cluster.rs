//! The distributed system with real processes on 127.0.0.1: `learner local` (router in the
//! learner, 2 actor processes, which exit when it is killed), and `broker` + `learner serve --connect` + `actor` processes
//! for the fault tests — kill -9 an actor, SIGSTOP one past the lease, kill and resume the
//! learner, kill and restart the router, and a hostile client. Each test is bounded in time
//! (timeouts on every wait) and the tests run one at a time.

use cpgrl_e2e::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const LEASE_MS: &str = "1000";

/// Prints how long a test took (they must stay well under a minute each).
struct Timer(Instant);

impl Timer {
    fn start() -> Timer {
        Timer(Instant::now())
    }
}

impl Drop for Timer {
    fn drop(&mut self) {
        eprintln!("test took {:.1} s", self.0.elapsed().as_secs_f64());
    }
}

struct Cluster {
    dir: PathBuf,
    run_dir: PathBuf,
    endpoint: String,
    run: String,
    bins: Bins,
    config: PathBuf,
}

impl Cluster {
    fn new(name: &str, num_envs: usize, iterations: u64, save_interval: u64) -> Cluster {
        let bins = bins().expect("binaries");
        let dir = scratch(name);
        let config = small_config(&dir, num_envs, iterations, save_interval);
        Cluster {
            run_dir: dir.join("run"),
            endpoint: format!("tcp/127.0.0.1:{}", free_port()),
            run: format!("e2e-{name}"),
            dir,
            bins,
            config,
        }
    }

    fn router(&self) -> Proc {
        Proc::spawn(
            &self.dir,
            "router",
            &self.bins.broker,
            &args(&["--listen", &self.endpoint, "--lease-ms", LEASE_MS]),
        )
        .expect("router")
    }

    fn learner(&self, extra: &[&str]) -> Proc {
        let mut a = args(&[
            "serve",
            "--config",
            self.config.to_str().unwrap(),
            "--connect",
            &self.endpoint,
            "--run",
            &self.run,
            "--lease-ms",
            LEASE_MS,
            "--envs-per-actor",
            "4",
            "--actor-threads",
            "1",
            "--quiet",
        ]);
        a.extend(extra.iter().map(|s| s.to_string()));
        Proc::spawn(&self.dir, "learner", &self.bins.learner, &a).expect("learner")
    }

    /// `learner local` (router and 2 actor processes inside) on this cluster's config.
    fn local(&self, extra: &[&str]) -> Proc {
        let mut a = args(&[
            "local",
            "--config",
            self.config.to_str().unwrap(),
            "--actors",
            "2",
            "--quiet",
        ]);
        a.extend(extra.iter().map(|s| s.to_string()));
        Proc::spawn(&self.dir, "learner-local", &self.bins.learner, &a).expect("learner local")
    }

    /// Run `learner local` with `extra` to its end (90 s at most), require success, a
    /// finished status of `iterations` iterations, and return that status.
    fn local_to_end(&self, extra: &[&str], iterations: u64) -> serde_json::Value {
        let mut learner = self.local(extra);
        let st = learner.wait_exit(90).unwrap();
        assert!(st.success(), "learner local failed:\n{}", learner.tail());
        let s = status(&self.run_dir).expect("status");
        assert_eq!(s["finished"], true, "{s}");
        assert_eq!(s["iteration"], iterations, "{s}");
        s
    }

    fn actor(&self, id: u32) -> Proc {
        Proc::spawn(
            &self.dir,
            &format!("actor-{id}"),
            &self.bins.actor,
            &args(&[
                "--connect",
                &self.endpoint,
                "--run",
                &self.run,
                "--id",
                &id.to_string(),
                "--lease-ms",
                LEASE_MS,
            ]),
        )
        .expect("actor")
    }

    fn wait(
        &self,
        secs: u64,
        what: &str,
        pred: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        wait_status(&self.run_dir, secs, what, pred)
            .unwrap_or_else(|e| panic!("{e}\n--- logs in {}", self.dir.display()))
    }
}

fn log_has(p: &Path, needle: &str) -> bool {
    std::fs::read_to_string(p)
        .unwrap_or_default()
        .contains(needle)
}

/// The README's main command on 2 actor processes: versions advance, every chunk is
/// accounted for, the lag stays under the bound, the final policy is written and loads;
/// with `average_snapshots = 2` it is the weight average of the save points 3 and 6 and
/// the last version's own file is `policy_final`.
#[test]
fn local_mode_trains_with_two_actor_processes() {
    let _g = serial();
    let _t = Timer::start();
    let c = Cluster::new("local", 8, 6, 3);
    let text = std::fs::read_to_string(&c.config).unwrap();
    let text = text.replace(
        "save_interval = 3\n",
        "save_interval = 3\naverage_snapshots = 2\n",
    );
    assert!(text.contains("average_snapshots"));
    std::fs::write(&c.config, text).unwrap();
    let t0 = Instant::now();
    let s = c.local_to_end(&["--max-policy-lag", "2", "--schedule", "overlap"], 6);
    assert!(version(&s) >= 6, "{s}");
    assert!(balanced(&s), "accounting: {s}");
    assert!(counter(&s, "consumed") >= 12, "{s}");
    assert!(counter(&s, "max_consumed_lag") <= 2, "{s}");
    assert_eq!(counter(&s, "rejected"), 0, "{s}");
    let policy = c.run_dir.join("policy.safetensors");
    deploy_loads(&policy);
    let load = |p: &str| deploy::policy::PolicyFile::load(c.run_dir.join(p)).unwrap();
    let snaps = [
        load("snapshots/policy_000003.safetensors"),
        load("snapshots/policy_000006.safetensors"),
    ];
    let want = learner::blend::average(&[&snaps[0], &snaps[1]]).unwrap();
    assert_eq!(
        load("policy.safetensors").to_bytes().unwrap(),
        want.to_bytes().unwrap(),
        "policy.safetensors is the average of the save points"
    );
    let last = load("policy_final.safetensors");
    assert_eq!(last.to_bytes().unwrap(), snaps[1].to_bytes().unwrap());
    assert_ne!(last.layers, want.layers);
    let lines = std::fs::read_to_string(c.run_dir.join("cluster.csv")).unwrap();
    assert_eq!(lines.lines().count(), 7, "{lines}");
    for id in 0..2 {
        assert!(c.dir.join("run").join(format!("actor-{id}.log")).exists());
    }
    eprintln!("local mode: {:.1} s, {s}", t0.elapsed().as_secs_f64());
}

/// `learner local --schedule sync` with a lag bound of 0: every
/// batch is exactly one chunk from each actor, collected with the version it trains
/// (no consumed chunk is older than the newest version, none is dropped as stale), the
/// accounting balances and the result line reports the schedule and a stale fraction of 0.
#[test]
fn local_sync_schedule_collects_every_chunk_with_the_newest_policy() {
    let _g = serial();
    let _t = Timer::start();
    let c = Cluster::new("local-sync", 8, 6, 3);
    let s = c.local_to_end(&["--schedule", "sync", "--max-policy-lag", "0"], 6);
    assert!(balanced(&s), "accounting: {s}");
    assert_eq!(
        counter(&s, "consumed"),
        12,
        "2 chunks of 4 envs per batch: {s}"
    );
    assert_eq!(counter(&s, "dropped_stale"), 0, "{s}");
    assert_eq!(counter(&s, "max_consumed_lag"), 0, "{s}");
    assert_eq!(counter(&s, "sum_consumed_lag"), 0, "{s}");
    assert_eq!(counter(&s, "rejected"), 0, "{s}");
    // One chunk from each actor in every batch.
    let csv = std::fs::read_to_string(c.run_dir.join("cluster.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 6, "{csv}");
    for r in &rows {
        let f: Vec<&str> = r.split(',').collect();
        assert_eq!((f[10], f[11]), ("2", "8"), "batch chunks, envs: {r}");
    }
    let out = std::fs::read_to_string(c.dir.join("learner-local.log")).unwrap_or_default();
    let line = last_json(&out).unwrap_or_else(|| panic!("no result line in {out:?}"));
    assert_eq!(line["schedule"], "sync", "{line}");
    assert_eq!(line["stale_fraction"], 0.0, "{line}");
}

/// An asymmetric actor-critic (minimal policy, full critic) over the wire: the actor
/// processes step environments whose rows carry the critic-only terms, run the exported
/// minimal policy on the first part of each row, and the learner accepts every chunk.
#[test]
fn local_mode_trains_an_asymmetric_critic() {
    let _g = serial();
    let _t = Timer::start();
    let c = Cluster::new("asym", 8, 3, 3);
    let text = std::fs::read_to_string(&c.config).unwrap();
    let text = text.replace("obs = \"full\"", "obs = \"minimal\"\ncritic_obs = \"full\"");
    assert!(text.contains("critic_obs"));
    // With the deterministic evaluation during training on (iteration 2 and the final 3).
    let text = format!(
        "{text}\n[eval]\ninterval = 2\nseeds = 1\nduration_s = 1.0\nmeasure_from_s = 0.4\n"
    );
    std::fs::write(&c.config, text).unwrap();
    let mut learner = c.local(&[]);
    let st = learner.wait_exit(90).unwrap();
    assert!(st.success(), "learner local failed:\n{}", learner.tail());
    let s = status(&c.run_dir).expect("status");
    assert_eq!(s["iteration"], 3, "{s}");
    assert!(balanced(&s), "accounting: {s}");
    assert_eq!(counter(&s, "rejected"), 0, "{s}");
    let p = deploy::policy::PolicyFile::load(c.run_dir.join("policy.safetensors")).unwrap();
    assert_eq!(
        p.meta.obs_layout().unwrap(),
        deploy::obs::ObsSpace::Minimal.layout()
    );
    let evals: Vec<serde_json::Value> = std::fs::read_to_string(c.run_dir.join("eval.jsonl"))
        .expect("eval.jsonl")
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let its: Vec<u64> = evals
        .iter()
        .map(|e| e["iteration"].as_u64().unwrap())
        .collect();
    assert_eq!(its, vec![2, 3], "{evals:?}");
    let best = deploy::policy::PolicyFile::load(c.run_dir.join("policy_best.safetensors")).unwrap();
    assert_eq!(
        best.meta.obs_layout().unwrap(),
        deploy::obs::ObsSpace::Minimal.layout(),
        "the best snapshot is the actor's policy, without the critic's terms"
    );
    for id in 0..2 {
        let log = c.run_dir.join(format!("actor-{id}.log"));
        assert!(
            log_has(&log, "policy adopted"),
            "actor {id} never adopted a policy"
        );
        assert!(
            !log_has(&log, "policy file refused"),
            "actor {id} refused the policy"
        );
    }
}

/// `(pid, state, ppid)` from a `/proc/<pid>/stat` file (`pid (comm) state ppid …`; the
/// comm may contain spaces and parentheses, so the fields after the last `)`).
fn proc_stat(path: &Path) -> Option<(u32, char, u32)> {
    let stat = std::fs::read_to_string(path).ok()?;
    let (head, rest) = stat.rsplit_once(')')?;
    let mut f = rest.split_whitespace();
    let state = f.next()?.chars().next()?;
    let ppid = f.next()?.parse().ok()?;
    Some((head.split_whitespace().next()?.parse().ok()?, state, ppid))
}

/// The processes whose parent is `pid`.
fn children_of(pid: u32) -> Vec<u32> {
    std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter_map(|e| proc_stat(&e.path().join("stat")))
        .filter(|&(_, _, ppid)| ppid == pid)
        .map(|(child, _, _)| child)
        .collect()
}

/// Whether process `pid` still runs (exists and is not a zombie).
fn alive(pid: u32) -> bool {
    proc_stat(Path::new(&format!("/proc/{pid}/stat"))).is_some_and(|(_, state, _)| state != 'Z')
}

/// kill -9 `learner local` mid-run: its actor processes notice they lost their parent,
/// say so in their logs and exit within seconds instead of waiting for a learner forever.
#[test]
fn actors_of_a_killed_local_learner_exit() {
    let _g = serial();
    let _t = Timer::start();
    let c = Cluster::new("local-orphans", 8, 1_000_000, 1_000_000);
    let mut learner = c.local(&[]);
    c.wait(60, "version ≥ 1 with 2 actors", |s| {
        version(s) >= 1 && live_incarnation(s, 0).is_some() && live_incarnation(s, 1).is_some()
    });
    let actors = children_of(learner.pid());
    assert_eq!(
        actors.len(),
        2,
        "actor processes of the learner: {actors:?}"
    );
    learner.kill9();
    let killed = Instant::now();
    while actors.iter().any(|&p| alive(p)) {
        assert!(
            killed.elapsed() < Duration::from_secs(15),
            "actors {actors:?} still run 15 s after the learner was killed"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let gone_s = killed.elapsed().as_secs_f64();
    for id in 0..2 {
        let log = c.run_dir.join(format!("actor-{id}.log"));
        assert!(
            log_has(&log, "the process that started this one is gone"),
            "actor {id} did not say why it stopped"
        );
    }
    eprintln!("local-orphans: actors gone {gone_s:.1} s after the learner");
}

/// A safetensors file's size and its JSON header (8-byte little-endian length, then JSON).
fn safetensors_header(path: &Path) -> (usize, serde_json::Value) {
    let bytes = std::fs::read(path).expect("safetensors file");
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    (
        bytes.len(),
        serde_json::from_slice(&bytes[8..8 + n]).unwrap(),
    )
}

fn deploy_loads(policy: &Path) {
    let (len, header) = safetensors_header(policy);
    assert!(len > 1000);
    // The policy file is a safetensors file with the cpgrl metadata.
    assert!(header["__metadata__"]["cpgrl"].is_string(), "{header}");
}

/// kill -9 an actor mid-run: training continues, its liveliness disappears, a restarted
/// actor gets a new incarnation and the current weights.
#[test]
fn killed_actor_is_dropped_and_a_restarted_one_rejoins() {
    let _g = serial();
    let _t = Timer::start();
    let c = Cluster::new("kill-actor", 8, 1_000_000, 1_000_000);
    let _router = c.router();
    let _learner = c.learner(&["--max-policy-lag", "3"]);
    let _a0 = c.actor(0);
    let mut a1 = c.actor(1);
    let s = c.wait(60, "version ≥ 3 with 2 actors", |s| {
        version(s) >= 3 && live_incarnation(s, 0).is_some() && live_incarnation(s, 1).is_some()
    });
    let inc1 = live_incarnation(&s, 1).unwrap();
    a1.kill9();
    let killed_at = Instant::now();
    let s = c.wait(15, "actor 1 gone", |s| live_incarnation(s, 1).is_none());
    let gone_s = killed_at.elapsed().as_secs_f64();
    let v_dead = version(&s);
    c.wait(60, "training continues without actor 1", |s| {
        version(s) >= v_dead + 3
    });
    let a1b = c.actor(1);
    let s = c.wait(30, "actor 1 back", |s| live_incarnation(s, 1).is_some());
    let inc1b = live_incarnation(&s, 1).unwrap();
    assert_ne!(inc1, inc1b, "a restarted actor must have a new incarnation");
    let v_back = version(&s);
    // It adopted a policy at least as new as the one current when it joined.
    let t = Instant::now();
    loop {
        let log = std::fs::read_to_string(&a1b.log).unwrap_or_default();
        let adopted: Vec<u64> = log
            .lines()
            .filter_map(|l| l.split("policy adopted version=").nth(1))
            .filter_map(|v| v.split_whitespace().next()?.parse().ok())
            .collect();
        if adopted.iter().any(|v| *v + 1 >= v_back) {
            break;
        }
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "restarted actor never adopted v≥{v_back}: {adopted:?}\n{}",
            a1b.tail()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let s = c.wait(60, "version advances with the restarted actor", |s| {
        version(s) >= v_back + 3
    });
    assert!(balanced(&s), "{s}");
    assert!(gone_s < 10.0, "liveliness took {gone_s} s");
    eprintln!("kill-actor: gone after {gone_s:.1} s; {s}");
}

/// SIGSTOP an actor past the lease, then SIGCONT: it is dropped from liveliness, its data
/// from before is not consumed late (dropped as stale or discarded), and it rejoins.
#[test]
fn stopped_actor_past_the_lease_is_dropped_then_rejoins() {
    let _g = serial();
    let _t = Timer::start();
    let c = Cluster::new("sigstop", 8, 1_000_000, 1_000_000);
    let _router = c.router();
    let _learner = c.learner(&["--max-policy-lag", "1"]);
    let _a0 = c.actor(0);
    let a1 = c.actor(1);
    c.wait(60, "version ≥ 3 with 2 actors", |s| {
        version(s) >= 3 && live_incarnation(s, 1).is_some()
    });
    a1.signal("STOP").unwrap();
    let s = c.wait(15, "stopped actor 1 leaves liveliness", |s| {
        live_incarnation(s, 1).is_none()
    });
    let v_stop = version(&s);
    let before = counter(&s, "dropped_stale")
        + counter(&s, "discarded_dead")
        + counter(&s, "credits_reclaimed");
    c.wait(60, "training continues", |s| version(s) >= v_stop + 3);
    a1.signal("CONT").unwrap();
    c.wait(30, "actor 1 rejoins", |s| live_incarnation(s, 1).is_some());
    let s = c.wait(40, "its stale data is dropped and counted", |s| {
        counter(s, "dropped_stale") + counter(s, "discarded_dead") + counter(s, "credits_reclaimed")
            > before
    });
    let v = version(&s);
    let s = c.wait(60, "training continues after SIGCONT", |s| {
        version(s) >= v + 2
    });
    assert!(balanced(&s), "{s}");
    assert!(counter(&s, "max_consumed_lag") <= 1, "{s}");
    eprintln!("sigstop: {s}");
}

/// kill -9 the learner, restart it with --resume: versions stay monotonic, the same actor
/// processes keep serving it.
#[test]
fn learner_restart_with_resume_keeps_versions_monotonic() {
    let _g = serial();
    let _t = Timer::start();
    let c = Cluster::new("resume", 8, 1_000_000, 2);
    let _router = c.router();
    let mut learner = c.learner(&["--max-policy-lag", "3"]);
    let mut a0 = c.actor(0);
    let mut a1 = c.actor(1);
    c.wait(60, "a checkpoint exists", |s| version(s) >= 5)
        .to_string();
    assert!(c.run_dir.join("checkpoint.safetensors").exists());
    learner.kill9();
    let published: u64 = std::fs::read_to_string(c.run_dir.join("published_version"))
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    let old_inc = status(&c.run_dir).unwrap()["learner_incarnation"].clone();
    std::thread::sleep(Duration::from_millis(500));
    let _learner2 = c.learner(&["--max-policy-lag", "3", "--resume"]);
    let s = c.wait(60, "the resumed learner trains with the old actors", |s| {
        s["learner_incarnation"] != old_inc && version(s) >= published + 3
    });
    assert!(
        a0.running() && a1.running(),
        "actors must survive the learner restart"
    );
    assert!(balanced(&s), "{s}");
    assert!(log_has(&c.dir.join("learner.log"), "resumed"));
    eprintln!("resume: published {published} before the kill; {s}");
}

/// kill -9 and restart the router: learner and actors reconnect and training continues.
#[test]
fn router_restart_everyone_reconnects() {
    let _g = serial();
    let _t = Timer::start();
    let c = Cluster::new("router", 8, 1_000_000, 1_000_000);
    let mut router = c.router();
    let _learner = c.learner(&["--max-policy-lag", "3"]);
    let _a0 = c.actor(0);
    let _a1 = c.actor(1);
    let s = c.wait(60, "version ≥ 3", |s| version(s) >= 3);
    router.kill9();
    std::thread::sleep(Duration::from_millis(1500));
    let v = version(&status(&c.run_dir).unwrap());
    let _router2 = c.router();
    let s2 = c.wait(60, "training resumes after the router restart", |s| {
        version(s) >= v + 3 && live_incarnation(s, 0).is_some() && live_incarnation(s, 1).is_some()
    });
    assert_eq!(s["learner_incarnation"], s2["learner_incarnation"]);
    assert!(balanced(&s2), "{s2}");
    eprintln!("router restart: {s2}");
}

/// A hostile client publishes garbage, truncated, oversized, NaN, wrong-run and spoofed
/// chunks on trajectory keys: all rejected and counted, training unaffected.
#[test]
fn hostile_trajectories_are_rejected_and_counted() {
    use broker::msg::{reseal, Codec, Limits, Outbox, TrajectoryChunk, HEADER_LEN};
    use zenoh::Wait;
    let _g = serial();
    let _t = Timer::start();
    let c = Cluster::new("hostile", 8, 1_000_000, 1_000_000);
    let _router = c.router();
    let _learner = c.learner(&["--max-policy-lag", "3"]);
    let _a0 = c.actor(0);
    let _a1 = c.actor(1);
    let s = c.wait(60, "version ≥ 2", |s| version(s) >= 2);
    let rejected0 = counter(&s, "rejected");
    let dead0 = counter(&s, "discarded_dead");

    let cfg = broker::session::client_config(&[c.endpoint.as_str()]).unwrap();
    let session = zenoh::open(cfg).wait().unwrap();
    let keys = broker::RunKeys::new(&c.run).unwrap();
    let codec = Codec::new(&c.run, Limits::default());
    let (t, n, d) = (8usize, 4usize, 80usize);
    let valid = TrajectoryChunk {
        n_steps: t as u32,
        n_envs: n as u32,
        obs_dim: d as u32,
        act_dim: 12,
        obs: vec![0.1; t * n * d],
        actions: vec![0.0; t * n * 12],
        log_probs: vec![-1.0; t * n],
        values: vec![0.0; t * n],
        rewards: vec![0.0; t * n],
        reward_term_sums: vec![],
        flags: vec![0; t * n],
        bootstrap_obs: vec![0.0; n * d],
        timeout_index: vec![],
        timeout_obs: vec![],
        episode_returns: vec![],
        episode_lengths: vec![],
    };
    let mut ob = Outbox::new(codec.clone(), 0, 0xdead_beef);
    let good = ob.encode_to_vec(version(&s), &valid).unwrap();
    let mut nan = good.clone();
    let at = HEADER_LEN + 28 + 40;
    nan[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    reseal(&mut nan);
    let mut huge = good[..HEADER_LEN].to_vec();
    huge[44..48].copy_from_slice(&u32::MAX.to_le_bytes());
    reseal(&mut huge);
    let mut bad_crc = good.clone();
    bad_crc[HEADER_LEN + 100] ^= 0xff;
    let other_run = Outbox::new(Codec::new("another-run", Limits::default()), 0, 7)
        .encode_to_vec(0, &valid)
        .unwrap();
    let mut wrong_shape = valid.clone();
    wrong_shape.n_steps = 3;
    wrong_shape.obs.truncate(3 * n * d);
    wrong_shape.actions.truncate(3 * n * 12);
    for v in [
        &mut wrong_shape.log_probs,
        &mut wrong_shape.values,
        &mut wrong_shape.rewards,
    ] {
        v.truncate(3 * n);
    }
    wrong_shape.flags.truncate(3 * n);
    let wrong_shape = Outbox::new(codec.clone(), 0, 0xbad5_11a9e)
        .encode_to_vec(version(&s), &wrong_shape)
        .unwrap();
    // (payload, key actor id): spoofed sender 0 on key 5; a valid-looking chunk from an
    // incarnation that never declared liveliness on actor 0's key (sender 0).
    let rejects: Vec<(Vec<u8>, u32)> = vec![
        (b"garbage".to_vec(), 0),
        (vec![0u8; 10_000], 1),
        (good[..good.len() / 2].to_vec(), 0),
        (huge, 0),
        (nan, 0),
        (bad_crc, 0),
        (other_run, 0),
        (good.clone(), 5),
    ];
    let n_rej = rejects.len() as u64;
    // Blocking, as the actors publish trajectories: zenoh's default for a put (drop when
    // the queue is not free within a millisecond) loses a message on a loaded machine, and
    // this test counts every one.
    let put = |key: String, bytes: Vec<u8>| {
        session
            .put(key, bytes)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .unwrap();
    };
    for (bytes, id) in &rejects {
        put(keys.traj(*id), bytes.clone());
    }
    // Unknown incarnation (never declared liveliness): discarded, not consumed — even when
    // well-formed, and before its shape is looked at.
    let fresh = ob.encode_to_vec(version(&s), &valid).unwrap();
    put(keys.traj(0), fresh);
    put(keys.traj(0), wrong_shape);
    // A non-canonical key the learner's subscription still matches.
    put(format!("{}/traj/007", keys.prefix()), good.clone());
    let s2 = c.wait(20, "all hostile messages counted", |s| {
        counter(s, "rejected") > rejected0 + n_rej && counter(s, "discarded_dead") >= dead0 + 2
    });
    let v = version(&s2);
    let s3 = c.wait(60, "training unaffected", |s| version(s) >= v + 2);
    assert!(balanced(&s3), "{s3}");
    let r = &s3["rejects"]["rejected"];
    for reason in [
        "bad_magic",
        "truncated",
        "oversized",
        "non_finite",
        "bad_checksum",
        "wrong_run",
    ] {
        assert!(
            r[reason].as_u64().unwrap_or(0) >= 1,
            "no {reason} rejection: {s3}"
        );
    }
    let _ = session.close().wait();
    eprintln!("hostile: {s3}");
}

/// Rows of a run's metrics.csv (header excluded).
fn metrics_rows(run_dir: &Path) -> usize {
    std::fs::read_to_string(run_dir.join("metrics.csv"))
        .map(|s| s.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

/// The `iteration` a checkpoint file records (its safetensors header's JSON).
fn checkpoint_iteration(path: &Path) -> u64 {
    let (_, header) = safetensors_header(path);
    let meta: serde_json::Value =
        serde_json::from_str(header["__metadata__"]["cpgrl-checkpoint"].as_str().unwrap()).unwrap();
    meta["iteration"].as_u64().unwrap()
}

/// `learner train` (one process, no zenoh) on SIGTERM finishes its iteration, writes the
/// checkpoint and the final policy and exits 0; `--resume` continues from that iteration
/// (no periodic checkpoint was due, so the signal's is the only one).
#[test]
fn train_stops_on_sigterm_and_resumes_where_it_stopped() {
    let _g = serial();
    let _t = Timer::start();
    let b = bins().expect("binaries");
    let dir = scratch("train-sigterm");
    let config = small_config(&dir, 8, 1_000_000, 1_000_000);
    let run_dir = dir.join("run");
    let cfg = config.to_str().unwrap();
    let mut p = Proc::spawn(
        &dir,
        "train",
        &b.learner,
        &args(&["train", "--config", cfg, "--quiet"]),
    )
    .unwrap();
    let t = Instant::now();
    while metrics_rows(&run_dir) < 3 {
        assert!(p.running(), "train exited early:\n{}", p.tail());
        assert!(
            t.elapsed() < Duration::from_secs(90),
            "no progress:\n{}",
            p.tail()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    p.signal("TERM").unwrap();
    let st = p.wait_exit(60).unwrap();
    assert!(st.success(), "exit {st}:\n{}", p.tail());
    let done = metrics_rows(&run_dir);
    assert!(done >= 3);
    assert_eq!(
        checkpoint_iteration(&run_dir.join("checkpoint.safetensors")),
        done as u64
    );
    deploy_loads(&run_dir.join("policy.safetensors"));
    let mut r = Proc::spawn(
        &dir,
        "resume",
        &b.learner,
        &args(&[
            "train",
            "--config",
            cfg,
            "--resume",
            "--iterations",
            &(done + 2).to_string(),
            "--quiet",
        ]),
    )
    .unwrap();
    let st = r.wait_exit(90).unwrap();
    assert!(st.success(), "resume exit {st}:\n{}", r.tail());
    assert_eq!(metrics_rows(&run_dir), done + 2);
    assert_eq!(
        checkpoint_iteration(&run_dir.join("checkpoint.safetensors")),
        done as u64 + 2
    );
    let _ = std::fs::remove_dir_all(&dir);
}

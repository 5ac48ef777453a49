//! Helpers shared by the `actor` tests: the A1 model and one sim config per joint model
//! (the sim tests hold under both); for the end-to-end robot tests, spawn the real
//! `sim-a1` binary on an ephemeral 127.0.0.1 port, read its ground truth, send it control
//! lines and joint targets; write a small deterministic random-weight policy.
#![allow(dead_code)]

use actor::robot::{JointModel, RobotModel};
use actor::sim::SimConfig;
use actor::sim_a1::GroundTruth;
use deploy::a1::LowCmd;
use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, PolicyFile, PolicyMeta};
use std::io::{BufRead, BufReader, Write};
use std::net::SocketAddr;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The A1 robot model the sim tests share.
pub fn a1_model() -> Arc<RobotModel> {
    Arc::new(RobotModel::a1().unwrap())
}

/// A `SimConfig` with this joint model and every other field default.
pub fn sim_config(joint_model: JointModel) -> SimConfig {
    SimConfig {
        joint_model,
        ..Default::default()
    }
}

/// Each joint model with its [`sim_config`]: the sim tests must hold under both.
pub fn joint_model_configs() -> [(JointModel, SimConfig); 2] {
    [JointModel::Impulse, JointModel::Multibody].map(|jm| (jm, sim_config(jm)))
}

/// Joint position targets `q` on every motor, zero velocity target, gains `kp` and `kd`.
pub fn set_pd_targets(cmd: &mut LowCmd, q: &[f64; 12], kp: f32, kd: f32) {
    for j in 0..12 {
        let m = &mut cmd.motor_cmd[j];
        m.q = q[j] as f32;
        m.dq = 0.0;
        m.kp = kp;
        m.kd = kd;
    }
}

#[derive(serde::Deserialize, Debug, Clone, Copy)]
pub struct Truth {
    pub tick: u32,
    pub t: f64,
    pub pos: [f64; 3],
    pub quat: [f64; 4],
    pub vel_body: [f64; 3],
    pub vel_world: [f64; 3],
    pub ang_vel: [f64; 3],
    pub contact: [bool; 4],
    pub fallen: bool,
}

pub struct SimProc {
    child: Child,
    stdin: ChildStdin,
    pub addr: SocketAddr,
    pub truth: Arc<Mutex<Vec<Truth>>>,
    /// Acknowledged injections: (what, tick of the first LowState carrying it).
    pub injections: Arc<Mutex<Vec<(String, u32)>>>,
}

impl SimProc {
    /// Spawn `sim-a1 --bind 127.0.0.1:0 --lockstep --truth-every N`.
    pub fn spawn(lockstep: bool, truth_every: u64) -> Self {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_sim-a1"));
        cmd.args([
            "--bind",
            "127.0.0.1:0",
            "--truth-every",
            &truth_every.to_string(),
        ]);
        if lockstep {
            cmd.arg("--lockstep");
        }
        let mut child = cmd
            .env("RUST_LOG", "warn")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn sim-a1");
        let stdin = child.stdin.take().unwrap();
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let mut line = String::new();
        out.read_line(&mut line).expect("ready line");
        let v: serde_json::Value = serde_json::from_str(&line).expect("ready json");
        let addr: SocketAddr = v["ready"].as_str().unwrap().parse().unwrap();
        assert!(addr.ip().is_loopback(), "tests only talk to 127.0.0.1");
        let truth = Arc::new(Mutex::new(Vec::new()));
        let injections = Arc::new(Mutex::new(Vec::new()));
        let (t2, i2) = (truth.clone(), injections.clone());
        std::thread::spawn(move || {
            for l in out.lines() {
                let Ok(l) = l else { break };
                if let Ok(t) = serde_json::from_str::<Truth>(&l) {
                    t2.lock().unwrap().push(t);
                } else if let Ok(v) = serde_json::from_str::<serde_json::Value>(&l) {
                    if let (Some(w), Some(k)) = (v["injected"].as_str(), v["tick"].as_u64()) {
                        i2.lock().unwrap().push((w.to_string(), k as u32));
                    }
                }
            }
        });
        Self {
            child,
            stdin,
            addr,
            truth,
            injections,
        }
    }

    /// Wait for the acknowledgement of the n-th injection; its LowState tick.
    pub fn injection_tick(&self, n: usize) -> u32 {
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            if let Some((_, t)) = self.injections.lock().unwrap().get(n) {
                return *t;
            }
            assert!(Instant::now() < deadline, "injection not acknowledged");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Send a control line; returns the instant just before writing.
    pub fn control(&mut self, line: &str) -> Instant {
        let t = Instant::now();
        writeln!(self.stdin, "{line}").unwrap();
        self.stdin.flush().unwrap();
        t
    }

    pub fn last_truth(&self) -> Option<Truth> {
        self.truth.lock().unwrap().last().copied()
    }
}

impl Drop for SimProc {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "quit");
        let _ = self.stdin.flush();
        let deadline = Instant::now() + Duration::from_millis(500);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A deterministic random-weight CPG policy on the full observation space, hidden
/// `[32, 32]`. Weights uniform in ±0.05 (LCG), output biases μ → 1 (r = 1), ω → slow
/// (≈ 0.2 Hz), ψ → 0, so it exercises the CPG path without walking off.
pub fn random_policy(seed: u64) -> PolicyFile {
    let layout = ObsSpace::Full.layout();
    let d = layout.dim();
    let meta = PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut rnd = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 33) as f64 / (1u64 << 31) as f64 * 2.0 - 1.0) as f32
    };
    let sizes = [d, 32, 32, 12];
    let mut layers = Vec::new();
    for (k, w) in sizes.windows(2).enumerate() {
        let weights: Vec<f32> = (0..w[0] * w[1]).map(|_| 0.05 * rnd()).collect();
        let bias: Vec<f32> = if k == sizes.len() - 2 {
            (0..12)
                .map(|i| match i / 4 {
                    0 => -1.0,
                    1 => -0.9,
                    _ => 0.0,
                })
                .collect()
        } else {
            (0..w[1]).map(|_| 0.05 * rnd()).collect()
        };
        layers.push((weights, bias));
    }
    PolicyFile {
        meta,
        layers,
        obs_mean: vec![0.0; d],
        obs_std: vec![1.0; d],
    }
}

pub fn _unused(_: GroundTruth) {}

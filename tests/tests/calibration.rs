//! Contact calibration across processes: `deploy calibrate` against a `sim-a1` that
//! reports raw, uncalibrated foot forces (`offset + 0.3·|F|`, offsets 10–40 per foot, like
//! a real A1's sensors) writes a calibration with which `deploy run` senses contacts and
//! estimates the base velocity as it does against a `sim-a1` reporting Newtons. Without
//! it, the same raw readings make the contacts wrong; a calibration for another robot or
//! with a threshold outside the readings is refused before the UDP link opens.

use cpgrl_e2e::{
    args, bins, free_udp_port, last_json, run_to_end, scratch, serial, travelled, Bins, Proc,
};
use serde_json::Value;
use std::path::Path;

const RAW: [&str; 4] = [
    "--foot-force-scale",
    "0.3",
    "--foot-force-offset",
    "10,20,30,40",
];
const OFFSETS: [f64; 4] = [10.0, 20.0, 30.0, 40.0];

fn policy() -> String {
    cpgrl_e2e::workspace()
        .join("configs/policies/forward_full.safetensors")
        .display()
        .to_string()
}

/// `deploy run` of the shipped forward policy (unsigned) against the sim at `addr`.
fn run_args(addr: &str, extra: &[&str]) -> Vec<String> {
    let mut a = args(&[
        "run",
        "--policy",
        &policy(),
        "--insecure-no-signature",
        "--robot",
        addr,
        "--local-port",
        "0",
    ]);
    a.extend(args(extra));
    a
}

fn sim_a1(dir: &Path, bins: &Bins, name: &str, extra: &[&str]) -> (Proc, String) {
    let addr = format!("127.0.0.1:{}", free_udp_port());
    let mut a = args(&["--bind", &addr, "--truth-every", "500"]);
    a.extend(args(extra));
    let p = Proc::spawn(dir, name, &bins.sim_a1, &a).expect("sim-a1");
    std::thread::sleep(std::time::Duration::from_millis(300));
    (p, addr)
}

/// A child with its stdin piped and stdout+stderr in `dir/<name>.log` (killed on drop).
struct Piped {
    child: std::process::Child,
    stdin: std::process::ChildStdin,
    log: std::path::PathBuf,
}

impl Piped {
    fn spawn(dir: &Path, name: &str, program: &Path, a: &[String]) -> Self {
        let log = dir.join(format!("{name}.log"));
        let f = std::fs::File::create(&log).expect("log");
        let mut child = std::process::Command::new(program)
            .args(a)
            .env("RUST_LOG", "info,zenoh=warn")
            .stdin(std::process::Stdio::piped())
            .stdout(f.try_clone().expect("log"))
            .stderr(f)
            .spawn()
            .expect("spawn");
        let stdin = child.stdin.take().expect("stdin");
        Self { child, stdin, log }
    }

    fn send(&mut self, line: &str) {
        use std::io::Write;
        writeln!(self.stdin, "{line}").expect("write stdin");
        self.stdin.flush().expect("flush");
    }

    fn wait_for(&mut self, needle: &str, secs: u64) {
        if let Err(e) = cpgrl_e2e::wait_for_log(&self.log, needle, secs, &mut self.child) {
            panic!(
                "{}: {e}:\n{}",
                self.log.display(),
                std::fs::read_to_string(&self.log).unwrap_or_default()
            );
        }
    }

    fn wait(&mut self, secs: u64) -> std::process::ExitStatus {
        let t = std::time::Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().expect("wait") {
                return s;
            }
            assert!(
                t.elapsed().as_secs() < secs,
                "{} did not exit",
                self.log.display()
            );
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
    }
}

impl Drop for Piped {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct Walk {
    stance: Vec<f64>,
    est_vx: f64,
    x: f64,
    fell: bool,
}

fn walk(dir: &Path, bins: &Bins, name: &str, sim_extra: &[&str], contacts: &[&str]) -> Walk {
    let (mut sim, addr) = sim_a1(dir, bins, &format!("{name}-sim"), sim_extra);
    let mut a = run_args(
        &addr,
        &[
            "--autostart",
            "--seconds",
            "8",
            // sim-a1's clock is a sleep loop on the loaded test box.
            "--state-timeout-ms",
            "100",
        ],
    );
    a.extend(args(contacts));
    let (st, out) = run_to_end(dir, name, &bins.deploy, &a, 60).expect("deploy");
    sim.kill9();
    assert!(st.success(), "{name}: {out}");
    let v = last_json(&out).unwrap_or_else(|| panic!("{name}: no result line\n{out}"));
    let c = &v["contacts"];
    let stance: Vec<f64> = c["stance_fraction"]
        .as_array()
        .expect("stance_fraction")
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let (x, _) = travelled(&sim.log);
    // A fall trips the tilt limit: any damping before the one at the end of --seconds.
    let tr: Vec<&str> = v["transitions"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    assert!(
        tr.iter().any(|t| t.starts_with("stand_up → policy")),
        "{name}: the policy never ran: {tr:?}"
    );
    let fell = tr
        .iter()
        .enumerate()
        .any(|(i, t)| t.contains("→ damping") && i + 1 != tr.len());
    eprintln!(
        "{name}: sensing {} stance {stance:.2?} est_vx {:.3} x {x:.2} fell {fell}",
        c["sensing"], c["est_vx_mean"]
    );
    Walk {
        stance,
        est_vx: c["est_vx_mean"].as_f64().unwrap(),
        x,
        fell,
    }
}

#[test]
fn calibrated_raw_foot_forces_behave_like_newtons() {
    let _g = serial();
    let bins = bins().expect("binaries");
    let dir = scratch("calibration");

    // 1. Calibrate against raw readings, as on the robot: hung for step 1, put down on its
    //    feet before step 2 (sim-a1's `hang` and `lower`), Enter between the steps.
    let addr = format!("127.0.0.1:{}", free_udp_port());
    let mut sim_args = args(&["--bind", &addr]);
    sim_args.extend(args(&RAW));
    let mut sim = Piped::spawn(&dir, "calibrate-sim", &bins.sim_a1, &sim_args);
    sim.wait_for("ready", 20);
    sim.send("hang");
    sim.wait_for("\"injected\":\"Hang\"", 20);
    let cal = dir.join("a1.contacts.toml");
    let mut calibrate = Piped::spawn(
        &dir,
        "calibrate",
        &bins.deploy,
        &args(&[
            "calibrate",
            "--policy",
            &policy(),
            "--insecure-no-signature",
            "--robot",
            &addr,
            "--local-port",
            "0",
            "--out",
            &cal.display().to_string(),
            "--seconds",
            "1",
            "--state-timeout-ms",
            "100",
        ]),
    );
    calibrate.wait_for("step 1/2", 30);
    std::thread::sleep(std::time::Duration::from_millis(500)); // the legs settle, hanging
    calibrate.send("");
    calibrate.wait_for("step 2/2", 30);
    sim.send("lower");
    sim.wait_for("\"injected\":\"Lower\"", 20);
    std::thread::sleep(std::time::Duration::from_millis(500));
    calibrate.send("");
    let st = calibrate.wait(60);
    let out = std::fs::read_to_string(&calibrate.log).unwrap_or_default();
    drop(sim);
    assert!(st.success(), "{out}");
    let v = last_json(&out).expect("calibrate result");
    let num = |k: &str, i: usize| v[k][i].as_f64().unwrap();
    let w = v["standing_load_n"].as_f64().unwrap();
    for (i, o) in OFFSETS.iter().enumerate() {
        // Hung: the sensor's offset (readings are rounded to whole units).
        assert!((num("offset", i) - o).abs() <= 0.6, "foot {i}: {v}");
        // Standing: 0.3 raw units per Newton of a quarter of the weight, ± half of it
        // (the load is not spread evenly over the feet).
        let span = num("loaded", i) - num("offset", i);
        assert!(
            span > 0.3 * 0.5 * w && span < 0.3 * 1.5 * w,
            "foot {i}: span {span}: {v}"
        );
        assert!(num("threshold", i) > num("offset", i) && num("threshold", i) < num("loaded", i));
    }
    let text = std::fs::read_to_string(&cal).expect("calibration file");
    assert!(text.contains("robot_id = \"a1\""), "{text}");

    // 2. Walk: Newtons; raw + calibration; raw taken as Newtons.
    let cal_s = cal.display().to_string();
    let newton = walk(&dir, &bins, "newton", &[], &["--uncalibrated"]);
    let calibrated = walk(&dir, &bins, "calibrated", &RAW, &["--calibration", &cal_s]);
    let wrong = walk(&dir, &bins, "raw-uncalibrated", &RAW, &["--uncalibrated"]);
    assert!(!newton.fell && !calibrated.fell, "a fall while walking");
    assert!(
        newton.x > 0.5,
        "the Newton run did not walk: {} m",
        newton.x
    );
    for i in 0..4 {
        assert!(
            (calibrated.stance[i] - newton.stance[i]).abs() <= 0.1,
            "foot {i}: stance {:.2} calibrated vs {:.2} in Newtons",
            calibrated.stance[i],
            newton.stance[i]
        );
    }
    assert!(
        (calibrated.est_vx - newton.est_vx).abs() <= 0.1,
        "estimator vx {} calibrated vs {} in Newtons",
        calibrated.est_vx,
        newton.est_vx
    );
    assert!(
        (calibrated.x - newton.x).abs() <= 0.25 * newton.x,
        "walked {} m calibrated vs {} m",
        calibrated.x,
        newton.x
    );
    // The raw offsets 30 and 40 are above the 20 N threshold: those feet never lift.
    let off = (0..4)
        .map(|i| (wrong.stance[i] - newton.stance[i]).abs())
        .fold(0.0, f64::max);
    assert!(
        off > 0.2,
        "raw readings taken as Newtons should sense wrong contacts: {:?} vs {:?}",
        wrong.stance,
        newton.stance
    );

    // 3. Bad calibrations: refused before the UDP link opens.
    let other = text.replace("robot_id = \"a1\"", "robot_id = \"a1-west\"");
    std::fs::write(dir.join("other.toml"), &other).unwrap();
    let (mut sim, addr) = sim_a1(&dir, &bins, "bad-sim", &RAW);
    let bad = |name: &str, file: &str| -> String {
        let (st, out) = run_to_end(
            &dir,
            name,
            &bins.deploy,
            &run_args(
                &addr,
                &[
                    "--autostart",
                    "--seconds",
                    "2",
                    "--calibration",
                    &dir.join(file).display().to_string(),
                ],
            ),
            30,
        )
        .expect("deploy");
        assert!(!st.success(), "{name}: accepted\n{out}");
        assert!(
            !out.contains("A1 low-level link"),
            "{name}: opened the link\n{out}"
        );
        out
    };
    let out = bad("other-robot", "other.toml");
    assert!(out.contains("calibration of robot \"a1-west\""), "{out}");
    // A threshold below its foot's offset.
    let mut t: toml::Table = toml::from_str(&text).unwrap();
    let mut th = t["threshold"].as_array().unwrap().clone();
    th[0] = toml::Value::Float(1.0);
    t.insert("threshold".into(), toml::Value::Array(th));
    std::fs::write(dir.join("low.toml"), toml::to_string(&t).unwrap()).unwrap();
    let out = bad("low-threshold", "low.toml");
    assert!(
        out.contains("foot FR") && out.contains("not between"),
        "{out}"
    );
    let out = bad("missing", "missing.toml");
    assert!(out.contains("missing.toml"), "{out}");
    // No calibration at all on a real robot address.
    let (st, out) =
        run_to_end(&dir, "none", &bins.deploy, &run_args(&addr, &[]), 30).expect("deploy");
    assert!(
        !st.success() && out.contains("no contact calibration"),
        "{out}"
    );
    sim.kill9();
}

//! The multi-machine launch files run: the systemd units' `ExecStart` commands and the Slurm
//! script, on 127.0.0.1 for a few iterations, with only the host-specific parts replaced (the
//! install prefix `/opt/cpgrl`, the addresses of `cluster.toml`, the port, the state
//! directories) and a short budget appended to the learner (`--iterations 2 --envs 64`).
//! Each must train, end with `"final": true`, and leave the final policy in the router's
//! store.

use cpgrl_e2e::*;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The `ExecStart=` command of a unit file, split on whitespace.
fn exec_start(unit: &str) -> Vec<String> {
    let text = std::fs::read_to_string(workspace().join(unit)).expect(unit);
    let line = text
        .lines()
        .find_map(|l| l.trim().strip_prefix("ExecStart="))
        .unwrap_or_else(|| panic!("{unit}: no ExecStart"));
    line.split_whitespace().map(str::to_owned).collect()
}

/// Host-specific parts of the launch files and what they become on this machine.
struct Local {
    bin_dir: String,
    port: u16,
    state: PathBuf,
    cluster: PathBuf,
}

impl Local {
    fn new(dir: &Path, bins: &Bins) -> Local {
        let port = free_port();
        let state = dir.join("state");
        // cluster.toml with this machine's addresses, port and checkpoint directory.
        let text = std::fs::read_to_string(workspace().join("configs/cluster/cluster.toml"))
            .expect("cluster.toml");
        let text = text
            .replace("10.0.0.1:7447", &format!("127.0.0.1:{port}"))
            .replace("0.0.0.0:7447", &format!("127.0.0.1:{port}"))
            .replace("/var/lib/cpgrl", &state.display().to_string());
        let cluster = dir.join("cluster.toml");
        std::fs::write(&cluster, text).expect("cluster copy");
        Local {
            bin_dir: bins.dir().display().to_string(),
            port,
            state,
            cluster,
        }
    }

    fn localize(&self, words: &[String], instance: &str) -> Vec<String> {
        words
            .iter()
            .map(|w| {
                w.replace("/opt/cpgrl/bin", &self.bin_dir)
                    .replace(
                        "/opt/cpgrl/configs",
                        &workspace().join("configs").display().to_string(),
                    )
                    .replace("10.0.0.1:7447", &format!("127.0.0.1:{}", self.port))
                    .replace("0.0.0.0:7447", &format!("127.0.0.1:{}", self.port))
                    .replace("/var/lib/cpgrl", &self.state.display().to_string())
                    .replace(
                        "configs/cluster/cluster.toml",
                        &self.cluster.display().to_string(),
                    )
                    .replace("%i", instance)
            })
            .collect()
    }
}

fn spawn(dir: &Path, name: &str, words: &[String]) -> Proc {
    Proc::spawn(dir, name, Path::new(&words[0]), &words[1..]).expect(name)
}

#[test]
fn systemd_units_run_on_localhost() {
    let _g = serial();
    let t0 = Instant::now();
    let bins = bins().expect("binaries");
    let dir = scratch("systemd");
    let local = Local::new(&dir, &bins);
    let router = local.localize(&exec_start("configs/cluster/systemd/router.service"), "");
    let mut learner = local.localize(&exec_start("configs/cluster/systemd/learner.service"), "");
    learner.extend(args(&["--iterations", "2", "--envs", "64"]));
    let actor = exec_start("configs/cluster/systemd/actor@.service");
    let _router = spawn(&dir, "router", &router);
    let _actors: Vec<Proc> = (0..2)
        .map(|id| {
            spawn(
                &dir,
                &format!("actor-{id}"),
                &local.localize(&actor, &id.to_string()),
            )
        })
        .collect();
    // WorkingDirectory=/opt/cpgrl → the workspace (the unit's relative --config).
    let out = Command::new(&learner[0])
        .args(&learner[1..])
        .current_dir(workspace())
        .env("RUST_LOG", "info,zenoh=warn")
        .stdin(Stdio::null())
        .output()
        .expect("learner");
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "learner.service failed\n{text}");
    let line = last_json(&text).expect("result line");
    assert_eq!(line["final"], true, "{line}");
    let run = cluster_run_id();
    assert!(
        local
            .state
            .join("store")
            .join(&run)
            .join("final.msg")
            .is_file(),
        "the router stored no final policy\n{line}"
    );
    eprintln!("test took {:.1} s", t0.elapsed().as_secs_f64());
}

fn cluster_run_id() -> String {
    learner::cluster_config::ClusterConfig::from_file(
        &workspace().join("configs/cluster/cluster.toml"),
    )
    .expect("cluster.toml")
    .run_id
}

#[test]
fn slurm_script_runs_on_localhost() {
    let _g = serial();
    let t0 = Instant::now();
    let bins = bins().expect("binaries");
    let dir = scratch("slurm");
    // `srun` runs its command here (its options dropped); `scontrol show hostnames` names
    // this machine twice (the head and one actor node); `scontrol requeue` does nothing.
    let shims = dir.join("shims");
    std::fs::create_dir_all(&shims).unwrap();
    let write = |name: &str, body: &str| {
        let p = shims.join(name);
        std::fs::write(&p, body).unwrap();
        Command::new("chmod").arg("+x").arg(&p).status().unwrap();
    };
    write(
        "srun",
        "#!/bin/bash\nwhile [ $# -gt 0 ]; do case \"$1\" in -w) shift 2 ;; -*) shift ;; *) break ;; esac; done\nexec \"$@\"\n",
    );
    write(
        "scontrol",
        "#!/bin/bash\ncase \"$1 $2\" in 'show hostnames') printf '127.0.0.1\\n127.0.0.1\\n' ;; esac\n",
    );
    let run_dir = dir.join("run");
    let path = format!(
        "{}:{}",
        shims.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let log = dir.join("sbatch.log");
    let f = std::fs::File::create(&log).unwrap();
    let mut child = Command::new("bash")
        .arg(workspace().join("configs/cluster/slurm/cpgrl.sbatch"))
        .current_dir(workspace())
        .env("PATH", path)
        .env("SLURM_JOB_NODELIST", "localhost")
        .env("SLURM_JOB_ID", "1")
        .env("BIN", bins.dir())
        .env("RUN_ID", "slurm-e2e")
        .env("RUN_DIR", &run_dir)
        .env("ACTORS_PER_NODE", "2")
        .env("PORT", free_port().to_string())
        .env("LEARNER_ARGS", "--iterations 2 --envs 64")
        .env("RUST_LOG", "info,zenoh=warn")
        .stdin(Stdio::null())
        .stdout(f.try_clone().unwrap())
        .stderr(f)
        .process_group(0)
        .spawn()
        .expect("bash");
    let t = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if t.elapsed() > Duration::from_secs(300) {
            break None;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    // The actors outlive the script (Slurm ends them with the job): end the group.
    signal_group(child.id(), "KILL");
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(
        status.is_some_and(|s| s.success()),
        "cpgrl.sbatch: {status:?}\n{text}"
    );
    let line = last_json(&text).expect("result line");
    assert_eq!(line["final"], true, "{line}");
    assert!(run_dir.join("policy.safetensors").is_file());
    assert!(
        run_dir.join("store/slurm-e2e/final.msg").is_file(),
        "{text}"
    );
    eprintln!("test took {:.1} s", t0.elapsed().as_secs_f64());
}

#[test]
fn router_acl_is_the_one_cluster_toml_generates() {
    let ws = workspace();
    let (cluster, base) = (
        "configs/cluster/cluster.toml",
        "configs/zenoh/router-tls.json5",
    );
    let c = learner::cluster_config::ClusterConfig::from_file(&ws.join(cluster)).unwrap();
    let base_text = std::fs::read_to_string(ws.join(base)).unwrap();
    let want = learner::cluster_config::router_acl_config(
        &c,
        &base_text,
        Path::new(cluster),
        Path::new(base),
    )
    .unwrap();
    let have = std::fs::read_to_string(ws.join("configs/zenoh/router-tls-acl.json5")).unwrap();
    assert!(
        have == want,
        "configs/zenoh/router-tls-acl.json5 is not what {cluster} generates: run\n  \
         target/release/learner acl --cluster {cluster} --out configs/zenoh/router-tls-acl.json5"
    );
    // Every actor of the cluster file and every robot has its subject.
    for (_, id, _, _) in c.actor_instances() {
        assert!(
            have.contains(&format!("\"cert_common_names\":[\"actor-{id}\"]")),
            "actor {id}"
        );
    }
    for r in c.deploy.iter().flat_map(|d| &d.robots) {
        assert!(
            have.contains(&format!("\"cert_common_names\":[\"deploy-{r}\"]")),
            "robot {r}"
        );
    }
    // Any number of actors: a host with seven more.
    let text = std::fs::read_to_string(ws.join(cluster)).unwrap()
        + "\n[[actors]]\nhost = \"10.0.0.9\"\ncount = 7\nfirst_id = 40\nenvs = 8\nthreads = 1\n";
    let big = learner::cluster_config::ClusterConfig::from_toml_str(&text).unwrap();
    let acl = big.acl_spec().to_json().unwrap().to_string();
    assert!(acl.contains("actor-46") && !acl.contains("actor-47"));
}

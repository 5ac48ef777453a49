//! Four "hosts" in their own network namespaces — router, learner, actor 0, actor 1 —
//! each joined by a veth pair to a bridge in a fifth namespace (10.77.<k>.1–4/24), all
//! traffic over TCP across the bridge. Then a partition longer than the lease (both actor
//! hosts' links down): the actors leave liveliness, and after the links come back they
//! reconnect and training continues. Skipped, with a message, where network namespaces
//! cannot be created (needs root).

use cpgrl_e2e::*;
use std::process::Command;
use std::time::Duration;

/// The hosts, in address order (10.77.<k>.1 is the router).
const HOSTS: [&str; 4] = ["router", "learner", "actor0", "actor1"];

struct Netns {
    hub: String,
    hosts: Vec<String>,
    tag: u32,
}

fn ip(args: &[&str]) -> bool {
    Command::new("ip")
        .args(args)
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

impl Netns {
    fn create(tag: u32) -> Option<Netns> {
        let hub = format!("cpgrl-hub-{tag}");
        if !ip(&["netns", "add", &hub]) {
            return None;
        }
        // From here on, Drop removes whatever was created, even on failure.
        let mut n = Netns {
            hub,
            hosts: Vec::new(),
            tag,
        };
        let sub = tag % 200 + 20;
        let mut ok = ip(&["-n", &n.hub, "link", "add", "br0", "type", "bridge"])
            && ip(&["-n", &n.hub, "link", "set", "br0", "up"]);
        for (k, h) in HOSTS.iter().enumerate() {
            if !ok {
                break;
            }
            let ns = format!("cpgrl-{h}-{tag}");
            ok = ip(&["netns", "add", &ns]);
            if !ok {
                break;
            }
            n.hosts.push(ns.clone());
            let (v, p) = (n.veth(k), format!("cp{k}-{tag}"));
            ok = ip(&["link", "add", &v, "type", "veth", "peer", "name", &p])
                && ip(&["link", "set", &v, "netns", &ns])
                && ip(&["link", "set", &p, "netns", &n.hub])
                && ip(&["-n", &n.hub, "link", "set", &p, "master", "br0"])
                && ip(&["-n", &n.hub, "link", "set", &p, "up"])
                && ip(&[
                    "-n",
                    &ns,
                    "addr",
                    "add",
                    &format!("10.77.{sub}.{}/24", k + 1),
                    "dev",
                    &v,
                ])
                && ip(&["-n", &ns, "link", "set", &v, "up"])
                && ip(&["-n", &ns, "link", "set", "lo", "up"]);
        }
        ok.then_some(n)
    }

    /// The host-side interface of host `k`.
    fn veth(&self, k: usize) -> String {
        format!("cv{k}-{}", self.tag)
    }

    fn set_link(&self, k: usize, up: bool) -> bool {
        ip(&[
            "-n",
            &self.hosts[k],
            "link",
            "set",
            &self.veth(k),
            if up { "up" } else { "down" },
        ])
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        for h in &self.hosts {
            ip(&["netns", "del", h]);
        }
        ip(&["netns", "del", &self.hub]);
    }
}

#[test]
fn router_learner_and_actors_on_own_hosts_survive_a_partition_longer_than_the_lease() {
    let _g = serial();
    let tag = std::process::id() % 10_000;
    let Some(ns) = Netns::create(tag) else {
        eprintln!("SKIPPED: cannot create network namespaces here (`ip netns add` needs root)");
        return;
    };
    let b = bins().expect("binaries");
    let dir = scratch("netns");
    let config = small_config(&dir, 8, 1_000_000, 1_000_000);
    let run_dir = dir.join("run");
    let sub = tag % 200 + 20;
    let endpoint = format!("tcp/10.77.{sub}.1:7447");
    let run = "e2e-netns";
    let in_ns = |ns: &str, bin: &std::path::Path, rest: &[&str]| -> Vec<String> {
        let mut v = args(&["netns", "exec", ns, bin.to_str().unwrap()]);
        v.extend(rest.iter().map(|s| s.to_string()));
        v
    };
    let ipbin = std::path::Path::new("ip");
    let _router = Proc::spawn(
        &dir,
        "router",
        ipbin,
        &in_ns(
            &ns.hosts[0],
            &b.broker,
            &["--listen", &endpoint, "--lease-ms", "1000"],
        ),
    )
    .unwrap();
    let _learner = Proc::spawn(
        &dir,
        "learner",
        ipbin,
        &in_ns(
            &ns.hosts[1],
            &b.learner,
            &[
                "serve",
                "--config",
                config.to_str().unwrap(),
                "--connect",
                &endpoint,
                "--run",
                run,
                "--lease-ms",
                "1000",
                "--envs-per-actor",
                "4",
                "--actor-threads",
                "1",
                "--quiet",
            ],
        ),
    )
    .unwrap();
    let actors: Vec<Proc> = (0..2)
        .map(|id| {
            Proc::spawn(
                &dir,
                &format!("actor-{id}"),
                ipbin,
                &in_ns(
                    &ns.hosts[2 + id as usize],
                    &b.actor,
                    &[
                        "--connect",
                        &endpoint,
                        "--run",
                        run,
                        "--id",
                        &id.to_string(),
                        "--lease-ms",
                        "1000",
                    ],
                ),
            )
            .unwrap()
        })
        .collect();
    let s = wait_status(&run_dir, 60, "training across the bridge", |s| {
        version(s) >= 3 && live_incarnation(s, 0).is_some() && live_incarnation(s, 1).is_some()
    })
    .unwrap();
    let inc0 = live_incarnation(&s, 0).unwrap();
    assert!(ns.set_link(2, false) && ns.set_link(3, false));
    let s = wait_status(
        &run_dir,
        15,
        "actors leave liveliness during the partition",
        |s| live_incarnation(s, 0).is_none() && live_incarnation(s, 1).is_none(),
    )
    .unwrap();
    let v = version(&s);
    std::thread::sleep(Duration::from_secs(2));
    assert!(ns.set_link(2, true) && ns.set_link(3, true));
    let s = wait_status(
        &run_dir,
        60,
        "actors reconnect and training continues",
        |s| {
            version(s) >= v + 3
                && live_incarnation(s, 0).is_some()
                && live_incarnation(s, 1).is_some()
        },
    )
    .unwrap();
    assert_eq!(
        live_incarnation(&s, 0).unwrap(),
        inc0,
        "same process, same incarnation"
    );
    assert!(balanced(&s), "{s}");
    drop(actors);
    eprintln!("netns: {s}");
}

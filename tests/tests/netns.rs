//! Two "hosts" in network namespaces joined by a veth pair (10.77.<k>.1 ↔ 10.77.<k>.2):
//! router + learner on one, two actors on the other, all over the veth link. Then a
//! partition longer than the lease (`ip link set … down` in the actor host): the actors leave
//! liveliness, and after the link comes back they reconnect and training continues.
//! Skipped, with a message, where network namespaces cannot be created (needs root).

use cpgrl_e2e::*;
use std::process::Command;
use std::time::Duration;

struct Netns {
    a: String,
    b: String,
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
        let (a, b) = (format!("cpgrl-a-{tag}"), format!("cpgrl-b-{tag}"));
        if !ip(&["netns", "add", &a]) {
            return None;
        }
        let n = Netns { a, b };
        let sub = tag % 200 + 20;
        let (va, vb) = (format!("cva{tag}"), format!("cvb{tag}"));
        let ok = ip(&["netns", "add", &n.b])
            && ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])
            && ip(&["link", "set", &va, "netns", &n.a])
            && ip(&["link", "set", &vb, "netns", &n.b])
            && ip(&[
                "-n",
                &n.a,
                "addr",
                "add",
                &format!("10.77.{sub}.1/24"),
                "dev",
                &va,
            ])
            && ip(&[
                "-n",
                &n.b,
                "addr",
                "add",
                &format!("10.77.{sub}.2/24"),
                "dev",
                &vb,
            ])
            && ip(&["-n", &n.a, "link", "set", &va, "up"])
            && ip(&["-n", &n.b, "link", "set", &vb, "up"])
            && ip(&["-n", &n.a, "link", "set", "lo", "up"])
            && ip(&["-n", &n.b, "link", "set", "lo", "up"]);
        ok.then_some(n)
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        ip(&["netns", "del", &self.a]);
        ip(&["netns", "del", &self.b]);
    }
}

#[test]
fn two_hosts_over_veth_survive_a_partition_longer_than_the_lease() {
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
            &ns.a,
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
            &ns.a,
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
                    &ns.b,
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
    let s = wait_status(&run_dir, 60, "training across the veth link", |s| {
        version(s) >= 3 && live_incarnation(s, 0).is_some() && live_incarnation(s, 1).is_some()
    })
    .unwrap();
    let inc0 = live_incarnation(&s, 0).unwrap();
    let vb = format!("cvb{tag}");
    assert!(ip(&["-n", &ns.b, "link", "set", &vb, "down"]));
    let s = wait_status(
        &run_dir,
        15,
        "actors leave liveliness during the partition",
        |s| live_incarnation(s, 0).is_none() && live_incarnation(s, 1).is_none(),
    )
    .unwrap();
    let v = version(&s);
    std::thread::sleep(Duration::from_secs(2));
    assert!(ip(&["-n", &ns.b, "link", "set", &vb, "up"]));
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

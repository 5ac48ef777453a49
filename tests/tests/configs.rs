//! The multi-machine launch files under `configs/cluster/` and the container image they run
//! are syntactically valid and agree with `cluster.toml`, with our CLIs and with each other:
//! `cluster.toml` parses with the Rust type (unknown keys refused), systemd units parse as
//! INI with the sections and keys systemd needs, the Kubernetes manifests parse as YAML with
//! the expected kinds, and every command line in them names a real binary and only flags that
//! binary accepts (asked from its `--help`). The root `Dockerfile` copies sources that exist
//! and binaries of workspace packages; the manifests use its tag, its binaries and its user,
//! every Service they name exists and reaches a container port, state lives on persistent
//! volumes, and every launch file trains the README's walking recipe.

use cpgrl_e2e::{bins, workspace};
use learner::cluster_config::ClusterConfig;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

fn read(rel: &str) -> String {
    std::fs::read_to_string(workspace().join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"))
}

fn cluster() -> ClusterConfig {
    ClusterConfig::from_toml_str(&read("configs/cluster/cluster.toml")).expect("cluster.toml")
}

/// Minimal systemd INI: `[Section]` headers, `Key=Value` lines, `#`/`;` comments.
fn parse_unit(text: &str) -> BTreeMap<String, BTreeMap<String, String>> {
    let mut out: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    let mut section = None;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
            continue;
        }
        if let Some(name) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = Some(name.to_string());
            out.entry(name.to_string()).or_default();
            continue;
        }
        let (k, v) = line
            .split_once('=')
            .unwrap_or_else(|| panic!("line {}: not Key=Value: {raw}", i + 1));
        let s = section
            .clone()
            .unwrap_or_else(|| panic!("line {}: key outside a section", i + 1));
        out.entry(s)
            .or_default()
            .insert(k.trim().into(), v.trim().into());
    }
    out
}

/// The long flags `program [sub] --help` lists.
fn flags_of(program: &Path, sub: Option<&str>) -> BTreeSet<String> {
    let mut c = Command::new(program);
    if let Some(s) = sub {
        c.arg(s);
    }
    let out = c.arg("--help").output().expect("--help");
    assert!(out.status.success(), "{} --help failed", program.display());
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .filter_map(|w| w.strip_prefix("--"))
        .map(|w| {
            w.trim_end_matches(|c: char| !(c.is_alphanumeric() || c == '-'))
                .to_string()
        })
        .filter(|w| !w.is_empty())
        .collect()
}

/// Check one command line (`/opt/cpgrl/bin/<prog> [sub] --flag …`) against our CLIs.
fn check_command(words: &[String], ctx: &str) {
    let b = bins().expect("binaries");
    let prog = Path::new(&words[0])
        .file_name()
        .and_then(|f| f.to_str())
        .unwrap_or_default()
        .to_string();
    let (path, sub) = match prog.as_str() {
        "broker" => (b.broker.clone(), None),
        "actor" => (b.actor.clone(), None),
        "learner" => (b.learner.clone(), Some(words[1].as_str())),
        other => panic!("{ctx}: unknown program {other}"),
    };
    let known = flags_of(&path, sub);
    for w in words.iter().skip(1) {
        if let Some(f) = w.strip_prefix("--") {
            assert!(
                known.contains(f),
                "{ctx}: {prog} has no flag --{f} (has {known:?})"
            );
        }
    }
}

fn words(s: &str) -> Vec<String> {
    s.split_whitespace().map(str::to_owned).collect()
}

fn flag<'a>(w: &'a [String], f: &str) -> Option<&'a str> {
    w.iter()
        .position(|x| x == f)
        .and_then(|i| w.get(i + 1))
        .map(|s| s.as_str())
}

/// The Kubernetes manifests (`configs/cluster/k8s/*.yaml`, sorted): every YAML document
/// with the name of its file.
fn k8s_docs() -> Vec<(String, serde_yaml::Value)> {
    let dir = workspace().join("configs/cluster/k8s");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| {
            e.expect("dir entry")
                .file_name()
                .to_string_lossy()
                .into_owned()
        })
        .filter(|n| n.ends_with(".yaml"))
        .collect();
    files.sort();
    let mut out = Vec::new();
    for f in files {
        let text = read(&format!("configs/cluster/k8s/{f}"));
        for doc in serde_yaml::Deserializer::from_str(&text) {
            let v: serde_yaml::Value = serde::Deserialize::deserialize(doc).expect(&f);
            out.push((f.clone(), v));
        }
    }
    out
}

/// A container's command line: `command` + `args`; a `/bin/sh -c "exec …"` wrapper is
/// unwrapped and `$JOB_COMPLETION_INDEX` set to 0.
fn container_command(ct: &serde_yaml::Value) -> Vec<String> {
    let strings = |v: &serde_yaml::Value| -> Vec<String> {
        v.as_sequence()
            .map(|s| {
                s.iter()
                    .map(|w| w.as_str().expect("string in command").to_string())
                    .collect()
            })
            .unwrap_or_default()
    };
    let mut cmd = strings(&ct["command"]);
    cmd.extend(strings(&ct["args"]));
    assert!(!cmd.is_empty(), "container without a command: {ct:?}");
    if cmd[0] == "/bin/sh" {
        assert_eq!(cmd[1], "-c", "{cmd:?}");
        words(
            &cmd[2]
                .replace("exec ", "")
                .replace("$JOB_COMPLETION_INDEX", "0"),
        )
    } else {
        cmd
    }
}

/// The string map at `v` (labels, selectors); empty when absent.
fn string_map(v: &serde_yaml::Value) -> BTreeMap<String, String> {
    v.as_mapping()
        .map(|m| {
            m.iter()
                .map(|(k, v)| {
                    let s = |x: &serde_yaml::Value| {
                        x.as_str()
                            .map(str::to_owned)
                            .unwrap_or_else(|| format!("{x:?}"))
                    };
                    (s(k), s(v))
                })
                .collect()
        })
        .unwrap_or_default()
}

fn seq(v: &serde_yaml::Value) -> &[serde_yaml::Value] {
    v.as_sequence().map(Vec::as_slice).unwrap_or_default()
}

/// The pod template of one workload (Deployment, StatefulSet, Job) of the manifests.
struct Pod {
    /// `<file>: <Kind> <name>`.
    ctx: String,
    /// The workload document.
    workload: serde_yaml::Value,
    /// `spec.template.metadata.labels`.
    labels: BTreeMap<String, String>,
}

impl Pod {
    fn spec(&self) -> &serde_yaml::Value {
        &self.workload["spec"]["template"]["spec"]
    }

    /// Containers and init containers.
    fn containers(&self) -> impl Iterator<Item = &serde_yaml::Value> {
        seq(&self.spec()["initContainers"])
            .iter()
            .chain(seq(&self.spec()["containers"]))
    }
}

fn pods(docs: &[(String, serde_yaml::Value)]) -> Vec<Pod> {
    docs.iter()
        .filter(|(_, v)| v["spec"]["template"]["spec"]["containers"].is_sequence())
        .map(|(f, v)| Pod {
            ctx: format!(
                "{f}: {} {}",
                v["kind"].as_str().unwrap_or("?"),
                v["metadata"]["name"].as_str().unwrap_or("?")
            ),
            workload: v.clone(),
            labels: string_map(&v["spec"]["template"]["metadata"]["labels"]),
        })
        .collect()
}

/// The documents of one kind, by `metadata.name`.
fn named<'a>(
    docs: &'a [(String, serde_yaml::Value)],
    kind: &str,
) -> BTreeMap<String, &'a serde_yaml::Value> {
    docs.iter()
        .filter(|(_, v)| v["kind"].as_str() == Some(kind))
        .map(|(f, v)| {
            let name = v["metadata"]["name"]
                .as_str()
                .unwrap_or_else(|| panic!("{f}: {kind} without a name"));
            (name.to_string(), v)
        })
        .collect()
}

fn is_subset(sub: &BTreeMap<String, String>, of: &BTreeMap<String, String>) -> bool {
    sub.iter().all(|(k, v)| of.get(k) == Some(v))
}

/// The `<proto>/<host>:<port>` endpoints among `words` (comma-separated lists included) whose
/// host is a name rather than an address, as (first DNS label, port): a Service name.
fn named_endpoints(words: &[String]) -> Vec<(String, u16)> {
    let mut out = Vec::new();
    for w in words.iter().flat_map(|w| w.split(',')) {
        let Some((proto, rest)) = w.split_once('/') else {
            continue;
        };
        if proto.is_empty() || !proto.chars().all(|c| c.is_ascii_alphabetic()) {
            continue;
        }
        let Some((host, port)) = rest.rsplit_once(':') else {
            continue;
        };
        let Ok(port) = port.parse::<u16>() else {
            continue;
        };
        if host.starts_with('[') || host.parse::<std::net::IpAddr>().is_ok() {
            continue;
        }
        let name = host.split('.').next().unwrap_or_default();
        if name.starts_with(|c: char| c.is_ascii_alphabetic()) {
            out.push((name.to_string(), port));
        }
    }
    out
}

/// The ports a command line listens on (`--listen <proto>/<addr>:<port>`).
fn listen_ports(words: &[String]) -> BTreeSet<u16> {
    words
        .windows(2)
        .filter(|w| w[0] == "--listen")
        .flat_map(|w| w[1].split(','))
        .filter_map(|e| e.rsplit_once(':').and_then(|(_, p)| p.parse().ok()))
        .collect()
}

/// One instruction of the `Dockerfile`: keyword (upper case) and arguments, continuation
/// lines joined, the JSON-array form parsed.
struct Instr {
    op: String,
    args: Vec<String>,
}

impl Instr {
    /// Leading `--key=value` flags, and the remaining arguments.
    fn flags_and_args(&self) -> (BTreeMap<String, String>, &[String]) {
        let n = self.args.iter().take_while(|a| a.starts_with("--")).count();
        let flags = self.args[..n]
            .iter()
            .map(|a| {
                let (k, v) = a[2..].split_once('=').unwrap_or((&a[2..], ""));
                (k.to_string(), v.to_string())
            })
            .collect();
        (flags, &self.args[n..])
    }
}

/// One `FROM` stage of the `Dockerfile`.
struct Stage {
    base: String,
    name: Option<String>,
    instrs: Vec<Instr>,
}

impl Stage {
    /// The stage's last `WORKDIR` (`/` without one).
    fn workdir(&self) -> String {
        self.instrs
            .iter()
            .filter(|i| i.op == "WORKDIR")
            .filter_map(|i| i.args.first().cloned())
            .next_back()
            .unwrap_or_else(|| "/".into())
    }

    /// The words of each `RUN`.
    fn runs(&self) -> impl Iterator<Item = &[String]> {
        self.instrs
            .iter()
            .filter(|i| i.op == "RUN")
            .map(|i| i.flags_and_args().1)
    }
}

fn dockerfile() -> Vec<Stage> {
    let text = read("Dockerfile");
    let mut instrs = Vec::new();
    let mut cur = String::new();
    for line in text.lines() {
        let t = line.trim();
        if t.starts_with('#') || (cur.is_empty() && t.is_empty()) {
            continue;
        }
        if let Some(head) = t.strip_suffix('\\') {
            cur.push_str(head);
            cur.push(' ');
            continue;
        }
        cur.push_str(t);
        let (op, rest) = cur.split_once(char::is_whitespace).unwrap_or((&cur, ""));
        let rest = rest.trim();
        let args = if rest.starts_with('[') {
            serde_json::from_str(rest).unwrap_or_else(|e| panic!("Dockerfile: {rest}: {e}"))
        } else {
            words(rest)
        };
        instrs.push(Instr {
            op: op.to_uppercase(),
            args,
        });
        cur.clear();
    }
    assert!(cur.is_empty(), "Dockerfile ends in a continued line");
    let mut stages: Vec<Stage> = Vec::new();
    for i in instrs {
        if i.op == "FROM" {
            let (_, a) = i.flags_and_args();
            let name = match a {
                [_, as_, n] if as_.eq_ignore_ascii_case("as") => Some(n.clone()),
                [_] => None,
                _ => panic!("Dockerfile: FROM {a:?}"),
            };
            stages.push(Stage {
                base: a[0].clone(),
                name,
                instrs: Vec::new(),
            });
        } else {
            stages
                .last_mut()
                .unwrap_or_else(|| panic!("Dockerfile: {} before FROM", i.op))
                .instrs
                .push(i);
        }
    }
    stages
}

/// Where the image installs the binaries.
const IMAGE_BIN: &str = "/opt/cpgrl/bin";

/// The binaries the final stage copies into [`IMAGE_BIN`].
fn image_bins(stages: &[Stage]) -> BTreeSet<String> {
    let last = stages.last().expect("a FROM");
    let mut out = BTreeSet::new();
    for i in last.instrs.iter().filter(|i| i.op == "COPY") {
        let (_, a) = i.flags_and_args();
        let (dest, srcs) = a.split_last().expect("COPY <src>… <dest>");
        if dest.trim_end_matches('/') == IMAGE_BIN {
            for s in srcs {
                out.insert(s.rsplit('/').next().unwrap_or_default().to_string());
            }
        }
    }
    out
}

/// The tag the `Dockerfile`'s header comment builds (`docker build -t <tag> .`).
fn image_tag() -> String {
    read("Dockerfile")
        .lines()
        .take_while(|l| l.starts_with('#'))
        .find_map(|l| {
            let w = words(l.trim_start_matches('#'));
            (w.len() >= 4 && w[0] == "docker" && w[1] == "build")
                .then(|| flag(&w, "-t").map(str::to_owned))
                .flatten()
        })
        .expect("the Dockerfile header says `docker build -t <tag> .`")
}

/// The uid and gid of the image's user, from the final stage's `groupadd --gid` and
/// `useradd --uid`, and that user's name, from its last `USER`.
fn image_user(stages: &[Stage]) -> (String, u64, u64) {
    let last = stages.last().expect("a FROM");
    let user = last
        .instrs
        .iter()
        .filter(|i| i.op == "USER")
        .filter_map(|i| i.args.first().cloned())
        .next_back()
        .expect("the image sets a USER");
    let id = |cmd: &str, f: &str| -> u64 {
        last.runs()
            .find_map(|r| {
                let i = r.iter().position(|w| w == cmd)?;
                flag(&r[i..], f).map(|v| v.parse().expect("numeric id"))
            })
            .unwrap_or_else(|| panic!("no {cmd} {f} in the final stage"))
    };
    (user, id("useradd", "--uid"), id("groupadd", "--gid"))
}

/// The binaries of each workspace package (`[[bin]]` entries and `src/main.rs`), from
/// `cargo metadata`.
fn workspace_bins() -> BTreeMap<String, BTreeSet<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .arg("--manifest-path")
        .arg(workspace().join("Cargo.toml"))
        .output()
        .expect("cargo metadata");
    assert!(
        out.status.success(),
        "cargo metadata: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("metadata JSON");
    v["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .map(|p| {
            let bins = p["targets"]
                .as_array()
                .expect("targets")
                .iter()
                .filter(|t| {
                    t["kind"]
                        .as_array()
                        .is_some_and(|k| k.iter().any(|k| k == "bin"))
                })
                .map(|t| t["name"].as_str().expect("target name").to_string())
                .collect();
            (p["name"].as_str().expect("package name").to_string(), bins)
        })
        .collect()
}

/// A `.dockerignore` / `.gitignore` pattern matched against a `/`-separated relative path:
/// `*` and `?` within one component, `**` for any number of components; a pattern that
/// matches a directory matches everything below it.
fn glob_match(pattern: &[&str], path: &[&str]) -> bool {
    fn component(p: &[u8], s: &[u8]) -> bool {
        match (p.first(), s.first()) {
            (None, None) => true,
            (Some(b'*'), _) => component(&p[1..], s) || (!s.is_empty() && component(p, &s[1..])),
            (Some(b'?'), Some(_)) => component(&p[1..], &s[1..]),
            (Some(a), Some(b)) if a == b => component(&p[1..], &s[1..]),
            _ => false,
        }
    }
    match pattern.first() {
        None => true,
        Some(&"**") => (0..=path.len()).any(|k| glob_match(&pattern[1..], &path[k..])),
        Some(p) => {
            !path.is_empty()
                && component(p.as_bytes(), path[0].as_bytes())
                && glob_match(&pattern[1..], &path[1..])
        }
    }
}

/// Whether an ignore file's `patterns` exclude `rel` (last match wins, `!` re-includes).
/// With `anchored` false (`.gitignore`), a pattern without an inner `/` matches at any depth.
fn ignored(patterns: &str, rel: &str, anchored: bool) -> bool {
    let path: Vec<&str> = rel
        .split('/')
        .filter(|c| !c.is_empty() && *c != ".")
        .collect();
    let mut out = false;
    for line in patterns.lines().map(str::trim) {
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let (neg, p) = match line.strip_prefix('!') {
            Some(p) => (true, p),
            None => (false, line),
        };
        let p = p.trim_end_matches('/');
        let p = if !anchored && !p.trim_start_matches('/').contains('/') {
            format!("**/{}", p.trim_start_matches('/'))
        } else {
            p.trim_start_matches('/').to_string()
        };
        let pat: Vec<&str> = p.split('/').collect();
        if glob_match(&pat, &path) {
            out = !neg;
        }
    }
    out
}

/// Files under `rel` (itself, if a file), as paths relative to the workspace root.
fn files_under(rel: &str) -> Vec<String> {
    let root = workspace();
    let mut out = Vec::new();
    let mut todo = vec![rel.trim_end_matches('/').to_string()];
    while let Some(r) = todo.pop() {
        let p = root.join(&r);
        if p.is_dir() {
            for e in std::fs::read_dir(&p).unwrap_or_else(|e| panic!("{r}: {e}")) {
                let name = e.expect("dir entry").file_name();
                todo.push(format!("{r}/{}", name.to_string_lossy()));
            }
        } else {
            out.push(r);
        }
    }
    out
}

/// One command line of a launch file, with the directory it runs in: an absolute path, or
/// `.` for a checkout of this repository (the Slurm script runs from one).
struct Launch {
    ctx: String,
    cwd: String,
    words: Vec<String>,
}

/// The program of a command line: the file name of its first word.
fn program(words: &[String]) -> &str {
    words[0].rsplit('/').next().unwrap_or_default()
}

/// Every command line of the launch files: the Kubernetes containers (in the image's
/// WORKDIR unless `workingDir` says otherwise), the systemd units' `ExecStart` (`%i` = 0; in
/// `/` unless `WorkingDirectory=`), and the Slurm script's `"$BIN/<program>" …` lines.
fn launch_commands() -> Vec<Launch> {
    let mut out = Vec::new();
    let image_wd = dockerfile().last().expect("a FROM").workdir();
    for p in pods(&k8s_docs()) {
        for ct in p.containers() {
            out.push(Launch {
                ctx: p.ctx.clone(),
                cwd: ct["workingDir"].as_str().unwrap_or(&image_wd).to_string(),
                words: container_command(ct),
            });
        }
    }
    for unit in ["router.service", "learner.service", "actor@.service"] {
        let u = parse_unit(&read(&format!("configs/cluster/systemd/{unit}")));
        let svc = &u["Service"];
        out.push(Launch {
            ctx: unit.into(),
            cwd: svc
                .get("WorkingDirectory")
                .cloned()
                .unwrap_or_else(|| "/".into()),
            words: words(&svc["ExecStart"].replace("%i", "0")),
        });
    }
    let text = read("configs/cluster/slurm/cpgrl.sbatch").replace("\\\n", " ");
    for line in text.lines() {
        let w: Vec<String> = words(line)
            .into_iter()
            .skip_while(|w| !w.starts_with("\"$BIN/"))
            .map(|w| w.trim_matches('"').to_string())
            .filter(|w| w != "&")
            .collect();
        if !w.is_empty() {
            out.push(Launch {
                ctx: "cpgrl.sbatch".into(),
                cwd: ".".into(),
                words: w,
            });
        }
    }
    out
}

/// The repository path a launch file's argument `arg` names when it points into
/// `configs/`: `/opt/cpgrl/configs/…` is the installed tree (the image copies `configs/`
/// there, the systemd units' install does too); a relative `configs/…` resolves against
/// `cwd`, which must then be `/opt/cpgrl` or a checkout. `Err` for a path that resolves
/// elsewhere.
fn repo_config_path(arg: &str, cwd: &str) -> Option<Result<String, String>> {
    let arg = arg.split_once('=').map_or(arg, |(_, v)| v);
    if !arg.contains("configs/") {
        return None;
    }
    Some(if let Some(rel) = arg.strip_prefix("/opt/cpgrl/") {
        Ok(rel.to_string())
    } else if arg.starts_with("configs/") && (cwd == "." || cwd == "/opt/cpgrl") {
        Ok(arg.to_string())
    } else {
        Err(format!("{arg} (in {cwd}) is not under /opt/cpgrl/configs"))
    })
}

/// The training config of the README's walking recipe.
const WALKING_RECIPE: &str = "configs/train/forward_cpu.toml";

#[test]
fn cluster_toml_is_valid_and_refuses_unknown_keys() {
    let c = cluster();
    assert_eq!(c.actor_instances().len(), 4);
    let text = read("configs/cluster/cluster.toml");
    let bad = text.replace("[protocol]\n", "[protocol]\nmax_lag = 3\n");
    assert!(
        ClusterConfig::from_toml_str(&bad).is_err(),
        "unknown key accepted"
    );
    let dup = text.replace("first_id = 2", "first_id = 1");
    assert!(
        ClusterConfig::from_toml_str(&dup).is_err(),
        "duplicate actor id accepted"
    );
    let tls_mismatch = format!("{text}\n[tls]\nca = \"ca.pem\"\ndir = \"tls\"\n");
    assert!(
        ClusterConfig::from_toml_str(&tls_mismatch).is_err(),
        "tcp endpoints with TLS accepted"
    );
    assert!(workspace().join(&c.learner.train_config).exists());
}

#[test]
fn systemd_units_parse_and_run_our_binaries() {
    let c = cluster();
    for unit in ["router.service", "learner.service", "actor@.service"] {
        let text = read(&format!("configs/cluster/systemd/{unit}"));
        let u = parse_unit(&text);
        for s in ["Unit", "Service", "Install"] {
            assert!(u.contains_key(s), "{unit}: no [{s}]");
        }
        let svc = &u["Service"];
        assert!(svc.contains_key("Restart"), "{unit}: no Restart=");
        let exec = words(
            svc.get("ExecStart")
                .unwrap_or_else(|| panic!("{unit}: no ExecStart")),
        );
        let exec: Vec<String> = exec.iter().map(|w| w.replace("%i", "0")).collect();
        check_command(&exec, unit);
        if unit == "actor@.service" {
            assert!(
                text.contains("--id %i"),
                "actor unit must use the instance as id"
            );
            assert_eq!(flag(&exec, "--run"), Some(c.run_id.as_str()));
            assert_eq!(
                flag(&exec, "--connect"),
                Some(c.router.endpoints[0].as_str())
            );
            assert_eq!(
                flag(&exec, "--lease-ms"),
                Some(c.protocol.lease_ms.to_string().as_str())
            );
        }
        if unit == "router.service" {
            assert_eq!(flag(&exec, "--listen"), Some(c.router.listen[0].as_str()));
        }
        if unit == "learner.service" {
            assert!(exec.iter().any(|w| w == "--resume"));
            assert_eq!(
                flag(&exec, "--cluster"),
                Some("configs/cluster/cluster.toml")
            );
        }
    }
}

#[test]
fn kubernetes_manifests_parse_and_agree() {
    let c = cluster();
    let mut kinds: BTreeMap<String, Vec<serde_yaml::Value>> = BTreeMap::new();
    for (f, v) in k8s_docs() {
        let kind = v["kind"]
            .as_str()
            .unwrap_or_else(|| panic!("{f}: no kind"))
            .to_string();
        assert!(v["apiVersion"].as_str().is_some(), "{f}: no apiVersion");
        assert!(v["metadata"]["name"].as_str().is_some(), "{f}: no name");
        if let Some(containers) = v["spec"]["template"]["spec"]["containers"].as_sequence() {
            for ct in containers {
                let line = container_command(ct);
                check_command(&line, &f);
                if let Some(run) = flag(&line, "--run") {
                    assert_eq!(run, c.run_id, "{f}: run id");
                }
            }
        }
        kinds.entry(kind).or_default().push(v);
    }
    for k in [
        "Deployment",
        "Service",
        "StatefulSet",
        "Job",
        "PersistentVolumeClaim",
    ] {
        assert!(kinds.contains_key(k), "no {k}");
    }
    let job = &kinds["Job"][0];
    assert_eq!(job["spec"]["completionMode"].as_str(), Some("Indexed"));
    assert_eq!(
        job["spec"]["completions"].as_u64(),
        Some(c.actor_instances().len() as u64)
    );
    assert!(kinds["StatefulSet"][0]["spec"]["volumeClaimTemplates"]
        .as_sequence()
        .is_some());
    assert!(
        kinds["Service"]
            .iter()
            .any(|s| s["metadata"]["name"].as_str() == Some("cpgrl-router")),
        "no Service cpgrl-router"
    );
}

#[test]
fn slurm_script_is_bash_and_uses_real_flags() {
    let text = read("configs/cluster/slurm/cpgrl.sbatch");
    assert!(text.starts_with("#!/bin/bash"));
    assert!(text.contains("#SBATCH --signal=B:USR1@") && text.contains("--requeue"));
    let st = Command::new("bash")
        .arg("-n")
        .arg(workspace().join("configs/cluster/slurm/cpgrl.sbatch"))
        .status()
        .expect("bash");
    assert!(st.success(), "bash -n failed");
    for line in text.lines() {
        let l = line
            .trim()
            .trim_end_matches('\\')
            .trim()
            .trim_end_matches('&')
            .trim();
        for prog in ["\"$BIN/broker\"", "\"$BIN/learner\"", "\"$BIN/actor\""] {
            if let Some(rest) = l.strip_prefix(prog) {
                let name = prog.trim_matches('"').trim_start_matches("$BIN/");
                let mut w = vec![name.to_string()];
                w.extend(words(rest));
                // continuation lines of the learner command
                if name == "learner" {
                    let idx = text.find(line).unwrap() + line.len();
                    if let Some(next) = text[idx..].lines().nth(1) {
                        w.extend(words(next.trim().trim_end_matches('&')));
                    }
                }
                check_command(&w, "cpgrl.sbatch");
            }
        }
    }
}

#[test]
fn dockerfile_copies_existing_sources_and_workspace_binaries() {
    let stages = dockerfile();
    assert!(stages.len() >= 2, "a build stage and a runtime stage");
    let packages = workspace_bins();
    let dockerignore = read(".dockerignore");
    let gitignore = read(".gitignore");
    for s in &stages {
        for i in s.instrs.iter().filter(|i| i.op == "COPY" || i.op == "ADD") {
            assert_eq!(i.op, "COPY", "ADD {:?}: COPY is enough", i.args);
            let (flags, a) = i.flags_and_args();
            let (_, srcs) = a.split_last().expect("COPY <src>… <dest>");
            assert!(!srcs.is_empty(), "COPY {a:?}: no source");
            let Some(from) = flags.get("from") else {
                // From the build context: the source exists, and .dockerignore keeps it and
                // every file below it that git keeps.
                for src in srcs {
                    let rel = src.trim_start_matches("./");
                    assert!(workspace().join(rel).exists(), "COPY {src}: no such path");
                    for f in files_under(rel) {
                        if !ignored(&gitignore, &f, false) {
                            assert!(
                                !ignored(&dockerignore, &f, true),
                                "COPY {src}: .dockerignore drops {f}"
                            );
                        }
                    }
                }
                continue;
            };
            let b = stages
                .iter()
                .find(|b| b.name.as_deref() == Some(from.as_str()))
                .unwrap_or_else(|| panic!("COPY --from={from}: no such stage"));
            let built: BTreeSet<String> = b
                .runs()
                .filter(|r| r.windows(2).any(|w| w[0] == "cargo" && w[1] == "build"))
                .flat_map(|r| {
                    assert!(
                        r.iter().any(|w| w == "--release") && r.iter().any(|w| w == "--locked"),
                        "cargo build without --release --locked: {r:?}"
                    );
                    r.windows(2)
                        .filter(|w| w[0] == "-p")
                        .map(|w| w[1].clone())
                        .collect::<Vec<_>>()
                })
                .collect();
            for p in &built {
                assert!(
                    packages.contains_key(p),
                    "cargo build -p {p}: no such package"
                );
            }
            let release = format!("{}/target/release/", b.workdir().trim_end_matches('/'));
            for src in srcs {
                let name = src
                    .strip_prefix(&release)
                    .unwrap_or_else(|| panic!("COPY --from={from} {src}: not in {release}"));
                let (pkg, _) = packages
                    .iter()
                    .find(|(_, bins)| bins.contains(name))
                    .unwrap_or_else(|| panic!("{src}: not a binary of a workspace package"));
                assert!(
                    built.contains(pkg),
                    "{src}: a binary of {pkg}, which stage {from} does not build"
                );
            }
        }
    }
    let installed = image_bins(&stages);
    for b in ["actor", "learner", "broker", "deploy"] {
        assert!(installed.contains(b), "the image has no {IMAGE_BIN}/{b}");
    }
    let last = stages.last().unwrap();
    assert!(
        last.instrs.iter().any(|i| i.op == "COPY"
            && i.args == ["configs".to_string(), "/opt/cpgrl/configs".to_string()]),
        "the image does not COPY configs /opt/cpgrl/configs"
    );
    assert_eq!(last.workdir(), "/opt/cpgrl");
    let (user, uid, _) = image_user(&stages);
    assert_eq!(user, "cpgrl");
    assert_ne!(uid, 0, "cpgrl is root");
    for ignored_dir in ["target", ".git", "runs"] {
        assert!(
            ignored(&dockerignore, &format!("{ignored_dir}/x"), true),
            ".dockerignore keeps {ignored_dir}/"
        );
    }
}

#[test]
fn dockerfile_builder_and_runtime_share_a_debian_release() {
    let stages = dockerfile();
    let builder = stages
        .iter()
        .find(|s| s.runs().any(|r| r.iter().any(|w| w == "cargo")))
        .expect("a stage running cargo");
    let (image, tag) = builder
        .base
        .split_once(':')
        .expect("a tagged builder image");
    assert_eq!(image, "rust");
    let (version, release) = tag
        .split_once('-')
        .expect("rust:<version>-<debian release>");
    let v: Vec<u64> = version
        .split('.')
        .map(|x| x.parse().expect("numeric version"))
        .collect();
    assert_eq!(v.len(), 3, "rust:{tag}: pin the full version");
    let manifest: toml::Value = toml::from_str(&read("Cargo.toml")).expect("Cargo.toml");
    let msrv: Vec<u64> = manifest["workspace"]["package"]["rust-version"]
        .as_str()
        .expect("rust-version")
        .split('.')
        .map(|x| x.parse().expect("numeric rust-version"))
        .collect();
    assert!(
        v >= msrv,
        "rust:{version} is older than rust-version {msrv:?}"
    );
    let runtime = &stages.last().unwrap().base;
    assert_eq!(
        runtime,
        &format!("debian:{release}-slim"),
        "the runtime is not the builder's Debian ({release})"
    );
}

#[test]
fn manifest_images_are_the_dockerfile_tag() {
    let tag = image_tag();
    let mut n = 0;
    for p in pods(&k8s_docs()) {
        for ct in p.containers() {
            assert_eq!(ct["image"].as_str(), Some(tag.as_str()), "{}", p.ctx);
            // A locally built tag: the kubelet's default for `:latest` (Always) would pull.
            assert!(
                matches!(
                    ct["imagePullPolicy"].as_str(),
                    Some("IfNotPresent" | "Never")
                ),
                "{}: imagePullPolicy {:?} pulls {tag}",
                p.ctx,
                ct["imagePullPolicy"]
            );
            n += 1;
        }
    }
    assert!(n >= 3, "router, learner and actor containers");
    assert!(
        read("docs/cluster.md").contains(&format!("docker build -t {tag} .")),
        "docs/cluster.md does not build {tag}"
    );
}

#[test]
fn manifests_run_binaries_the_image_installs() {
    let installed = image_bins(&dockerfile());
    for p in pods(&k8s_docs()) {
        for ct in p.containers() {
            let cmd = container_command(ct);
            let dir = Path::new(&cmd[0]).parent().and_then(Path::to_str);
            assert_eq!(dir, Some(IMAGE_BIN), "{}: runs {}", p.ctx, cmd[0]);
            assert!(
                installed.contains(program(&cmd)),
                "{}: the image has no {}",
                p.ctx,
                cmd[0]
            );
        }
    }
}

#[test]
fn referenced_services_exist_select_pods_and_match_ports() {
    let docs = k8s_docs();
    let pods = pods(&docs);
    let services = named(&docs, "Service");
    for p in &pods {
        let sel = string_map(&p.workload["spec"]["selector"]["matchLabels"]);
        assert!(
            sel.is_empty() || is_subset(&sel, &p.labels),
            "{}: selector {sel:?} does not match its template {:?}",
            p.ctx,
            p.labels
        );
    }
    // Every Service selects pods, and each of its ports reaches a port a selected
    // container declares (and listens on, when its command has --listen).
    for (name, svc) in &services {
        let sel = string_map(&svc["spec"]["selector"]);
        assert!(!sel.is_empty(), "Service {name}: no selector");
        let selected: Vec<&Pod> = pods.iter().filter(|p| is_subset(&sel, &p.labels)).collect();
        assert!(!selected.is_empty(), "Service {name}: selects no pod");
        let headless = svc["spec"]["clusterIP"].as_str() == Some("None");
        let ports = seq(&svc["spec"]["ports"]);
        assert!(headless || !ports.is_empty(), "Service {name}: no ports");
        for port in ports {
            let target = match &port["targetPort"] {
                serde_yaml::Value::Null => &port["port"],
                t => t,
            };
            let hit = selected.iter().flat_map(|p| p.containers()).find_map(|ct| {
                seq(&ct["ports"])
                    .iter()
                    .find(|cp| match target {
                        serde_yaml::Value::String(n) => cp["name"].as_str() == Some(n.as_str()),
                        t => cp["containerPort"].as_u64() == t.as_u64(),
                    })
                    .map(|cp| (ct, cp["containerPort"].as_u64().expect("containerPort")))
            });
            let (ct, cp) = hit.unwrap_or_else(|| {
                panic!("Service {name}: targetPort {target:?} is no container port")
            });
            let listen = listen_ports(&container_command(ct));
            assert!(
                listen.is_empty() || listen.contains(&(cp as u16)),
                "Service {name}: container port {cp}, but the container listens on {listen:?}"
            );
        }
    }
    // Every Service a command connects to or a StatefulSet names.
    let mut refs = 0;
    for p in &pods {
        for ct in p.containers() {
            for (host, port) in named_endpoints(&container_command(ct)) {
                let svc = services
                    .get(&host)
                    .unwrap_or_else(|| panic!("{}: connects to {host}, no such Service", p.ctx));
                assert!(
                    seq(&svc["spec"]["ports"])
                        .iter()
                        .any(|sp| sp["port"].as_u64() == Some(port.into())),
                    "{}: connects to {host}:{port}, which Service {host} does not expose",
                    p.ctx
                );
                refs += 1;
            }
        }
        if let Some(name) = p.workload["spec"]["serviceName"].as_str() {
            let svc = services
                .get(name)
                .unwrap_or_else(|| panic!("{}: serviceName {name}, no such Service", p.ctx));
            assert_eq!(
                svc["spec"]["clusterIP"].as_str(),
                Some("None"),
                "Service {name} governs a StatefulSet: headless"
            );
            assert!(
                is_subset(&string_map(&svc["spec"]["selector"]), &p.labels),
                "Service {name} does not select the pods of {}",
                p.ctx
            );
            refs += 1;
        }
    }
    assert!(
        refs >= 3,
        "learner and actors connect, the StatefulSet names its Service"
    );
}

#[test]
fn pods_keep_state_on_volumes_the_image_user_can_write() {
    let stages = dockerfile();
    let (_, uid, gid) = image_user(&stages);
    let docs = k8s_docs();
    let claims = named(&docs, "PersistentVolumeClaim");
    let mut used = BTreeSet::new();
    let mut store = false;
    for p in pods(&docs) {
        let sc = &p.spec()["securityContext"];
        assert_eq!(sc["runAsUser"].as_u64(), Some(uid), "{}: runAsUser", p.ctx);
        assert_eq!(sc["runAsNonRoot"].as_bool(), Some(true), "{}", p.ctx);
        let volumes: BTreeMap<&str, &serde_yaml::Value> = seq(&p.spec()["volumes"])
            .iter()
            .map(|v| (v["name"].as_str().expect("volume name"), v))
            .collect();
        let templates: BTreeSet<&str> = seq(&p.workload["spec"]["volumeClaimTemplates"])
            .iter()
            .map(|t| t["metadata"]["name"].as_str().expect("claim template name"))
            .collect();
        for ct in p.containers() {
            // Mount path of each persistent volume of this container.
            let mut persistent = Vec::new();
            for m in seq(&ct["volumeMounts"]) {
                let name = m["name"].as_str().expect("mount name");
                let path = m["mountPath"].as_str().expect("mountPath");
                let claim = if templates.contains(name) {
                    None
                } else {
                    let v = volumes
                        .get(name)
                        .unwrap_or_else(|| panic!("{}: mounts {name}, no such volume", p.ctx));
                    match v["persistentVolumeClaim"]["claimName"].as_str() {
                        Some(c) => Some(c),
                        None => continue,
                    }
                };
                if let Some(c) = claim {
                    let pvc = claims
                        .get(c)
                        .unwrap_or_else(|| panic!("{}: claim {c}, no such PVC", p.ctx));
                    used.insert(c.to_string());
                    let rwo = seq(&pvc["spec"]["accessModes"])
                        .iter()
                        .any(|m| m.as_str() == Some("ReadWriteOnce"));
                    if rwo && p.workload["kind"].as_str() == Some("Deployment") {
                        assert_eq!(
                            p.workload["spec"]["strategy"]["type"].as_str(),
                            Some("Recreate"),
                            "{}: a ReadWriteOnce claim needs the Recreate strategy",
                            p.ctx
                        );
                        assert_eq!(p.workload["spec"]["replicas"].as_u64(), Some(1));
                    }
                }
                assert_eq!(
                    sc["fsGroup"].as_u64(),
                    Some(gid),
                    "{}: {path} is not writable for the image's group",
                    p.ctx
                );
                persistent.push(path.trim_end_matches('/').to_string());
            }
            let cmd = container_command(ct);
            for f in ["--store", "--out"] {
                if let Some(dir) = flag(&cmd, f) {
                    assert!(
                        persistent
                            .iter()
                            .any(|m| dir == m || dir.starts_with(&format!("{m}/"))),
                        "{}: {f} {dir} is on no persistent volume ({persistent:?})",
                        p.ctx
                    );
                }
            }
            store |= program(&cmd) == "broker" && flag(&cmd, "--store").is_some();
        }
    }
    assert!(store, "the router runs without --store");
    for c in claims.keys() {
        assert!(used.contains(c), "PVC {c} is mounted by no pod");
    }
}

#[test]
fn every_launch_file_trains_the_walking_recipe() {
    assert!(
        read("README.md").contains(&format!("--config {WALKING_RECIPE}")),
        "the README does not train {WALKING_RECIPE}"
    );
    assert_eq!(cluster().learner.train_config, Path::new(WALKING_RECIPE));
    let launches = launch_commands();
    let mut learners = BTreeSet::new();
    for l in &launches {
        if program(&l.words) == "learner" {
            assert_eq!(
                flag(&l.words, "--config"),
                Some(WALKING_RECIPE),
                "{}: the learner's --config",
                l.ctx
            );
            learners.insert(l.ctx.clone());
        }
        for w in &l.words {
            if let Some(rel) = repo_config_path(w, &l.cwd) {
                let rel = rel.unwrap_or_else(|e| panic!("{}: {e}", l.ctx));
                assert!(workspace().join(&rel).exists(), "{}: no {rel}", l.ctx);
            }
        }
    }
    for ctx in [
        "learner.yaml: StatefulSet cpgrl-learner",
        "learner.service",
        "cpgrl.sbatch",
    ] {
        assert!(
            learners.contains(ctx),
            "no learner command in {ctx} ({learners:?})"
        );
    }
}

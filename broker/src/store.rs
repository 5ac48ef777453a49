//! The router's policy store: per run, the last `policy/final` and the last `policy/v/<n>`
//! (answered as `policy/latest`), kept in memory and on disk, so a robot that starts after
//! the learner exited — or after the router restarted — still gets the signed weights.
//!
//! - **In**: the router's own session subscribes `cpgrl/*/policy/final` and
//!   `cpgrl/*/policy/v/*`. Each sample is decoded with its run's [`Codec`] before it is kept
//!   (bounded decode; a malformed one is dropped and counted in [`PolicyStore::rejects`]).
//!   Signatures are not checked here: the store does not know whom the robots trust, and the
//!   robot checks every policy, stored or live, against its own trusted keys.
//! - **Out**: a queryable on `cpgrl/*/policy/final` and `cpgrl/*/policy/latest` replies with
//!   every stored message whose key intersects the query's. A `policy/final` query for a
//!   single run the store holds no final policy for gets an *error* reply saying whether the
//!   run is known (training, latest version n) or unknown (with the runs it does know), so a
//!   robot given a wrong `--run` can say so instead of waiting forever.
//! - **Disk**: `<dir>/<run_id>/final.msg` and `latest.msg`, the encoded messages exactly as
//!   received, written atomically (temporary file, fsync, rename). [`PolicyStore::open`]
//!   reloads them; a file that no longer decodes is skipped with a warning and counted.
//!
//! zenoh's own storage manager would need its plugin ABI and a backend (the filesystem and
//! RocksDB backends build native libraries); two keys per run do not need either.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};

use thiserror::Error;
use zenoh::key_expr::KeyExpr;
use zenoh::Wait;

use crate::keys::{validate_id, RunKeys, ROOT};
use crate::msg::{Codec, Limits, Policy, RejectCounters};
use crate::session::SessionError;

/// How the store's error reply to a `policy/final` query of a run it has never seen begins
/// (the robot then stops with this message instead of waiting).
pub const UNKNOWN_RUN: &str = "unknown run";

/// File names inside `<dir>/<run_id>/`.
const FINAL_FILE: &str = "final.msg";
const LATEST_FILE: &str = "latest.msg";

/// A store error.
#[derive(Debug, Error)]
pub enum StoreError {
    /// The store directory could not be created, read or written.
    #[error("policy store {path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The key is not `cpgrl/<run>/policy/final` or `cpgrl/<run>/policy/v/<n>`.
    #[error("not a stored policy key: {0}")]
    Key(String),
    /// The message does not decode as a policy of its run.
    #[error("{key}: {msg}")]
    Decode {
        /// Key it came on.
        key: String,
        /// The codec's reason.
        msg: String,
    },
}

/// Which of a run's two stored policies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    /// `policy/final`.
    Final,
    /// `policy/latest` (the last `policy/v/<n>` received).
    Latest,
}

impl Slot {
    fn file(self) -> &'static str {
        match self {
            Slot::Final => FINAL_FILE,
            Slot::Latest => LATEST_FILE,
        }
    }

    /// The key this slot answers on: `policy/final` or `policy/latest` of `keys`' run.
    fn key(self, keys: &RunKeys) -> String {
        match self {
            Slot::Final => keys.policy_final(),
            Slot::Latest => keys.policy_latest(),
        }
    }
}

/// `cpgrl/<run>/policy/final` → `(run, Final)`; `cpgrl/<run>/policy/v/<n>` → `(run, Latest)`.
pub fn parse_policy_key(key: &str) -> Option<(&str, Slot)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let (run, tail) = rest.split_once('/')?;
    validate_id(run).ok()?;
    match tail {
        "policy/final" => Some((run, Slot::Final)),
        t => {
            let v = t.strip_prefix("policy/v/")?;
            v.parse::<u64>().ok()?;
            Some((run, Slot::Latest))
        }
    }
}

/// One stored message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stored {
    /// Header policy version.
    pub version: u64,
    /// The encoded message.
    pub bytes: Vec<u8>,
}

#[derive(Debug, Default)]
struct RunEntry {
    final_policy: Option<Stored>,
    latest: Option<Stored>,
}

impl RunEntry {
    fn slot(&mut self, s: Slot) -> &mut Option<Stored> {
        match s {
            Slot::Final => &mut self.final_policy,
            Slot::Latest => &mut self.latest,
        }
    }
}

/// What a `policy/final` or `policy/latest` query gets from the store.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Answer {
    /// Stored messages whose key intersects the query: `(key, bytes)`.
    Replies(Vec<(String, Vec<u8>)>),
    /// Nothing stored for the query; the reason (sent as an error reply for a `policy/final`
    /// query naming one run).
    Missing(String),
    /// Nothing to say (e.g. `policy/latest` of a run the store has not seen: the learner's
    /// own queryable answers while it runs).
    Silent,
}

/// The stored policies of every run (see the module doc).
#[derive(Debug)]
pub struct PolicyStore {
    dir: Option<PathBuf>,
    runs: Mutex<BTreeMap<String, RunEntry>>,
    /// Samples and files refused by the codec.
    pub rejects: RejectCounters,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::Io {
        path: path.to_owned(),
        source,
    }
}

fn check(run: &str, key: &str, bytes: &[u8], rejects: &RejectCounters) -> Result<u64, StoreError> {
    let codec = Codec::new(run, Limits::default());
    codec
        .decode_as_counted::<Policy>(bytes, rejects)
        .map(|(h, _)| h.policy_version)
        .map_err(|e| StoreError::Decode {
            key: key.to_owned(),
            msg: e.to_string(),
        })
}

/// Write `bytes` to `path` atomically: a temporary file beside it, fsync, rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let tmp = path.with_extension("msg.tmp");
    {
        let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(bytes).map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
    }
    std::fs::rename(&tmp, path).map_err(io(path))
}

impl PolicyStore {
    /// A store kept in memory only (lost when the router stops).
    pub fn in_memory() -> Self {
        Self {
            dir: None,
            runs: Mutex::new(BTreeMap::new()),
            rejects: RejectCounters::new(),
        }
    }

    /// A store persisted under `dir` (created if missing); what it holds from an earlier
    /// router is loaded.
    pub fn open(dir: &Path) -> Result<Self, StoreError> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let store = Self {
            dir: Some(dir.to_owned()),
            ..Self::in_memory()
        };
        let mut runs = BTreeMap::new();
        for entry in std::fs::read_dir(dir).map_err(io(dir))? {
            let entry = entry.map_err(io(dir))?;
            let Some(run) = entry.file_name().to_str().map(str::to_owned) else {
                continue;
            };
            if validate_id(&run).is_err() || !entry.path().is_dir() {
                continue;
            }
            let Ok(keys) = RunKeys::new(&run) else {
                continue;
            };
            let mut e = RunEntry::default();
            for slot in [Slot::Final, Slot::Latest] {
                let path = entry.path().join(slot.file());
                let bytes = match std::fs::read(&path) {
                    Ok(b) => b,
                    Err(err) if err.kind() == std::io::ErrorKind::NotFound => continue,
                    Err(err) => return Err(io(&path)(err)),
                };
                let key = slot.key(&keys);
                match check(&run, &key, &bytes, &store.rejects) {
                    Ok(version) => *e.slot(slot) = Some(Stored { version, bytes }),
                    Err(err) => {
                        tracing::warn!(path = %path.display(), error = %err, "stored policy skipped")
                    }
                }
            }
            if e.final_policy.is_some() || e.latest.is_some() {
                runs.insert(run, e);
            }
        }
        *store.lock() = runs;
        Ok(store)
    }

    fn lock(&self) -> MutexGuard<'_, BTreeMap<String, RunEntry>> {
        self.runs.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Keep the policy message `bytes` that arrived on `key` (`policy/final` or
    /// `policy/v/<n>`): decoded first, then stored in memory and, with a directory, on disk.
    pub fn insert(&self, key: &str, bytes: &[u8]) -> Result<(String, Slot, u64), StoreError> {
        let (run, slot) = parse_policy_key(key).ok_or_else(|| StoreError::Key(key.to_owned()))?;
        let version = check(run, key, bytes, &self.rejects)?;
        if let Some(dir) = &self.dir {
            let run_dir = dir.join(run);
            std::fs::create_dir_all(&run_dir).map_err(io(&run_dir))?;
            write_atomic(&run_dir.join(slot.file()), bytes)?;
        }
        *self.lock().entry(run.to_owned()).or_default().slot(slot) = Some(Stored {
            version,
            bytes: bytes.to_vec(),
        });
        Ok((run.to_owned(), slot, version))
    }

    /// The stored message of `run`'s `slot`.
    pub fn get(&self, run: &str, slot: Slot) -> Option<Stored> {
        self.lock().get_mut(run).and_then(|e| e.slot(slot).clone())
    }

    /// Runs the store holds anything for.
    pub fn runs(&self) -> Vec<String> {
        self.lock().keys().cloned().collect()
    }

    /// What a query on `query` (a key expression under `cpgrl/*/policy/{final,latest}`) gets.
    pub fn answer(&self, query: &KeyExpr<'_>) -> Answer {
        let mut g = self.lock();
        let mut replies = Vec::new();
        for (run, e) in g.iter_mut() {
            let Ok(keys) = RunKeys::new(run) else {
                continue;
            };
            for slot in [Slot::Final, Slot::Latest] {
                let key = slot.key(&keys);
                let Ok(k) = KeyExpr::try_from(key.as_str()) else {
                    continue;
                };
                if let (true, Some(s)) = (query.intersects(&k), e.slot(slot).as_ref()) {
                    replies.push((key, s.bytes.clone()));
                }
            }
        }
        if !replies.is_empty() {
            return Answer::Replies(replies);
        }
        // One named run asking for its final policy: say why there is none.
        match parse_policy_key(query.as_str()) {
            Some((run, Slot::Final)) => Answer::Missing(match g.get_mut(run) {
                Some(e) => format!(
                    "run {run:?} has no final policy yet (latest version {}): training is \
                     still running or was interrupted",
                    e.latest.as_ref().map_or(0, |s| s.version)
                ),
                None => format!(
                    "{UNKNOWN_RUN} {run:?}: the router's policy store holds {}",
                    if g.is_empty() {
                        "no run".to_owned()
                    } else {
                        g.keys().cloned().collect::<Vec<_>>().join(", ")
                    }
                ),
            }),
            _ => Answer::Silent,
        }
    }
}

/// The zenoh declarations of a serving store (undeclared when dropped).
pub struct StoreHandles {
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
    _queryables: Vec<zenoh::query::Queryable<()>>,
}

/// Subscribe the policy keys of every run and answer `policy/final` / `policy/latest`
/// queries from `store`, on `session` (the router's own).
pub fn serve(
    session: &zenoh::Session,
    store: Arc<PolicyStore>,
) -> Result<StoreHandles, SessionError> {
    let zerr = |e: zenoh::Error| SessionError::Zenoh(e.to_string());
    let mut subs = Vec::new();
    let every = RunKeys::every_run();
    for key in [every.policy_final(), every.policy_versions()] {
        let store = store.clone();
        subs.push(
            session
                .declare_subscriber(key)
                .callback(move |s| {
                    let key = s.key_expr().as_str();
                    match store.insert(key, &s.payload().to_bytes()) {
                        Ok((run, Slot::Final, version)) => {
                            tracing::info!(%run, version, "stored the final policy")
                        }
                        Ok((run, Slot::Latest, version)) => {
                            tracing::debug!(%run, version, "stored the latest policy")
                        }
                        Err(e) => tracing::warn!(error = %e, "policy not stored"),
                    }
                })
                .wait()
                .map_err(zerr)?,
        );
    }
    let mut queryables = Vec::new();
    for key in [every.policy_final(), every.policy_latest()] {
        let store = store.clone();
        queryables.push(
            session
                .declare_queryable(key)
                .callback(move |q| match store.answer(q.key_expr()) {
                    Answer::Replies(r) => {
                        for (key, bytes) in r {
                            if let Err(e) = q.reply(key, bytes).wait() {
                                tracing::debug!(error = %e, "store reply failed");
                            }
                        }
                    }
                    Answer::Missing(why) => {
                        tracing::info!(query = %q.key_expr(), %why, "store: nothing to answer");
                        if let Err(e) = q.reply_err(why).wait() {
                            tracing::debug!(error = %e, "store error reply failed");
                        }
                    }
                    Answer::Silent => {}
                })
                .wait()
                .map_err(zerr)?,
        );
    }
    Ok(StoreHandles {
        _subs: subs,
        _queryables: queryables,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::Outbox;

    fn policy_msg(run: &str, version: u64) -> Vec<u8> {
        let p = Policy {
            signature: [1; 64],
            signer_key_id: [2; 32],
            action_std: vec![0.5; 12],
            file: vec![7; 100],
        };
        Outbox::new(Codec::new(run, Limits::default()), 0, 9)
            .encode_to_vec(version, &p)
            .unwrap()
    }

    #[test]
    fn keys_parse() {
        let every = RunKeys::every_run();
        assert_eq!(every.policy_final(), "cpgrl/*/policy/final");
        assert_eq!(every.policy_versions(), "cpgrl/*/policy/v/*");
        assert_eq!(every.policy_latest(), "cpgrl/*/policy/latest");
        assert_eq!(
            parse_policy_key("cpgrl/r1/policy/final"),
            Some(("r1", Slot::Final))
        );
        assert_eq!(
            parse_policy_key("cpgrl/r1/policy/v/12"),
            Some(("r1", Slot::Latest))
        );
        for bad in [
            "cpgrl/r1/policy/latest",
            "cpgrl/r1/policy/v/x",
            "cpgrl/*/policy/final",
            "other/r1/policy/final",
            "cpgrl/r1/traj/0",
        ] {
            assert_eq!(parse_policy_key(bad), None, "{bad}");
        }
    }

    #[test]
    fn persists_answers_and_explains_what_is_missing() {
        let dir = std::env::temp_dir().join(format!("cpgrl-store-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let s = PolicyStore::open(&dir).unwrap();
        s.insert("cpgrl/r1/policy/v/3", &policy_msg("r1", 3))
            .unwrap();
        let q = |k: &str| s.answer(&KeyExpr::try_from(k.to_owned()).unwrap());
        match q("cpgrl/r1/policy/final") {
            Answer::Missing(why) => assert!(why.contains("no final policy yet"), "{why}"),
            a => panic!("{a:?}"),
        }
        match q("cpgrl/r2/policy/final") {
            Answer::Missing(why) => {
                assert!(why.contains("unknown run") && why.contains("r1"), "{why}")
            }
            a => panic!("{a:?}"),
        }
        assert_eq!(q("cpgrl/r2/policy/latest"), Answer::Silent);
        s.insert("cpgrl/r1/policy/final", &policy_msg("r1", 4))
            .unwrap();
        // a message of another run on this run's key is refused and counted
        assert!(s
            .insert("cpgrl/r1/policy/final", &policy_msg("r2", 5))
            .is_err());
        assert!(s.insert("cpgrl/r1/policy/final", b"garbage").is_err());
        assert_eq!(s.rejects.snapshot().rejected.values().sum::<u64>(), 2);
        drop(s);
        // a new router on the same directory answers with what the first one stored
        let s = PolicyStore::open(&dir).unwrap();
        assert_eq!(s.get("r1", Slot::Final).unwrap().version, 4);
        assert_eq!(s.get("r1", Slot::Latest).unwrap().version, 3);
        match s.answer(&KeyExpr::try_from("cpgrl/*/policy/final").unwrap()) {
            Answer::Replies(r) => {
                assert_eq!(
                    r,
                    vec![("cpgrl/r1/policy/final".into(), policy_msg("r1", 4))]
                )
            }
            a => panic!("{a:?}"),
        }
        // a corrupted file is skipped, not served
        std::fs::write(dir.join("r1").join(FINAL_FILE), b"corrupt").unwrap();
        let s = PolicyStore::open(&dir).unwrap();
        assert!(s.get("r1", Slot::Final).is_none());
        assert!(s.get("r1", Slot::Latest).is_some());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

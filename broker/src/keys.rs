//! Every zenoh key expression cpgrl uses, in one place.
//!
//! All keys live under a per-run namespace `cpgrl/<run_id>/…` so two runs sharing one router
//! cannot cross-talk. Build keys only through [`RunKeys`]; never format key strings elsewhere.
//!
//! | key | who puts | who receives |
//! |---|---|---|
//! | `cpgrl/<run>/spec` | learner (put + queryable) | actors |
//! | `cpgrl/<run>/policy/v/<version>` | learner, on every update | actors (`policy/v/*`) |
//! | `cpgrl/<run>/policy/latest` | learner's queryable (late joiners `get` it) | actors |
//! | `cpgrl/<run>/policy/final` | learner, once | deploy |
//! | `cpgrl/<run>/traj/<actor_id>` | actor `<actor_id>` | learner (`traj/*`) |
//! | `cpgrl/<run>/credit/<actor_id>` | learner | actor `<actor_id>` |
//! | `cpgrl/<run>/alive/actor/<actor_id>/<incarnation>` | actor (liveliness token) | learner |
//! | `cpgrl/<run>/metrics` | anyone (Drop, DataLow) | learner, dashboards |
//! | `cpgrl/<run>/robot/<robot_id>/cmd` | operator | deploy on `<robot_id>` |
//!
//! Identifiers: `run_id` and `robot_id` are strings (validated by [`validate_id`]);
//! `actor_id` is a `u32` rendered in decimal (it equals the message header's sender id);
//! an incarnation is a `u64` rendered as 16 lowercase hex digits.

use thiserror::Error;

/// Root of every cpgrl key.
pub const ROOT: &str = "cpgrl";

/// Longest accepted run or robot id, in bytes.
pub const MAX_ID_LEN: usize = 64;

/// Why an identifier cannot be used as one key chunk.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum KeyError {
    /// The id is empty.
    #[error("empty id")]
    Empty,
    /// The id is longer than [`MAX_ID_LEN`].
    #[error("id of {0} bytes is longer than {MAX_ID_LEN}")]
    TooLong(usize),
    /// The id contains a character that is special in key expressions or unprintable.
    #[error("id {id:?} contains forbidden character {ch:?}")]
    ForbiddenChar {
        /// The offending id.
        id: String,
        /// The first forbidden character.
        ch: char,
    },
    /// The id starts with `@`, which zenoh reserves for verbatim chunks / the admin space.
    #[error("id {0:?} starts with '@' (reserved by zenoh)")]
    Reserved(String),
}

/// Check that `id` can be one chunk of a key expression: non-empty, at most
/// [`MAX_ID_LEN`] bytes, no `*`, `$`, `/`, `#`, `?`, no whitespace or control characters,
/// and no leading `@`.
pub fn validate_id(id: &str) -> Result<(), KeyError> {
    if id.is_empty() {
        return Err(KeyError::Empty);
    }
    if id.len() > MAX_ID_LEN {
        return Err(KeyError::TooLong(id.len()));
    }
    if let Some(ch) = id
        .chars()
        .find(|c| matches!(c, '*' | '$' | '/' | '#' | '?') || c.is_whitespace() || c.is_control())
    {
        return Err(KeyError::ForbiddenChar {
            id: id.to_owned(),
            ch,
        });
    }
    if id.starts_with('@') {
        return Err(KeyError::Reserved(id.to_owned()));
    }
    Ok(())
}

/// Key builder for one run: `cpgrl/<run_id>/…`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunKeys {
    run_id: String,
    prefix: String,
}

impl RunKeys {
    /// Keys for run `run_id` (validated).
    pub fn new(run_id: &str) -> Result<Self, KeyError> {
        validate_id(run_id)?;
        Ok(Self {
            run_id: run_id.to_owned(),
            prefix: format!("{ROOT}/{run_id}"),
        })
    }

    /// Keys with `*` in the run position: the same keys of every run on the router (what
    /// the router's policy store and the ACL match on). Its `run_id()` is `*`.
    pub fn every_run() -> Self {
        Self {
            run_id: "*".to_owned(),
            prefix: format!("{ROOT}/*"),
        }
    }

    /// The run id these keys were built for.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// `cpgrl/<run>` (no trailing slash).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// `cpgrl/<run>/**`: everything of this run.
    pub fn all(&self) -> String {
        format!("{}/**", self.prefix)
    }

    /// `cpgrl/<run>/spec`: the run spec.
    pub fn spec(&self) -> String {
        format!("{}/spec", self.prefix)
    }

    /// `cpgrl/<run>/policy/v/<version>`: published on every policy update.
    pub fn policy_version(&self, version: u64) -> String {
        format!("{}/policy/v/{version}", self.prefix)
    }

    /// `cpgrl/<run>/policy/v/*`: subscribe to every policy update.
    pub fn policy_versions(&self) -> String {
        format!("{}/policy/v/*", self.prefix)
    }

    /// `cpgrl/<run>/policy/latest`: the learner's queryable for late joiners.
    pub fn policy_latest(&self) -> String {
        format!("{}/policy/latest", self.prefix)
    }

    /// `cpgrl/<run>/policy/final`: the final policy, for deploy.
    pub fn policy_final(&self) -> String {
        format!("{}/policy/final", self.prefix)
    }

    /// `cpgrl/<run>/policy/**`: every policy key (what the ACL reserves for the learner).
    pub fn policy_all(&self) -> String {
        format!("{}/policy/**", self.prefix)
    }

    /// `cpgrl/<run>/traj/<actor_id>`: trajectory chunks of one actor.
    pub fn traj(&self, actor_id: u32) -> String {
        format!("{}/traj/{actor_id}", self.prefix)
    }

    /// `cpgrl/<run>/traj/*`: trajectory chunks of every actor (learner subscribes).
    pub fn traj_all(&self) -> String {
        format!("{}/traj/*", self.prefix)
    }

    /// `cpgrl/<run>/credit/<actor_id>`: credits granted to one actor.
    pub fn credit(&self, actor_id: u32) -> String {
        format!("{}/credit/{actor_id}", self.prefix)
    }

    /// `cpgrl/<run>/alive/actor/<actor_id>/<incarnation as 16 hex digits>`: liveliness token.
    pub fn alive_actor(&self, actor_id: u32, incarnation: u64) -> String {
        format!("{}/alive/actor/{actor_id}/{incarnation:016x}", self.prefix)
    }

    /// `cpgrl/<run>/alive/actor/**`: every actor's liveliness token.
    pub fn alive_actors(&self) -> String {
        format!("{}/alive/actor/**", self.prefix)
    }

    /// `cpgrl/<run>/metrics`.
    pub fn metrics(&self) -> String {
        format!("{}/metrics", self.prefix)
    }

    /// `cpgrl/<run>/robot/<robot_id>/cmd`: velocity / h / g_c / stop commands for one robot.
    pub fn robot_cmd(&self, robot_id: &str) -> Result<String, KeyError> {
        validate_id(robot_id)?;
        Ok(format!("{}/robot/{robot_id}/cmd", self.prefix))
    }

    /// Parse `(actor_id, incarnation)` out of a key built by [`Self::alive_actor`].
    pub fn parse_alive_actor(&self, key: &str) -> Option<(u32, u64)> {
        let rest = self.strip(key)?.strip_prefix("alive/actor/")?;
        let (id, inc) = rest.split_once('/')?;
        if inc.len() != 16 {
            return None;
        }
        Some((parse_dec_u32(id)?, u64::from_str_radix(inc, 16).ok()?))
    }

    /// Parse the actor id out of a key built by [`Self::traj`].
    pub fn parse_traj(&self, key: &str) -> Option<u32> {
        parse_dec_u32(self.strip(key)?.strip_prefix("traj/")?)
    }

    /// Parse the actor id out of a key built by [`Self::credit`].
    pub fn parse_credit(&self, key: &str) -> Option<u32> {
        parse_dec_u32(self.strip(key)?.strip_prefix("credit/")?)
    }

    /// Parse the version out of a key built by [`Self::policy_version`].
    pub fn parse_policy_version(&self, key: &str) -> Option<u64> {
        let s = self.strip(key)?.strip_prefix("policy/v/")?;
        if s.is_empty()
            || !s.bytes().all(|b| b.is_ascii_digit())
            || (s.len() > 1 && s.starts_with('0'))
        {
            return None;
        }
        s.parse().ok()
    }

    fn strip<'k>(&self, key: &'k str) -> Option<&'k str> {
        key.strip_prefix(self.prefix.as_str())?.strip_prefix('/')
    }
}

/// Canonical decimal u32 (no sign, no leading zeros).
fn parse_dec_u32(s: &str) -> Option<u32> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) || (s.len() > 1 && s.starts_with('0'))
    {
        return None;
    }
    s.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use zenoh::key_expr::KeyExpr;

    fn canonical(k: &str) {
        let ke = KeyExpr::try_from(k.to_owned()).unwrap_or_else(|e| panic!("{k}: {e}"));
        assert_eq!(ke.as_str(), k, "not canonical");
    }

    #[test]
    fn ids_are_validated() {
        for bad in [
            "", "a*b", "a$b", "a/b", "a#b", "a?b", "a b", "a\nb", "@x", "**",
        ] {
            assert!(validate_id(bad).is_err(), "{bad:?} accepted");
        }
        assert_eq!(validate_id(&"x".repeat(65)), Err(KeyError::TooLong(65)));
        for good in ["run-1", "2026_12_14.a", "A1", "x".repeat(64).as_str()] {
            validate_id(good).unwrap();
        }
        assert!(RunKeys::new("a/b").is_err());
        let k = RunKeys::new("r").unwrap();
        assert!(k.robot_cmd("").is_err());
        assert!(k.robot_cmd("a*").is_err());
    }

    #[test]
    fn keys_are_canonical_zenoh_key_exprs_under_the_run() {
        let k = RunKeys::new("run-7").unwrap();
        let all = [
            k.all(),
            k.spec(),
            k.policy_version(0),
            k.policy_version(u64::MAX),
            k.policy_versions(),
            k.policy_latest(),
            k.policy_final(),
            k.policy_all(),
            k.traj(0),
            k.traj(u32::MAX),
            k.traj_all(),
            k.credit(3),
            k.alive_actor(3, 0xdead_beef),
            k.alive_actors(),
            k.metrics(),
            k.robot_cmd("a1-0").unwrap(),
        ];
        for key in &all {
            canonical(key);
            assert!(key.starts_with("cpgrl/run-7/"), "{key}");
        }
        assert_eq!(k.policy_version(12), "cpgrl/run-7/policy/v/12");
        assert_eq!(
            k.alive_actor(3, 1),
            "cpgrl/run-7/alive/actor/3/0000000000000001"
        );
        assert_eq!(k.robot_cmd("a1-0").unwrap(), "cpgrl/run-7/robot/a1-0/cmd");
        // wildcard keys include their concrete members
        let inc = |a: &str, b: &str| {
            KeyExpr::try_from(a)
                .unwrap()
                .includes(&KeyExpr::try_from(b).unwrap())
        };
        assert!(inc(&k.policy_versions(), &k.policy_version(5)));
        assert!(inc(&k.traj_all(), &k.traj(5)));
        assert!(inc(&k.alive_actors(), &k.alive_actor(5, 9)));
        assert!(inc(&k.policy_all(), &k.policy_final()));
        assert!(!inc(&k.policy_versions(), &k.policy_latest()));
        assert!(!inc(&RunKeys::new("other").unwrap().all(), &k.spec()));
    }

    #[test]
    fn parsers_invert_builders() {
        let k = RunKeys::new("r1").unwrap();
        assert_eq!(
            k.parse_alive_actor(&k.alive_actor(7, u64::MAX)),
            Some((7, u64::MAX))
        );
        assert_eq!(k.parse_traj(&k.traj(42)), Some(42));
        assert_eq!(k.parse_credit(&k.credit(42)), Some(42));
        assert_eq!(k.parse_policy_version(&k.policy_version(99)), Some(99));
        assert_eq!(k.parse_traj("cpgrl/r2/traj/1"), None);
        assert_eq!(k.parse_traj("cpgrl/r1/traj/01"), None);
        assert_eq!(k.parse_traj("cpgrl/r1/traj/-1"), None);
        assert_eq!(k.parse_traj("cpgrl/r1/traj/4294967296"), None);
        assert_eq!(k.parse_alive_actor("cpgrl/r1/alive/actor/1/abc"), None);
        assert_eq!(k.parse_policy_version("cpgrl/r1/policy/v/"), None);
    }
}

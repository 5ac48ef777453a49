//! The distributed learner (`learner serve`): the training loop of [`crate::train`] with
//! the rollouts coming from actor processes over zenoh.
//!
//! What it publishes (keys from [`broker::RunKeys`]):
//! - `spec` (put once + queryable): the [`actor::spec::ActorSpec`] as JSON — env config, URDF text, T, seeds;
//! - `policy/v/<v>` on every version and the `policy/latest` queryable (late joiners), the
//!   message carrying the exploration std and, with a signing key, an Ed25519 signature;
//! - `policy/final` once at the end; `credit/<id>` for each live actor; `metrics` (Drop).
//!
//! **Credits** (cumulative, per actor incarnation, [`broker::msg::Credit`]): an actor may
//! have at most `credit_window` chunks collected-but-not-processed (in flight + waiting in the
//! learner's buffer): `grant = processed + reclaimed + window`, where processed counts the
//! chunks that left the buffer (consumed or dropped). A slow learner therefore pauses its
//! actors instead of buffering without bound or holding zenoh in Block. Grants are re-sent
//! every second (idempotent), so lost credits and router restarts heal; chunks lost in flight
//! (router restart) are reclaimed after `credit_timeout` without arrivals. Credit headers carry
//! the learner's current policy version, so an actor that missed a policy re-fetches it.
//!
//! **Schedules** ([`Schedule`]). *Overlap* uses the window rule above: actors collect while
//! the learner updates, so a chunk can be a version or more old when it is consumed. *Sync*
//! replaces it: grants are held from the moment a batch is
//! taken until the next version is published, then topped up so that the chunks pending
//! plus those granted and not yet arrived cover one batch (`num_envs` environments), to
//! the actors with the fewest in flight ([`credits::sync_top_up`]); the spec tells actors
//! to spend such a credit only with a policy at least as new as the version in its header.
//! Every chunk is then collected with the version it is consumed under, and none is
//! collected to be dropped; on one node, actors and update take turns on the cores.
//!
//! **Accounting** (every trajectory sample that reaches the subscriber lands in exactly one
//! bucket): `received = consumed + dropped_stale + rejected + discarded_dead + pending`.
//! - rejected: undecodable ([`broker::msg::RejectCounters`] reason), key/sender mismatch, duplicate or
//!   reordered sequence number, wrong shape for this run, or a policy version the learner
//!   never published;
//! - discarded_dead: from an incarnation that is not (or no longer) live — a dead actor's
//!   buffered chunks are discarded when its liveliness token goes away, and a restarted actor
//!   (new incarnation) supersedes the old one;
//! - dropped_stale: older than `max_policy_lag` versions when it arrives or when a batch is
//!   assembled;
//! - consumed: used in a PPO batch. A batch is the smallest run of whole chunks (arrival
//!   order) with at least `num_envs` environments × T steps; chunks are never split.
//!
//! Behaviour policy: PPO needs the behaviour means for its KL; the wire carries only
//! log-probs, so the learner keeps the last `max_policy_lag + 1` policies it published and
//! recomputes μ with the deploy crate's inference — the exact function the actor ran.
//!
//! Versions stay monotonic across restarts: every published version is recorded
//! (`published_version`, atomic), and `--resume` continues from
//! `max(checkpoint version, last published + 1)`.

//!
//! Files: [`options`] (how to serve a run, errors, the run spec), [`inbox`] (the trajectory
//! subscriber, membership and accounting), [`credits`] (the credit loop), [`broadcast`]
//! (signed policy publishing and the behaviour-policy ring), [`source`] (the zenoh
//! [`crate::train::RolloutSource`]), [`run`] (set-up and the run).

pub mod broadcast;
pub mod credits;
pub mod inbox;
pub mod options;
pub mod run;
pub mod source;

pub use inbox::{Counters, ServeOutcome, Status};
pub use options::{actor_spec, ClusterError, PublishLog, Schedule, ServeOptions};
pub use run::serve;

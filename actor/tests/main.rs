//! The integration tests of `actor`, one module per behaviour, linked into one test
//! binary (one link instead of one per file).

mod common;
mod env_episode;
mod env_open_loop;
/// The loopback helpers (free port, scratch directory) the broker and deploy tests use.
#[path = "../../broker/tests/common/net.rs"]
mod net;
mod robot_estimator;
mod robot_runtime;
mod robot_sim_a1;
mod robot_zenoh;
mod sim_determinism;
mod sim_hooks;
mod sim_model;
mod sim_stand;

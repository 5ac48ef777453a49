//! The integration tests of `tests`, one module per behaviour, linked into one test
//! binary (one link instead of one per file).

mod calibration;
mod cluster;
mod configs;
mod docs;
mod handoff;
mod launch;
mod netns;
mod readme;

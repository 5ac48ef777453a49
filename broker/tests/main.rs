//! The integration tests of `broker`, one module per behaviour, linked into one test
//! binary (one link instead of one per file).

mod codec;
mod common;
mod configs;
mod live;

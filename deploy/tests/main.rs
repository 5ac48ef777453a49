//! The integration tests of `deploy`, one module per behaviour, linked into one test
//! binary (one link instead of one per file).

mod a1_udp;
mod a1_wire;
mod command_line;
mod common;
mod controller_math;
mod policy_file;
mod policy_mlp;
mod policy_reload;
mod policy_signing;
#[cfg(target_os = "linux")]
mod runtime_realtime;
mod safety_fsm;
mod trained_box;
mod zenoh_link;

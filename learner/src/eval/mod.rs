//! Policy evaluation in the rapier A1 (the paper's §IV measurements).
//!
//! [`evaluate`] runs a policy file deterministically (the network mean, as deployed) in N
//! copies of the training environment — one per seed — for a fixed command, added load,
//! h and g_c (optionally changed on the fly by a [`Change`] schedule), and measures over
//! the window `[measure_from_s, duration_s]`: mean body-frame vx, vy, ωz, falls, duty
//! factor and gait period from the foot contacts ([`actor::gait`]), body height, foot
//! ground clearance and the mechanical cost of transport `Σ|τ·q̇|·dt / (m·g·d)`.
//!
//! With `record` set, environment 0 is also logged: [`Recording`] feeds the MCAP writer
//! ([`write_mcap`]: `foxglove.FrameTransforms` for the base, joint states, CPG state) and
//! the paper-style plots ([`plot_cpg`] Fig. 4, [`plot_foot_xz`] Fig. 5, [`plot_load_sweep`]
//! Fig. 6).
//!
//! One job per submodule: `spec` (what to run, its environment config), `run`
//! ([`evaluate`]), `result` ([`EvalResult`]), `recording` ([`Recording`], [`write_mcap`]),
//! `plots` (the figures), `table` ([`table_header`], [`table_row`]), `policies`
//! ([`zero_policy`], [`constant_policy`]) and `error` ([`EvalError`]).

mod error;
mod plots;
mod policies;
mod recording;
mod result;
mod run;
mod spec;
mod table;

pub use error::EvalError;
pub use plots::{plot_cpg, plot_foot_xz, plot_load_sweep, LoadSeries};
pub use policies::{constant_policy, zero_policy};
pub use recording::{write_mcap, Frame, Recording};
pub use result::{EvalResult, RewardSummary, SeedResult};
pub use run::evaluate;
pub use spec::{env_config_for, obs_space_of, Change, EvalSpec, Param};
pub use table::{table_header, table_row};

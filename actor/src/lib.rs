//! The actors' world: the rapier A1 ([`robot`]: URDF → rapier, [`sim`]: one world with
//! many robots, [`measure`]: fidelity and cost measurements), the CPG-RL environment
//! ([`env`], [`reward`], [`config`], gait metrics [`gait`]) and vectorized stepping ([`vec_env`]); rollouts
//! ([`rollout`]), their wire form ([`wire`]), the run spec ([`spec`]) and the actor process
//! that streams them to the learner over zenoh ([`worker`]). Every
//! environment runs the deploy crate's controller, so what is trained is what is deployed.

pub mod config;
pub mod env;
pub mod gait;
pub mod measure;
pub mod reward;
pub mod robot;
pub mod rollout;
pub mod sim;
pub mod sim_a1;
pub mod spec;
pub mod vec_env;
pub mod wire;
pub mod worker;

/// Resolve a path from a config: absolute paths as given; relative paths against the
/// current directory if they exist there, else against the workspace root.
pub fn resolve_path(p: &std::path::Path) -> std::path::PathBuf {
    if p.is_absolute() || p.exists() {
        return p.to_path_buf();
    }
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(p)
}

//! Roll out the zero action (μ 1.5, ω 2.25 Hz, ψ 0: an uncoupled trot from the reset's
//! trot phases) and report falls and forward speed — a sanity check of the env.
use actor::config::EnvConfig;
use actor::vec_env::VecEnv;
fn main() -> anyhow::Result<()> {
    let n = 16;
    let mut v = VecEnv::from_config(EnvConfig::default(), n, 1, 7)?;
    let mut falls = 0;
    let mut vx = 0.0;
    let steps = 1000;
    for _ in 0..steps {
        v.step(&vec![0.0; n * 12]);
        falls += v.buf.terminated.iter().filter(|x| **x == 1).count();
        for b in v.batches() {
            for e in &b.envs {
                vx += e.state.base_lin_vel[0];
            }
        }
    }
    println!(
        "falls {falls} in {n} envs × {steps} steps; mean body vx {:.3}",
        vx / (n * steps) as f64
    );
    Ok(())
}

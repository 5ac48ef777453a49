//! How fast can the CPG foot mapping turn the A1 in place with no feedback at all? Every
//! leg holds a constant (μ, ω, ψ = 0) and a fixed stepping direction φ set after reset:
//! "tangent" points each leg's stroke along the circle through its foot (the pattern an
//! in-place turn needs), "skid" strokes the left legs forward and the right legs back.
//! "side" strokes every leg sideways (φ = ±π/2) and "diag" at 45° (φ = π/4), the Table II
//! side-step and diagonal commands.
//! Prints the mean body-frame vx, vy and yaw rate over 5–15 s and falls for a few (μ, ω)
//! (a fall resets the robot; the pattern is set again) — the open-loop
//! ceiling the learned omnidirectional policy is compared with in docs/results.md.
use actor::config::EnvConfig;
use actor::vec_env::VecEnv;
use deploy::action::CpgActionMap;
use deploy::cpg::CpgSetpoints;

fn main() -> anyhow::Result<()> {
    // FR, FL, RR, RL feet at (±0.183, ±0.127) m from the trunk centre
    let t = (0.183f64).atan2(0.127);
    let pi = std::f64::consts::PI;
    let patterns: [(&str, [f64; 4]); 7] = [
        ("tangent+", [t, pi - t, -t, t - pi]),
        ("tangent-", [t - pi, -t, pi - t, t]),
        ("skid+", [pi - 1e-6, 0.0, pi - 1e-6, 0.0]),
        ("skid-", [0.0, pi - 1e-6, 0.0, pi - 1e-6]),
        ("side+", [pi / 2.0; 4]),
        ("side-", [-pi / 2.0; 4]),
        ("diag+", [pi / 4.0; 4]),
    ];
    let n = 4;
    let set_phi = |v: &mut VecEnv, phi: [f64; 4]| {
        for b in v.batches_mut() {
            for e in b.envs.iter_mut() {
                e.ctrl.cpg_mut().expect("policy oscillators").state.phi = phi;
            }
        }
    };
    for (name, phi) in patterns {
        for (mu, omega) in [(1.2, 2.25), (1.3, 2.25), (1.5, 2.25), (1.5, 3.0)] {
            let mut v = VecEnv::from_config(EnvConfig::default(), n, 1, 7)?;
            set_phi(&mut v, phi);
            let sp = CpgSetpoints {
                mu: [mu; 4],
                omega_hz: [omega; 4],
                psi_hz: [0.0; 4],
            };
            let u = CpgActionMap::PAPER.unmap(&sp);
            let actions: Vec<f32> = (0..n).flat_map(|_| u).collect();
            let (mut falls, mut wz, mut vx, mut vy, mut k) = (0, 0.0, 0.0, 0.0, 0usize);
            for step in 0..1500 {
                v.step(&actions);
                let fell = v.buf.terminated.iter().filter(|x| **x == 1).count();
                if fell > 0 {
                    // a reset puts φ back near 0: set the pattern again (ψ = 0 holds it)
                    falls += fell;
                    set_phi(&mut v, phi);
                }
                if step >= 500 {
                    for b in v.batches() {
                        for e in &b.envs {
                            wz += e.state.base_ang_vel[2];
                            vx += e.state.base_lin_vel[0];
                            vy += e.state.base_lin_vel[1];
                            k += 1;
                        }
                    }
                }
            }
            println!(
                "{name:9} mu {mu:.2} omega {omega:.2} Hz: vx {:+.3} vy {:+.3} m/s, wz {:+.3} rad/s, falls {falls}/{n}",
                vx / k as f64,
                vy / k as f64,
                wz / k as f64
            );
        }
    }
    Ok(())
}

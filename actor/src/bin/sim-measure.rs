//! `sim-measure`: cost and faithfulness of one simulation option, as JSON lines.
//!
//! Example: `cargo run -p actor --release --bin sim-measure -- --joints impulse --iters 4`.

use std::sync::Arc;

use actor::measure::{drop_impact, median_timing, stand, swing_energy, time_per_robot_step};
use actor::robot::{JointModel, RobotModel, RobotModelOptions};
use actor::sim::{GroundShape, SimConfig};
use clap::Parser;

#[derive(Parser, Debug)]
struct Args {
    /// impulse | multibody
    #[arg(long, default_value = "impulse")]
    joints: String,
    #[arg(long, default_value_t = 2)]
    iters: usize,
    #[arg(long, default_value_t = 1)]
    stab_iters: usize,
    #[arg(long, default_value_t = 0.001)]
    dt: f64,
    /// Robot counts per world to time (comma separated).
    #[arg(long, default_value = "1,16,64")]
    robots: String,
    /// Also time one world per robot for these counts.
    #[arg(long, default_value = "")]
    separate: String,
    #[arg(long, default_value_t = 2000)]
    steps: usize,
    #[arg(long, default_value_t = 3)]
    reps: usize,
    #[arg(long)]
    no_clustering: bool,
    #[arg(long)]
    no_recycling: bool,
    #[arg(long)]
    coulomb: bool,
    #[arg(long)]
    ccd: bool,
    #[arg(long)]
    no_gyro: bool,
    #[arg(long)]
    warmstart_joints: bool,
    /// Ground as a halfspace instead of the default cuboid.
    #[arg(long)]
    halfspace_ground: bool,
    /// Keep fixed links (feet, imu) as separate bodies.
    #[arg(long)]
    no_merge: bool,
    #[arg(long, default_value_t = 0.01)]
    armature: f64,
    /// Skip the faithfulness runs.
    #[arg(long)]
    cost_only: bool,
    #[arg(long)]
    label: Option<String>,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let joint_model = match a.joints.as_str() {
        "impulse" => JointModel::Impulse,
        "multibody" => JointModel::Multibody,
        o => anyhow::bail!("unknown joints {o}"),
    };
    let opts = RobotModelOptions {
        merge_fixed_links: !a.no_merge,
        armature: a.armature,
        ..Default::default()
    };
    let model = Arc::new(RobotModel::from_urdf_file_with(
        actor::robot::default_a1_urdf_path(),
        &opts,
    )?);
    let cfg = SimConfig {
        dt: a.dt,
        joint_model,
        solver_iterations: a.iters,
        stabilization_iterations: a.stab_iters,
        contact_clustering: !a.no_clustering,
        contact_recycling: !a.no_recycling,
        coulomb_friction: a.coulomb,
        ccd: a.ccd,
        gyroscopic: !a.no_gyro,
        warmstart_joints: a.warmstart_joints,
        ground: if a.halfspace_ground {
            GroundShape::HalfSpace
        } else {
            GroundShape::Cuboid { half_extent: 500.0 }
        },
        ..SimConfig::default()
    };
    let label = a.label.clone().unwrap_or_default();
    let steps = ((a.steps as f64) * 0.001 / a.dt).round() as usize;
    let mut cost = serde_json::Map::new();
    for n in a.robots.split(',').filter(|s| !s.is_empty()) {
        let n: usize = n.parse()?;
        let st = (steps / n.max(1)).max(200) * if n == 1 { 2 } else { 1 };
        let v = time_per_robot_step(model.clone(), cfg.clone(), n, false, st, a.reps);
        cost.insert(
            format!("us_{n}_in_one_world"),
            serde_json::to_value(median_timing(&v))?,
        );
    }
    for n in a.separate.split(',').filter(|s| !s.is_empty()) {
        let n: usize = n.parse()?;
        let st = (steps / n.max(1)).max(200);
        let v = time_per_robot_step(model.clone(), cfg.clone(), n, true, st, a.reps);
        cost.insert(
            format!("us_{n}_worlds"),
            serde_json::to_value(median_timing(&v))?,
        );
    }
    let mut out = serde_json::json!({
        "label": label, "joints": a.joints, "iters": a.iters, "stab_iters": a.stab_iters,
        "dt": a.dt, "clustering": !a.no_clustering, "recycling": !a.no_recycling,
        "coulomb": a.coulomb, "ccd": a.ccd, "gyro": !a.no_gyro, "merge": !a.no_merge,
        "halfspace_ground": a.halfspace_ground, "armature": a.armature,
        "warmstart_joints": a.warmstart_joints, "cost": cost,
    });
    if !a.cost_only {
        let s = stand(model.clone(), cfg.clone(), 5.0);
        let e = swing_energy(model.clone(), cfg.clone(), 3.0);
        out["stand"] = serde_json::to_value(&s)?;
        out["stand"]["height_error"] = (s.height - s.analytic_height).into();
        out["swing"] = serde_json::to_value(&e)?;
        out["drop"] = serde_json::to_value(drop_impact(model.clone(), cfg.clone()))?;
    }
    let line = serde_json::to_string(&out)?;
    use std::io::Write;
    writeln!(std::io::stdout(), "{line}")?;
    Ok(())
}

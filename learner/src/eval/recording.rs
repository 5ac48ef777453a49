//! Environment 0's recorded episode and its MCAP file (for Foxglove).

use super::EvalError;
use deploy::action::NUM_ACTIONS;
use deploy::{NUM_JOINTS, NUM_LEGS};
use mcap::records::MessageHeader;
use mcap::{WriteOptions, Writer};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// One recorded control step of environment 0.
#[derive(Debug, Clone, Serialize)]
pub struct Frame {
    /// Time (s).
    pub t: f64,
    /// Base position (m) and orientation (w, x, y, z).
    pub base_pos: [f64; 3],
    /// Orientation.
    pub base_quat: [f64; 4],
    /// Body-frame linear velocity.
    pub base_lin_vel: [f64; 3],
    /// Joint positions.
    pub q: [f64; NUM_JOINTS],
    /// Joint velocities.
    pub dq: [f64; NUM_JOINTS],
    /// Joint torques.
    pub tau: [f64; NUM_JOINTS],
    /// CPG r.
    pub r: [f64; NUM_LEGS],
    /// CPG θ.
    pub theta: [f64; NUM_LEGS],
    /// CPG φ.
    pub phi: [f64; NUM_LEGS],
    /// Foot contacts.
    pub contact: [bool; NUM_LEGS],
    /// Measured foot position in the hip frame (FK of the joint angles).
    pub foot_hip: [[f64; 3]; NUM_LEGS],
    /// Desired foot position in the hip frame (the CPG foot mapping).
    pub foot_des: [[f64; 3]; NUM_LEGS],
    /// h, g_c in use.
    pub h: f64,
    /// g_c in use.
    pub g_c: f64,
    /// Action (network mean).
    pub action: [f32; NUM_ACTIONS],
}

/// Environment-0 log.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Frames at the policy rate.
    pub frames: Vec<Frame>,
}

fn add_json_channel<W: std::io::Write + std::io::Seek>(
    w: &mut Writer<W>,
    topic: &str,
    schema_name: &str,
    schema: serde_json::Value,
) -> Result<u16, EvalError> {
    let sid = w.add_schema(schema_name, "jsonschema", schema.to_string().as_bytes())?;
    Ok(w.add_channel(sid, topic, "json", &BTreeMap::new())?)
}

/// Write environment 0's episode as MCAP: `/tf` (`foxglove.FrameTransforms`, world →
/// base), `/joint_states`, `/cpg`, `/foot` (measured and desired hip-frame feet).
pub fn write_mcap(rec: &Recording, path: &Path) -> Result<(), EvalError> {
    let mut w = Writer::with_options(
        BufWriter::new(File::create(path)?),
        WriteOptions::new().profile("cpgrl"),
    )?;
    let tf_schema = serde_json::json!({
        "title": "foxglove.FrameTransforms", "type": "object",
        "properties": {"transforms": {"type": "array", "items": {"type": "object",
            "properties": {
                "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
                "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
                "translation": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}},
                "rotation": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}}
            }}}}
    });
    let generic = |title: &str| serde_json::json!({"title": title, "type": "object"});
    let tf = add_json_channel(&mut w, "/tf", "foxglove.FrameTransforms", tf_schema)?;
    let js = add_json_channel(
        &mut w,
        "/joint_states",
        "cpgrl.JointStates",
        generic("cpgrl.JointStates"),
    )?;
    let cpg = add_json_channel(&mut w, "/cpg", "cpgrl.CpgState", generic("cpgrl.CpgState"))?;
    let foot = add_json_channel(
        &mut w,
        "/foot",
        "cpgrl.FootTargets",
        generic("cpgrl.FootTargets"),
    )?;
    for (seq, f) in rec.frames.iter().enumerate() {
        let ns = (f.t * 1e9) as u64;
        let stamp = serde_json::json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000});
        let msgs = [
            (
                tf,
                serde_json::json!({"transforms": [{
                    "timestamp": stamp, "parent_frame_id": "world", "child_frame_id": "base",
                    "translation": {"x": f.base_pos[0], "y": f.base_pos[1], "z": f.base_pos[2]},
                    "rotation": {"x": f.base_quat[1], "y": f.base_quat[2], "z": f.base_quat[3], "w": f.base_quat[0]}
                }]}),
            ),
            (
                js,
                serde_json::json!({"name": deploy::model::JOINT_NAMES, "position": f.q,
                    "velocity": f.dq, "effort": f.tau}),
            ),
            (
                cpg,
                serde_json::json!({"r": f.r, "theta": f.theta, "phi": f.phi, "h": f.h,
                    "g_c": f.g_c, "contact": f.contact, "action": f.action,
                    "base_lin_vel": f.base_lin_vel}),
            ),
            (
                foot,
                serde_json::json!({"measured": f.foot_hip, "desired": f.foot_des}),
            ),
        ];
        for (ch, m) in msgs {
            w.write_to_known_channel(
                &MessageHeader {
                    channel_id: ch,
                    sequence: seq as u32,
                    log_time: ns,
                    publish_time: ns,
                },
                m.to_string().as_bytes(),
            )?;
        }
    }
    w.finish()?;
    Ok(())
}

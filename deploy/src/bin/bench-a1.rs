//! Micro-benchmark of the A1 wire codec: prints one JSON line with the median
//! nanoseconds per call of LowCmd encoding, LowState decoding and the packet CRC
//! (bitwise reference vs. table-driven), over several repetitions.
//!
//! Run: `cargo run --release -p deploy --bin bench-a1`.

use deploy::a1::crc::{crc32_words, crc32_words_bitwise};
use deploy::a1::wire::{
    decode_low_state, encode_low_cmd, encode_low_state, LowCmd, LowState, LOW_CMD_LEN,
    LOW_STATE_LEN,
};
use std::hint::black_box;
use std::time::Instant;

const REPS: usize = 15;

/// Median ns per call of `f` over [`REPS`] repetitions of `iters` calls each.
fn median_ns(iters: u32, mut f: impl FnMut()) -> f64 {
    for _ in 0..iters / 10 {
        f();
    }
    let mut samples: Vec<f64> = (0..REPS)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..iters {
                f();
            }
            t.elapsed().as_nanos() as f64 / iters as f64
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    samples[REPS / 2]
}

fn main() {
    let mut cmd = LowCmd::init_cmd_data();
    for (j, m) in cmd.motor_cmd.iter_mut().take(12).enumerate() {
        m.q = 0.1 * j as f32;
        m.dq = 0.0;
        m.kp = 100.0;
        m.kd = 2.0;
        m.tau = -0.65;
    }
    let mut state = LowState {
        level_flag: 0xFF,
        tick: 123_456,
        ..LowState::default()
    };
    for (j, m) in state.motor_state.iter_mut().take(12).enumerate() {
        m.q = 0.1 * j as f32;
        m.tau_est = 1.5;
    }
    let mut state_pkt = [0u8; LOW_STATE_LEN];
    encode_low_state(&state, &mut state_pkt);
    let mut cmd_pkt = [0u8; LOW_CMD_LEN];

    let encode = median_ns(100_000, || {
        encode_low_cmd(black_box(&cmd), black_box(&mut cmd_pkt));
    });
    let decode = median_ns(100_000, || {
        let _ = black_box(decode_low_state(black_box(&state_pkt[..])));
    });
    let covered = &state_pkt[..764];
    let crc_bitwise = median_ns(5_000, || {
        black_box(crc32_words_bitwise(black_box(covered)));
    });
    let crc_table = median_ns(100_000, || {
        black_box(crc32_words(black_box(covered)));
    });

    let line = serde_json::json!({
        "bench": "a1_wire",
        "reps": REPS,
        "crc_bytes": covered.len(),
        "encode_low_cmd_ns": round1(encode),
        "decode_low_state_ns": round1(decode),
        "crc_bitwise_ns": round1(crc_bitwise),
        "crc_table_ns": round1(crc_table),
        "ratio_table_vs_bitwise": (crc_table / crc_bitwise * 1000.0).round() / 1000.0,
    });
    println!("{line}");
}

fn round1(x: f64) -> f64 {
    (x * 10.0).round() / 10.0
}

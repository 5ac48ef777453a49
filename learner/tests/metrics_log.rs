//! The metrics MCAP of a live or killed run: every pushed row is readable before the file
//! is finished (a killed process never writes the MCAP summary).

use learner::metrics::{IterationMetrics, MetricsLog};

#[test]
fn a_killed_runs_mcap_reads_up_to_its_last_row() {
    let dir = std::env::temp_dir().join(format!("cpgrl-metrics-kill-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut log = MetricsLog::create(&dir).unwrap();
    for it in 1..=3u64 {
        log.push(IterationMetrics {
            iteration: it,
            env_steps: 100 * it,
            wall_s: it as f64,
            mean_return: 0.5 * it as f64,
            ..IterationMetrics::default()
        })
        .unwrap();
    }
    // As after a kill: no Drop, no finish, no summary.
    std::mem::forget(log);
    let bytes = std::fs::read(dir.join("metrics.mcap")).unwrap();
    let rows: Vec<serde_json::Value> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map_while(|m| m.ok())
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    let its: Vec<u64> = rows
        .iter()
        .map(|r| r["iteration"].as_u64().unwrap())
        .collect();
    assert_eq!(its, vec![1, 2, 3]);
    assert_eq!(rows[2]["mean_return"], 1.5);
}

//! The seed sweep's readers on recorded output: `eval`'s stdout (table and JSON line) for
//! the shipped forward policy and `learner local`'s last lines; the pass rule, the table
//! and the plot.

use learner::sweep::{self, EvalSummary, SeedResult, TrainSummary};

const EVAL_OUT: &str = include_str!("data/eval_forward_full.txt");
const TRAIN_OUT: &str = include_str!("data/local_interrupted.txt");

#[test]
fn reads_recorded_eval_and_learner_output() {
    let e = sweep::parse_eval(EVAL_OUT).unwrap();
    assert_eq!(e.vx_star, 0.5);
    assert_eq!(e.seeds, 10);
    assert_eq!(e.falls, 0);
    assert!((e.vx - 0.492).abs() < 0.01, "{e:?}");
    let t = sweep::parse_train(TRAIN_OUT).unwrap();
    assert!(!t.complete);
    assert!(t.iterations > 0 && t.wall_s > 0.0, "{t:?}");
    assert_eq!((t.chunks_received, t.chunks_dropped_stale), (31, 6));
    assert!((t.stale_fraction() - 6.0 / 31.0).abs() < 1e-12);
    assert_eq!(t.exported_version, None, "recorded before the key existed");
    // Not result lines: a refusal, not a panic.
    assert!(sweep::parse_eval("no json here\n{\"vx\": 1}\n").is_err());
    assert!(sweep::parse_train(EVAL_OUT).is_err());
}

#[test]
fn table_counts_the_seeds_that_walk_and_the_plot_is_written() {
    let r = |seed, vx, falls| SeedResult {
        seed,
        train: TrainSummary {
            iterations: 300,
            wall_s: 1200.0,
            complete: true,
            chunks_received: 800,
            chunks_dropped_stale: 200,
            exported_version: (seed == 1).then_some(275),
        },
        eval: EvalSummary {
            vx_star: 0.5,
            vx,
            vx_std: 0.01,
            falls,
            seeds: 10,
        },
    };
    let rs = vec![
        r(1, 0.49, 0),
        r(2, 0.46, 0),
        r(3, 0.50, 1),
        r(4, f64::NAN, 10),
    ];
    assert_eq!(
        rs.iter().map(SeedResult::walks).collect::<Vec<_>>(),
        [true, false, false, false]
    );
    let t = sweep::table(&rs);
    assert!(
        t.contains("| 1 | 300 | 275 | 20.0 | 200 of 800 (25 %) | 0.490 | 0.010 | 0/10 | yes |"),
        "{t}"
    );
    assert!(t.contains("| 2 | 300 | – | 20.0 |"), "{t}");
    assert!(t.contains("1 of 4 seeds walk"), "{t}");
    let png = std::env::temp_dir().join(format!("cpgrl-sweep-{}.png", std::process::id()));
    sweep::plot(&rs, 0.5, &png).unwrap();
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    std::fs::remove_file(&png).unwrap();
}

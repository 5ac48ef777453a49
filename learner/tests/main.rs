//! The integration tests of `learner`, one module per behaviour, linked into one test
//! binary (one link instead of one per file).

mod adaptive_lr;
mod asymmetric;
mod blend;
mod checkpoint_resume;
mod cli;
mod common;
mod config_table;
mod curriculum;
mod eval;
mod fused_mlp;
mod gae;
mod grad_cosine;
mod metrics_log;
mod model_init;
mod onnx_export;
mod ops_simd;
mod optim;
mod policy_export;
mod ppo_grad;
mod proximal;
mod replay;
mod runner_smoke;
mod selection;
mod shipped_policies;
mod sweep;
mod toy;
mod toy_learns;
mod train_configs;
mod warm_start;

//! cpgrl's learner: PPO in candle, following rsl_rl's layout.
//!
//! - [`model`]: actor and critic MLPs, Gaussian policy with a learned std, export to a
//!   `deploy::policy::PolicyFile` (rsl_rl `modules/actor_critic.py`);
//! - [`storage`]: T × N rollout buffers, GAE with time-out bootstrapping, minibatches
//!   (rsl_rl `storage/rollout_storage.py`);
//! - [`ppo`]: the update — clipped surrogate and value loss, entropy, KL-adaptive
//!   learning rate, gradient clipping (rsl_rl `algorithms/ppo.py`);
//! - [`optim`]: Adam with savable state and the global grad-norm clip;
//! - [`normalizer`]: running observation normalization;
//! - [`blend`]: weight interpolation of two policy files (`learner blend`);
//! - [`onnx`]: ONNX export of a policy file (`learner export --onnx`);
//! - [`train`]: the training loop over a rollout source, the run config, what a run
//!   writes;
//! - [`runner`]: the in-process run (`learner train`): environments in this process;
//! - [`checkpoint`]: atomic, bit-exact save and resume of the whole learner;
//! - [`ops`]: fused candle kernels for the hot path (ELU and its backward);
//! - [`fused_mlp`]: an MLP's forward and backward pass over a minibatch in reused
//!   buffers, outside candle's graph (the update's hot path on CPU);
//! - [`alloc`]: keep freed memory mapped (glibc `mallopt`) so updates do not page-fault;
//! - [`flops`]: the update's FLOPs in closed form and the box's f32 FMA throughput probe;
//! - [`cluster`]: the distributed learner (`learner serve`): actors over zenoh, credits,
//!   staleness, liveliness, signed policy broadcast;
//! - [`cluster_config`]: `configs/cluster/cluster.toml`, the multi-machine launch file;
//! - [`eval`]: policy evaluation in the rapier A1 (velocities, gait, CoT, MCAP, plots);
//! - [`local`]: the single-node test mode (`learner local`): in-process router + actor
//!   processes;
//! - [`selection`]: deterministic evaluation during training, `policy_best.safetensors`;
//! - [`warm_start`]: a fresh learner seeded with a policy file's actor (`init_policy`);

pub mod alloc;
pub mod blend;
pub mod checkpoint;
pub mod cluster;
pub mod cluster_config;
pub mod eval;
pub mod flops;
pub mod fused_mlp;
pub mod local;
pub mod metrics;
pub mod model;
pub mod normalizer;
pub mod onnx;
pub mod ops;
pub mod optim;
pub mod ppo;
pub mod runner;
pub mod selection;
pub mod storage;
pub mod sweep;
pub mod train;
pub mod warm_start;

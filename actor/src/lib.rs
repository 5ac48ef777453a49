//! cpgrl actor: the rapier simulation of the A1 ([`robot`]: URDF → rapier, [`sim`]: one
//! world with many robots), and later the environment, vectorized envs and rollout worker.

pub mod measure;
pub mod robot;
pub mod sim;

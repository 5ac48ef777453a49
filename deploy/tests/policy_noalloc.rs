//! `Mlp::act` and `Mlp::act_batch` do not allocate (counting global allocator; this
//! binary holds this single test so no other thread allocates meanwhile).

use deploy::policy::Mlp;
use std::sync::atomic::Ordering;

#[path = "support/counting.rs"]
mod counting;

use counting::{Counting, ALLOCS, COUNT};

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn act_does_not_allocate() {
    COUNT.store(true, Ordering::SeqCst);
    let p = counting::constant_policy(0.01);
    let d = p.obs_mean.len();
    let mut mlp = Mlp::new(&p).unwrap();
    let obs = vec![0.5f32; 4 * d];
    let mut out = [0.0f32; 12];
    let mut batch = vec![0.0f32; 4 * 12];
    mlp.act(&obs[..d], &mut out);
    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..100 {
        mlp.act(&obs[..d], &mut out);
        mlp.act_batch(&obs, 4, &mut batch);
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    assert_eq!(after, before, "Mlp::act allocated {} times", after - before);
    assert!(out.iter().all(|v| v.is_finite()));
    assert_eq!(&batch[..12], &out[..]);
}

//! `Mlp::act` and `Mlp::act_batch` do not allocate (counting global allocator; this
//! binary holds this single test so no other thread allocates meanwhile).

use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, Mlp, PolicyFile, PolicyMeta};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn act_does_not_allocate() {
    let layout = ObsSpace::Full.layout();
    let d = layout.dim();
    let meta = PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
    let sizes = [d, 512, 256, 128, 12];
    let layers = sizes
        .windows(2)
        .map(|w| (vec![0.01f32; w[0] * w[1]], vec![-0.1f32; w[1]]))
        .collect();
    let p = PolicyFile {
        meta,
        layers,
        obs_mean: vec![0.0; d],
        obs_std: vec![1.0; d],
    };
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

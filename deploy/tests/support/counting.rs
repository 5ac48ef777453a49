//! A counting global allocator for the no-allocation tests: every `alloc` and `realloc`
//! made while [`COUNT`] is set adds one to [`ALLOCS`]. Each no-alloc test binary installs
//! it as its `#[global_allocator]`; plus the large constant policy those tests run.

use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, PolicyFile, PolicyMeta};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

pub struct Counting;
/// Allocations counted so far.
pub static ALLOCS: AtomicUsize = AtomicUsize::new(0);
/// Count only while set.
pub static COUNT: AtomicBool = AtomicBool::new(false);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNT.load(Ordering::SeqCst) {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNT.load(Ordering::SeqCst) {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// A CPG policy on the full observation space, hidden `[512, 256, 128]`: every weight
/// `weight`, every bias -0.1, zero mean and unit std.
pub fn constant_policy(weight: f32) -> PolicyFile {
    let layout = ObsSpace::Full.layout();
    let d = layout.dim();
    let layers = [d, 512, 256, 128, 12]
        .windows(2)
        .map(|w| (vec![weight; w[0] * w[1]], vec![-0.1f32; w[1]]))
        .collect();
    PolicyFile {
        meta: PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec()),
        layers,
        obs_mean: vec![0.0; d],
        obs_std: vec![1.0; d],
    }
}

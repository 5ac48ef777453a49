//! Keep freed memory in the process instead of returning it to the kernel.
//!
//! A PPO update allocates and frees tens of MB-sized tensors per minibatch (candle
//! allocates every op's output, and its backward pass a zeroed gradient per graph node).
//! glibc's malloc hands blocks above its mmap threshold straight to `mmap`/`munmap` and
//! trims the heap top back to the kernel whenever more than 128 KiB is free at the top, so
//! every minibatch page-faulted its buffers in again: `perf` put 12 % of an update in
//! the kernel's page-fault path (`exc_page_fault`, `clear_page_erms`). Raising both
//! thresholds (`mallopt`, the C library's own knob; no allocator crate) keeps the
//! buffers mapped; `bench-ppo` measures the update with and without it in one process.

/// `mallopt` parameters (glibc's `malloc.h`).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const M_TRIM_THRESHOLD: i32 = -1;
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const M_MMAP_THRESHOLD: i32 = -3;
/// glibc's largest mmap threshold on 64-bit targets (`DEFAULT_MMAP_THRESHOLD_MAX`).
pub const MMAP_THRESHOLD: usize = 32 << 20;
/// Free memory kept at the heap top before trimming (1 GiB).
pub const TRIM_THRESHOLD: usize = 1 << 30;

/// Raise glibc's mmap and trim thresholds (see the module doc). Returns whether both
/// were accepted; on other C libraries it does nothing and returns false. Call it once,
/// at the start of a binary, before threads allocate.
pub fn keep_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        extern "C" {
            fn mallopt(param: i32, value: i32) -> i32;
        }
        // SAFETY: `mallopt` only sets malloc's tuning parameters; both values are within
        // the ranges glibc documents (it returns 0 and changes nothing otherwise).
        let (a, b) = unsafe {
            (
                mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD as i32),
                mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD as i32),
            )
        };
        tracing::debug!(mmap = a, trim = b, "mallopt");
        a == 1 && b == 1
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

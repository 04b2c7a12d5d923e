//! The process's memory allocator, set for the learning core's pattern: every training step
//! allocates and frees the same few hundred megabytes of temporaries.
//!
//! Why: glibc's allocator serves every block above its mmap threshold (128 KiB at start,
//! rising with use) with a fresh `mmap` and returns it with `munmap` when freed, and gives
//! back the top of its heaps once more than 128 KiB is free there. A step's activations,
//! gradients and gathers are such blocks, so each step took its memory from the kernel again,
//! page by page, zeroed: page faults, zeroing and unmapping were a tenth of a CLEAR or SANER
//! update's samples, and keeping the memory made a learner's update 1.3 to 1.4 times faster
//! alone on the cores (BENCHMARKS.md, "The continual learners"; a learner's whole run 1.3
//! times, but the main job, two learners side by side, kept its wall time). The cost is that
//! the process keeps its peak memory (a few hundred MiB at the paper's sizes) until it exits.

/// Keep freed memory in the process for the next step: blocks up to 32 MiB (glibc's largest
/// mmap threshold on 64-bit) come from the heaps, and the heaps are never trimmed. Call it
/// first in `main`, before any thread starts. Does nothing where the allocator is not glibc's.
#[allow(unsafe_code)]
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        const MMAP_THRESHOLD: libc::c_int = 32 * 1024 * 1024;
        // SAFETY: mallopt only sets the allocator's parameters; it is called before other
        // threads allocate, and a refused value (0 returned) leaves the default in place.
        let set = unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, libc::c_int::MAX) == 1
        };
        if !set {
            tracing::debug!("the allocator kept a default mmap or trim threshold");
        }
    }
}

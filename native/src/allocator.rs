//! The process's memory allocator, set for the learning core's pattern: every training step
//! allocates and frees the same few hundred megabytes of temporaries.
//!
//! Why: glibc's allocator serves every block above its mmap threshold (128 KiB at start,
//! rising with use) with a fresh `mmap` and returns it with `munmap` when freed, and gives
//! back the top of its heaps once more than 128 KiB is free there. A step's activations,
//! gradients and gathers are such blocks, so each step took its memory from the kernel again,
//! page by page, zeroed: page faults, zeroing and unmapping were a tenth of a CLEAR or SANER
//! update's samples, and keeping the memory made a learner's update 1.3 to 1.4 times faster
//! alone on the cores (BENCHMARKS.md, "The continual learners"). The worker threads' heaps
//! need the top pad below as well, or the main job, two learners side by side, keeps paying
//! the faults. The cost is that the process keeps its peak memory (a few hundred MiB at the
//! paper's sizes) until it exits.

/// Keep freed memory in the process for the next step: blocks up to 32 MiB (glibc's largest
/// mmap threshold on 64-bit) come from the heaps, the main heap is never trimmed, and a
/// thread's heap is never handed back whole. The last needs the top pad: glibc (2.36 here)
/// deletes a thread arena's heap as soon as it is all free and more than the top pad, whatever
/// the trim threshold, so a worker thread's large temporaries each got a fresh 64 MiB heap,
/// mapped and unmapped again within the step. Its pages faulted in on first touch, and in a
/// process whose other threads run on the other cores every such fault also flushed their
/// TLBs: the main job, two learners side by side, took 0.8 to 1.9 million page faults at 80
/// timesteps a task and 0.13 million with a 64 MiB pad (BENCHMARKS.md, "Side by side"). The
/// pad also makes the main heap grow by 64 MiB at a time, which reserves address space, not
/// memory. Call it first in `main`, before any thread starts. Does nothing where the
/// allocator is not glibc's.
#[allow(unsafe_code)]
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        const MMAP_THRESHOLD: libc::c_int = 32 * 1024 * 1024;
        const TOP_PAD: libc::c_int = 64 * 1024 * 1024;
        // SAFETY: mallopt only sets the allocator's parameters; it is called before other
        // threads allocate, and a refused value (0 returned) leaves the default in place.
        let set = unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, libc::c_int::MAX) == 1
                && libc::mallopt(libc::M_TOP_PAD, TOP_PAD) == 1
        };
        if !set {
            tracing::debug!("the allocator kept a default mmap threshold, trim threshold or top pad");
        }
    }
}

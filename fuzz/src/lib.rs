//! What the fuzz targets share: an allocator that refuses absurd allocations.
//!
//! Without a sanitizer libFuzzer cannot see single allocations (`-malloc_limit_mb` needs the
//! sanitizer's allocator hooks), and a huge zeroed `Vec` costs no memory until it is touched,
//! so `-rss_limit_mb` would not notice it either. Each target installs [`LimitedAlloc`]: an
//! allocation over [`MAX_ALLOCATION`] prints its size and aborts, which libFuzzer reports as a
//! crash with the input saved.

use std::alloc::{GlobalAlloc, Layout, System};
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

/// The largest single allocation a reader may make: far above anything a valid input of the
/// fuzzed sizes needs (the largest limits the readers set themselves are 256 MiB for an MCAP
/// record and about 1032 times the input for HDF5 data), below the 2 GiB RSS limit.
pub const MAX_ALLOCATION: usize = 1 << 30;

/// [`System`], refusing allocations over [`MAX_ALLOCATION`].
#[derive(Debug)]
pub struct LimitedAlloc;

#[cold]
fn too_large(size: usize) -> ! {
    // No allocation here: the number is written into a stack buffer.
    let mut digits = [0u8; 20];
    let mut at = digits.len();
    let mut n = size;
    loop {
        at -= 1;
        digits[at] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    let mut err = std::io::stderr().lock();
    let _ = err.write_all(b"\n==saner-fuzz== absurd allocation of ");
    let _ = err.write_all(&digits[at..]);
    let _ = err.write_all(b" bytes (limit 1073741824)\n");
    let _ = err.flush();
    // Where it was asked for. Capturing allocates, but only small amounts: nothing that comes
    // back here.
    static REPORTING: AtomicBool = AtomicBool::new(false);
    if !REPORTING.swap(true, Ordering::SeqCst) {
        let trace = std::backtrace::Backtrace::force_capture();
        let _ = writeln!(err, "{trace}");
    }
    std::process::abort();
}

// SAFETY: every call is forwarded to `System` unchanged, or the process aborts.
unsafe impl GlobalAlloc for LimitedAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > MAX_ALLOCATION {
            too_large(layout.size());
        }
        // SAFETY: the caller's contract is `System`'s.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() > MAX_ALLOCATION {
            too_large(layout.size());
        }
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > MAX_ALLOCATION {
            too_large(new_size);
        }
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Install [`LimitedAlloc`] as the target's global allocator.
#[macro_export]
macro_rules! limit_allocations {
    () => {
        #[global_allocator]
        static ALLOCATOR: $crate::LimitedAlloc = $crate::LimitedAlloc;
    };
}

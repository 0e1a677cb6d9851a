//! The allocator the kernels are measured and shipped with. Training allocates and frees tensors
//! of megabytes every step; glibc's malloc hands each back to the kernel (mmap/munmap), and the
//! page faults and TLB shootdowns cost a third of a step. mimalloc told never to purge keeps
//! freed memory for the next step (peak RSS is unchanged). Transparent huge pages are turned off
//! for the process (Linux `PR_SET_THP_DISABLE`; mimalloc reads its own THP option before `main`,
//! too early to set): with them, mimalloc asks for them and the kernel compacts memory on a
//! huge-page fault, and a `paper`-preset step spent over a quarter of its time in page faults;
//! without them, 21.4 s → 15.8 s and inference 4.6 s → 1.6 s. A binary (and every benchmark, so
//! that it measures what users run) opts in with
//!
//! ```ignore
//! lodestar_kernels::shipped_allocator!();
//! // first thing in main:
//! lodestar_kernels::allocator::keep_freed_memory();
//! ```
#![allow(unsafe_code)]

pub use mimalloc::MiMalloc;

/// Declares the allocator the `lodestar` binary ships with as the program's global allocator.
#[macro_export]
macro_rules! shipped_allocator {
    () => {
        #[global_allocator]
        static ALLOCATOR: $crate::allocator::MiMalloc = $crate::allocator::MiMalloc;
    };
}

/// mimalloc v2's `mi_option_purge_delay` (its position in `mi_option_e`; libmimalloc-sys
/// builds v2 and does not name it).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Tells mimalloc to keep freed memory for reuse instead of returning it to the kernel, and
/// the kernel to back this process with ordinary pages.
pub fn keep_freed_memory() {
    // SAFETY: `mi_option_set` stores one integer option; it has no other precondition.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
    // Best effort: an old kernel without the flag just keeps huge pages.
    #[cfg(target_os = "linux")]
    let _ = nix::sys::prctl::set_thp_disable(true);
}

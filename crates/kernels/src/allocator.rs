//! The allocator the kernels are measured and shipped with. Training allocates and frees tensors
//! of megabytes every step; glibc's malloc hands each back to the kernel (mmap/munmap), and the
//! page faults and TLB shootdowns cost a third of a step. mimalloc told never to purge keeps
//! freed memory for the next step (peak RSS is unchanged). A binary opts in with
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOCATOR: lodestar_kernels::allocator::MiMalloc = lodestar_kernels::allocator::MiMalloc;
//! // first thing in main:
//! lodestar_kernels::allocator::keep_freed_memory();
//! ```
#![allow(unsafe_code)]

pub use mimalloc::MiMalloc;

/// mimalloc's `mi_option_purge_delay` (15 in mimalloc v2 and v3).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Tells mimalloc to keep freed memory for reuse instead of returning it to the kernel.
pub fn keep_freed_memory() {
    // SAFETY: `mi_option_set` stores one integer option; it has no other precondition.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}

//! The `lodestar` command: a thin layer over the library crates. `main` calls [`run`], and every
//! error is turned into a message and an exit code in one place.

mod commands;
mod exit;
mod logging;

use clap::Parser;

// Training allocates and frees tensors of megabytes every step. glibc's malloc hands each back
// to the kernel (mmap/munmap), and the page faults and TLB shootdowns cost a third of a step;
// mimalloc told never to purge keeps freed memory for the next step (peak RSS is unchanged).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// mimalloc's `mi_option_purge_delay` (15 in mimalloc v2 and v3).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

#[allow(unsafe_code)]
fn keep_freed_memory() {
    // SAFETY: `mi_option_set` stores one integer option; it is called first thing in `main`.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}
use std::process::ExitCode;

fn main() -> ExitCode {
    keep_freed_memory();
    let cli = commands::Cli::parse();
    logging::init(cli.global.log_format);
    match commands::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            let code = exit::code_of(&err);
            eprintln!("error: {err:#}");
            ExitCode::from(code)
        }
    }
}

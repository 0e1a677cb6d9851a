//! The `lodestar` command: a thin layer over the library crates. `main` calls [`run`], and every
//! error is turned into a message and an exit code in one place.

mod commands;
mod exit;
mod logging;

use clap::Parser;

// See `lodestar_kernels::allocator`: freed tensor memory is kept for the next step.
#[global_allocator]
static ALLOCATOR: lodestar_kernels::allocator::MiMalloc = lodestar_kernels::allocator::MiMalloc;

use std::process::ExitCode;

fn main() -> ExitCode {
    lodestar_kernels::allocator::keep_freed_memory();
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

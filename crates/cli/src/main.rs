//! The `lodestar` command: a thin layer over the library crates. `main` calls [`run`], and every
//! error is turned into a message and an exit code in one place.

mod commands;
mod exit;
mod logging;

use clap::Parser;

// See `lodestar_kernels::allocator`: freed tensor memory is kept for the next step.
lodestar_kernels::shipped_allocator!();

use std::process::ExitCode;

fn main() -> ExitCode {
    lodestar_kernels::allocator::keep_freed_memory();
    let cli = commands::Cli::parse();
    let json = logging::init(cli.global.log_format);
    match commands::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            let code = exit::code_of(&err);
            let message = exit::message_of(&err);
            if json {
                // One JSON line like the logs before it, so a log shipper keeps the reason.
                tracing::error!(exit_code = code, error = %message, "failed");
            } else {
                eprintln!("error: {message}");
            }
            ExitCode::from(code)
        }
    }
}

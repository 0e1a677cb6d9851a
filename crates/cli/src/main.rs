//! The `lodestar` command: a thin layer over the library crates. `main` calls [`run`], and every
//! error is turned into a message and an exit code in one place.

mod commands;
mod exit;
mod logging;

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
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

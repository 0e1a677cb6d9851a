//! The one classification every library error reports ([`Classify`]), so that whoever runs a
//! job (the binary's exit code, an engine's retry) decides from one value, whatever the error's
//! type. A new error type that does not report it does not compile into the binary's list
//! (`crates/cli/src/exit.rs`), and `tests/architecture.rs` finds one that is left out.

/// What a failure means to whoever would run the job again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// The job failed (I/O, an unreachable goal, …): running it again may help.
    Failed,
    /// A config, map, argument or checkpoint that can never work: do not retry.
    BadInput,
    /// The data fails verification: reading it again will not help.
    BadData,
    /// Another process holds the work, or the job stopped on request with its state saved:
    /// run it again later.
    Temporary,
}

/// An error that says which [`ErrorKind`] it is.
pub trait Classify {
    fn kind(&self) -> ErrorKind;
}

//! Exit codes, decided in one place.
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success |
//! | 1 | the job failed (I/O, a bad shard, an unreachable goal, …); retrying may help |
//! | 2 | command-line usage error (clap) |
//! | 3 | bad input: a config, map or argument that will never work; do not retry |
//! | 4 | verification found bad data (`shards verify`) |
//! | 75 | temporary: another process holds the work (`retrain` while a cycle runs; EX_TEMPFAIL) |

/// An error whose input is wrong for good: engines should not retry it.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// Verification found problems; the report was already printed.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct VerifyFailed(pub String);

/// Someone else is doing the work right now; running again later is the answer.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct TempFail(pub String);

pub const BAD_INPUT: u8 = 3;
pub const VERIFY_FAILED: u8 = 4;
/// sysexits.h's EX_TEMPFAIL, which cron wrappers and schedulers read as "try again later".
pub const TEMP_FAIL: u8 = 75;

pub fn code_of(err: &anyhow::Error) -> u8 {
    if err.chain().any(|e| e.is::<BadInput>()) {
        BAD_INPUT
    } else if err.chain().any(|e| e.is::<VerifyFailed>()) {
        VERIFY_FAILED
    } else if err.chain().any(|e| e.is::<TempFail>()) {
        TEMP_FAIL
    } else {
        1
    }
}

/// Shorthand for a [`BadInput`] error.
pub fn bad_input(msg: impl Into<String>) -> anyhow::Error {
    BadInput(msg.into()).into()
}

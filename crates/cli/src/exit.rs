//! Exit codes, decided in one place.
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success |
//! | 1 | the job failed (I/O, a bad shard, an unreachable goal, …); retrying may help |
//! | 2 | command-line usage error (clap) |
//! | 3 | bad input: a config, map or argument that will never work; do not retry |
//! | 4 | verification found bad data (`shards verify`) |
//! | 75 | temporary: another process holds the work (`retrain` while a cycle runs), or `train` stopped on SIGUSR1/SIGTERM with a checkpoint (EX_TEMPFAIL: run again, with `--resume`) |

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

/// The code the first error of the chain that knows asks for: the command's own markers, then
/// the library errors through their `is_bad_data`/`is_bad_input` (and retrain's `is_temporary`).
pub fn code_of(err: &anyhow::Error) -> u8 {
    err.chain().find_map(code_of_one).unwrap_or(1)
}

fn code_of_one(e: &(dyn std::error::Error + 'static)) -> Option<u8> {
    let code = |bad_data: bool, bad_input: bool| {
        if bad_data {
            VERIFY_FAILED
        } else if bad_input {
            BAD_INPUT
        } else {
            1
        }
    };
    if e.is::<BadInput>() {
        Some(BAD_INPUT)
    } else if e.is::<VerifyFailed>() {
        Some(VERIFY_FAILED)
    } else if e.is::<TempFail>() {
        Some(TEMP_FAIL)
    } else if let Some(e) = e.downcast_ref::<lodestar_pipeline::PipelineError>() {
        Some(if e.is_temporary() { TEMP_FAIL } else { code(e.is_bad_data(), e.is_bad_input()) })
    } else if let Some(e) = e.downcast_ref::<lodestar_trainer::TrainError>() {
        Some(if e.is_temporary() { TEMP_FAIL } else { code(e.is_bad_data(), e.is_bad_input()) })
    } else if let Some(e) = e.downcast_ref::<lodestar_trainer::RemoteError>() {
        Some(code(false, e.is_bad_input()))
    } else if let Some(e) = e.downcast_ref::<lodestar_trainer::LoaderError>() {
        Some(code(e.is_bad_data(), e.is_bad_input()))
    } else if let Some(e) = e.downcast_ref::<lodestar_shards::DatasetError>() {
        Some(code(e.is_bad_data(), e.is_bad_input()))
    } else if e.is::<lodestar_gan::CheckpointError>() {
        // A checkpoint that does not load will not load on a retry either.
        Some(BAD_INPUT)
    } else if let Some(e) = e.downcast_ref::<lodestar_evaluator::EvalError>() {
        Some(code(e.is_bad_data(), e.is_bad_input()))
    } else if let Some(e) = e.downcast_ref::<lodestar_generate::GenerateError>() {
        Some(code(false, e.is_bad_input()))
    } else {
        e.downcast_ref::<lodestar_generate::PoolError>().map(|e| code(false, e.is_bad_input()))
    }
}

/// The error's message with its causes, each cause left out when the message before already
/// says it (most library messages end with their source's text).
pub fn message_of(err: &anyhow::Error) -> String {
    let mut out = String::new();
    for e in err.chain() {
        let text = e.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
    }
    out
}

/// Shorthand for a [`BadInput`] error.
pub fn bad_input(msg: impl Into<String>) -> anyhow::Error {
    BadInput(msg.into()).into()
}

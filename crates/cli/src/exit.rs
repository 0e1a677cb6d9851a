//! Exit codes, decided in one place from the one error kind every library error reports
//! (`lodestar_world::{ErrorKind, Classify}`).
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success |
//! | 1 | the job failed (I/O, an unreachable goal, …); retrying may help |
//! | 2 | command-line usage error (clap) |
//! | 3 | bad input: a config, map or argument that will never work; do not retry |
//! | 4 | the data fails verification (`shards verify`, a corrupt shard or manifest) |
//! | 75 | temporary: another process holds the work (`retrain` while a cycle runs), or `train` stopped on SIGUSR1/SIGTERM with a checkpoint (EX_TEMPFAIL: run again, with `--resume`) |

use lodestar_world::{Classify, ErrorKind};

/// The command's own error of a kind (a bad argument, a failed verification whose report was
/// already printed), beside the library errors that report theirs.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct Marked {
    pub kind: ErrorKind,
    pub message: String,
}

impl Classify for Marked {
    fn kind(&self) -> ErrorKind {
        self.kind
    }
}

pub const BAD_INPUT: u8 = 3;
pub const VERIFY_FAILED: u8 = 4;
/// sysexits.h's EX_TEMPFAIL, which cron wrappers and schedulers read as "try again later".
pub const TEMP_FAIL: u8 = 75;

/// The exit code of an error kind.
pub fn code_of_kind(kind: ErrorKind) -> u8 {
    match kind {
        ErrorKind::Failed => 1,
        ErrorKind::BadInput => BAD_INPUT,
        ErrorKind::BadData => VERIFY_FAILED,
        ErrorKind::Temporary => TEMP_FAIL,
    }
}

/// The code of the first error of the chain that reports its kind (the outermost library error
/// decides, as it knows what its sources meant to it); 1 when none does.
pub fn code_of(err: &anyhow::Error) -> u8 {
    err.chain().find_map(kind_of).map_or(1, code_of_kind)
}

/// Every error type of the libraries and of the commands, each reporting its kind.
/// `tests/architecture.rs` checks that every library error type is named here.
macro_rules! kind_of {
    ($e:ident: $($t:ty),* $(,)?) => {
        $(if let Some(e) = $e.downcast_ref::<$t>() {
            return Some(Classify::kind(e));
        })*
    };
}

fn kind_of(e: &(dyn std::error::Error + 'static)) -> Option<ErrorKind> {
    kind_of!(e: Marked,
        lodestar_world::MapError, lodestar_world::TaskError,
        lodestar_checkpoint::LayoutError, lodestar_checkpoint::MetaError,
        lodestar_planner::OptimumTooCostly, lodestar_planner::car::RobotError,
        lodestar_shards::SampleError, lodestar_shards::ShardError, lodestar_shards::ManifestError,
        lodestar_shards::DatasetError,
        lodestar_gan::CheckpointError, lodestar_plot::PlotError,
        lodestar_store::StoreError, lodestar_generate::CropError, lodestar_generate::GenerateError,
        lodestar_generate::PoolError,
        lodestar_trainer::RunDirError, lodestar_trainer::RemoteError, lodestar_trainer::LoaderError,
        lodestar_trainer::TrainError,
        lodestar_evaluator::EvalError,
        lodestar_pipeline::ConfigError, lodestar_pipeline::PipelineError,
    );
    None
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

/// The command's own bad-input error: its argument or input can never work.
pub fn bad_input(msg: impl Into<String>) -> anyhow::Error {
    Marked { kind: ErrorKind::BadInput, message: msg.into() }.into()
}

/// The command's own verification failure, its report already printed.
pub fn verify_failed(msg: impl Into<String>) -> anyhow::Error {
    Marked { kind: ErrorKind::BadData, message: msg.into() }.into()
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn the_outermost_error_that_knows_its_kind_picks_the_code() {
        // No library error in the chain: the job failed.
        assert_eq!(code_of(&anyhow::anyhow!("no route")), 1);
        // A library error under the command's context keeps its kind.
        let map = lodestar_world::MapError::Empty { path: "m.png".into() };
        assert_eq!(code_of(&Err::<(), _>(map).context("loading the map").unwrap_err()), BAD_INPUT);
        // A wrapping error asks its source: the trainer's stop is temporary from `retrain` too.
        let stopped = lodestar_trainer::TrainError::Stopped { run: "r".into(), step: 4 };
        assert_eq!(code_of(&lodestar_pipeline::PipelineError::from(stopped).into()), TEMP_FAIL);
        // A corrupt shard inside a dataset is bad data; a bad manifest is bad input.
        let corrupt = lodestar_shards::DatasetError::Corrupt { location: "d".into(), message: "crc".into() };
        assert_eq!(code_of(&corrupt.into()), VERIFY_FAILED);
        let manifest = lodestar_shards::ManifestError::Invalid { location: "d".into(), message: "json".into() };
        assert_eq!(code_of(&lodestar_shards::DatasetError::Manifest(manifest).into()), BAD_INPUT);
        // The command's own markers.
        assert_eq!(code_of(&verify_failed("2 bad shards")), VERIFY_FAILED);
        assert_eq!(code_of(&bad_input("--size 3")), BAD_INPUT);
    }
}

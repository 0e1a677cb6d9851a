//! The three stages as the orchestration runs them: one way to make a dataset with the local
//! engine, and one way to set up a training run and an evaluation from a config. `run`,
//! `retrain` and the CLI's stage commands all go through these.

use crate::config::Config;
use crate::error::PipelineError;
use lodestar_evaluator::EvalOptions;
use lodestar_generate::{Generated, GenerationSpec, PoolOptions};
use lodestar_store::Dest;
use lodestar_trainer::TrainOptions;
use std::path::{Path, PathBuf};

/// How the local engine runs on this machine.
#[derive(Debug, Clone)]
pub struct Engine {
    /// The `lodestar` binary, run as the workers.
    pub exe: PathBuf,
    /// Workers at a time.
    pub jobs: usize,
    /// Attempts after the first for a shard that fails.
    pub retries: u32,
    /// A progress bar (on a terminal) instead of progress logs.
    pub progress_bar: bool,
}

/// A complete dataset of `spec` in `dest` (named `out`): every shard (committed ones skipped)
/// and the manifest.
pub fn generate_dataset(
    engine: &Engine,
    spec: &GenerationSpec,
    dest: &Dest,
    out: &str,
) -> Result<Generated, PipelineError> {
    let opts = PoolOptions {
        exe: engine.exe.clone(),
        out: out.to_owned(),
        jobs: engine.jobs,
        retries: engine.retries,
        progress_bar: engine.progress_bar,
    };
    Ok(lodestar_generate::generate_dataset(spec, dest, opts)?)
}

/// The training run `run` of a config under `checkpoints`, on the config's `training.device`.
pub fn train_options(
    config: &Config,
    run: &str,
    checkpoints: &Path,
    resume: bool,
    progress: bool,
) -> Result<TrainOptions, PipelineError> {
    let device =
        lodestar_trainer::open_device(config.training.device).map_err(|message| PipelineError::Device { message })?;
    Ok(TrainOptions {
        run: run.to_owned(),
        checkpoints: checkpoints.to_owned(),
        model: config.model.clone(),
        training: config.training.clone(),
        resume,
        device,
        config: serde_json::to_value(config).expect("config serialises"),
        config_hash: config.hash(),
        progress,
        warm_start: None,
        stop: None,
        remote: None,
    })
}

/// The evaluation of a checkpoint under a config, written to `CHECKPOINT/eval`.
pub fn eval_options(config: &Config, checkpoint: &Path, leaderboard: Option<PathBuf>) -> EvalOptions {
    EvalOptions {
        checkpoint: checkpoint.to_owned(),
        out: checkpoint.join("eval"),
        config: config.evaluation.clone(),
        leaderboard,
        label: None,
    }
}

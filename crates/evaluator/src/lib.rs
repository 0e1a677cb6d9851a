//! Scores a checkpoint the way the paper measures it: connectivity of the predicted region
//! (the paper's way and strict), IoU and Dice against the ground truth, generalisation to
//! held-out families and imported maps, and heuristic RRT* against uniform RRT*, with the
//! ground-truth region (oracle, the upper bound) and a straight corridor (the floor) as
//! baselines in the same run. Writes `eval.json`, `report.md`, PNG plots, and a leaderboard line.
//!
//! This crate owns evaluation. It must not train, and does not link the trainer: it reads
//! datasets through `lodestar_shards::Dataset` and checkpoints through `lodestar_gan`.

pub mod car;
pub mod config;
pub mod evaluate;
pub mod report;
pub mod score;
pub mod tasks;

pub use car::{
    CarEvalOptions, CarEvalSet, CarMethod, CarReport, car_set_from_dataset, car_set_from_maps, evaluate_car,
    evaluate_car_unless_done,
};
pub use config::EvaluationConfig;
pub use evaluate::{
    EvalOptions, EvalReport, Predictions, SetReport, evaluate, evaluate_unless_done, set_report, with_near_optimal,
};
pub use report::{LeaderboardEntry, append_leaderboard, read_leaderboard};
pub use score::{Method, Quartiles, geometric_mean, quartiles};
pub use tasks::{EvalSet, EvalTask, from_dataset, from_maps};

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Dataset(#[from] lodestar_shards::DatasetError),
    #[error(transparent)]
    Checkpoint(#[from] lodestar_gan::CheckpointError),
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Plot { path: PathBuf, message: String },
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

impl lodestar_world::Classify for EvalError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        use lodestar_world::ErrorKind;
        match self {
            // An evaluation set that fails verification is bad data; any other set that cannot be
            // read, like a checkpoint or map that can never be evaluated, is bad input.
            Self::Dataset(d) if d.kind() == ErrorKind::BadData => ErrorKind::BadData,
            Self::Dataset(_) | Self::Checkpoint(_) | Self::Input { .. } => ErrorKind::BadInput,
            Self::Io { .. } | Self::Plot { .. } | Self::Candle(_) => ErrorKind::Failed,
        }
    }
}

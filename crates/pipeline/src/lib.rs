//! The pipeline: its config (one TOML, `pipeline/default.toml` embedded, aggregating the sections
//! the stage crates own) and the orchestration of the stages: generate (`lodestar-generate`) →
//! train (`lodestar-trainer`) → evaluate (`lodestar-evaluator`), as one scheduled retraining
//! cycle (`retrain`) and as the whole pipeline on one machine (`run`), through one set of stage
//! functions (`stages`).
//!
//! This crate orchestrates. It must not implement generation, planning or learning itself.

pub mod config;
pub mod error;
pub mod retrain;
pub mod run;
pub mod stages;

pub use config::{Config, ConfigError};
pub use error::PipelineError;
pub use retrain::{CycleOutcome, RetrainConfig, RetrainOptions, RetrainState, retrain_cycle};
pub use run::{Evaluation, RunOptions, RunOutcome, run};
pub use stages::{Engine, eval_options, generate_dataset, train_options};

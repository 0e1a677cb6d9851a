//! The pipeline: its config (one TOML, `pipeline/default.toml` embedded, aggregating the sections
//! the stage crates own) and the orchestration of the stages: generate (`lodestar-generate`) →
//! train (`lodestar-trainer`) → evaluate (`lodestar-evaluator`), as one scheduled retraining
//! cycle (`retrain`).
//!
//! This crate orchestrates. It must not implement generation, planning or learning itself.

pub mod config;
pub mod retrain;

pub use config::{Config, ConfigError};
pub use retrain::{CycleOutcome, RetrainConfig, RetrainError, RetrainOptions, RetrainState, retrain_cycle};

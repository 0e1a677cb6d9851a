//! The pipeline: its config (one TOML, `pipeline/default.toml` embedded), the shard generator
//! (one worker = one shard index, pure and atomic), and the local engine on tokio (worker
//! processes, retries, progress, manifest). Across machines the same worker runs under Slurm job
//! arrays or Kubernetes Indexed Jobs (`pipeline/slurm/`, `pipeline/k8s/`); lodestar has no
//! scheduler of its own beyond one machine.
//!
//! This crate orchestrates. It must not implement planning or learning itself.

pub mod config;
pub mod generate;
pub mod pool;
pub mod retrain;
pub mod store;

pub use config::{Config, ConfigError};
pub use generate::{GenerateError, Outcome, generate_shard};
pub use pool::{PERMANENT_FAILURE_CODE, PoolError, PoolOptions, PoolReport, run_local};
pub use retrain::{CycleOutcome, RetrainConfig, RetrainError, RetrainOptions, RetrainState, retrain_cycle};
pub use store::{Dest, redact};

//! Dataset generation: the `[dataset]` and `[generation]` sections ([`GenerationSpec`]), the shard
//! worker (one worker = one shard index, a pure function of the spec, committed atomically), the
//! map sources (the procedural families and crops of real maps), the local engine on tokio
//! (worker processes, retries, progress), writing create-only to a destination (a
//! `lodestar_store::Dest`: a local folder or an object store). Across machines the same worker runs under Slurm job arrays or
//! Kubernetes Indexed Jobs (`pipeline/slurm/`, `pipeline/k8s/`); lodestar has no scheduler of
//! its own beyond one machine.
//!
//! This crate owns making datasets, over world, planner and shards. It must not train, evaluate
//! or know the rest of a pipeline config: a worker links no model code.

pub mod config;
pub mod crops;
pub mod generate;
pub mod pool;

pub use config::{CropsConfig, DatasetConfig, GenerationConfig, GenerationSpec, Robot};
pub use crops::{CropError, CropSources};
pub use generate::{GenerateError, Outcome, generate_shard};
pub use pool::{Generated, PERMANENT_FAILURE_CODE, PoolError, PoolOptions, PoolReport, generate_dataset, run_local};

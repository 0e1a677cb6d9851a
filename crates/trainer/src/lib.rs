//! Trains the conditional GAN on a dataset of MCAP shards (read through
//! `lodestar_shards::Dataset`): a streaming, shuffling data loader whose order depends only on
//! (seed, epoch); the training loop with n_critic discriminator steps, the dynamic weighting and Adam with saved moments; checkpoints written
//! atomically with a `latest` pointer, locally or published to a store; bit-exact resume; JSONL metrics, TensorBoard event files
//! and loss-curve PNGs.
//!
//! This crate owns training. It must not plan paths or orchestrate other stages.

pub mod config;
pub mod loader;
pub mod metrics;
pub mod optim;
pub mod remote;
pub mod run_dir;
mod start;
pub mod tensorboard;
pub mod train;
mod validate;

pub use config::{DeviceName, LrSchedule, TrainingConfig};
pub use loader::{Batch, Loader, LoaderError, LoaderOptions, Position, Split, epoch_plan};
pub use metrics::{MetricsLog, Record, TrainRecord, ValRecord, predictions_sheet};
pub use optim::Adam;
pub use remote::{RemoteError, RemoteRun, fetch_checkpoint};
pub use run_dir::{RunDir, RunDirError, parse_step_name, step_name};
pub use train::{CheckpointMeta, TrainError, TrainOptions, TrainSummary, open_device, train};
pub use validate::{Validation, validate};

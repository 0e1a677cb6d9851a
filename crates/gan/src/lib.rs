//! The conditional GAN of the paper in Candle: the generator, the map and point discriminators
//! with SAGAN self-attention, the losses with the dynamic weighting, model presets, seeded
//! initialisation, safetensors checkpoints, and region prediction for planners.
//!
//! This crate owns the model. It must not read shards (the trainer feeds it tensors).

pub mod checkpoint;
pub mod gan;
pub mod init;
pub mod layers;
pub mod loss;
pub mod model;
pub mod predictor;
pub mod preset;

pub use checkpoint::{CheckpointError, ModelMeta};
pub use gan::{Gan, Net, is_running_stat, named_trainable, parameter_count, trainable};
pub use loss::{PixelLoss, bce_with_logits, discriminator_loss, dynamic_weights, generator_loss};
pub use model::{Discriminator, DiscriminatorKind, Generator};
pub use predictor::{Region, RegionPredictor, noise_image};
pub use preset::{Conditioning, ModelConfig, Preset};

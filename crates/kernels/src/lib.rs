//! Fused Candle kernels for the GAN's hot operations, as custom ops with a backward pass. On a
//! CPU they replace chains of small Candle ops (each a full pass over memory and a fresh
//! allocation); on any other device they fall back to Candle's own ops, so results agree within
//! rounding everywhere.
//!
//! This crate owns kernels only; it must not know about models, data or training.

pub mod activation;
pub mod allocator;
pub mod attention;
pub mod batch_norm;
pub mod conv;
mod element;
pub mod gemm;
pub mod softmax;

pub use activation::{Activation, rectifier};
pub use attention::attention;
pub use batch_norm::{BatchStats, batch_norm_act_train, batch_norm_train, channel_affine, channel_affine_act};
pub use conv::{Epilogue, conv_transpose2d, conv_transpose2d_infer, conv2d, conv2d_infer};
pub use element::Float;
pub use softmax::softmax_last_dim;

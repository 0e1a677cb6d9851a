//! The kernels against candle's own ops, as one test binary: forward values and gradients, on
//! random shapes.

mod common;

mod attention;
mod batch_norm;
mod conv;
mod softmax;

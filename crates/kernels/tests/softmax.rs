//! The fused softmax against Candle's composed softmax: values and gradients, over shapes.

use candle_core::{D, DType, Device, Tensor, Var};
use proptest::prelude::*;

use crate::common::max_diff;

fn check(shape: &[usize], seed: u64, dtype: DType, scale: f64) {
    let dev = Device::Cpu;
    let n: usize = shape.iter().product();
    let vals: Vec<f64> =
        (0..n).map(|i| ((i as u64 * 2654435761 + seed) % 1000) as f64 / 1000.0 * scale - scale / 2.0).collect();
    let x = Tensor::from_vec(vals, shape, &dev).unwrap().to_dtype(dtype).unwrap();
    let w = Tensor::rand(-1f32, 1.0, shape, &dev).unwrap().to_dtype(dtype).unwrap();
    let (a, b) = (Var::from_tensor(&x).unwrap(), Var::from_tensor(&x).unwrap());
    let ya = lodestar_kernels::softmax_last_dim(a.as_tensor()).unwrap();
    let yb = candle_nn::ops::softmax(b.as_tensor(), D::Minus1).unwrap();
    let tol = if dtype == DType::F64 { 1e-12 } else { 1e-6 };
    assert!(max_diff(&ya, &yb) < tol, "values differ by {}", max_diff(&ya, &yb));
    let ga = (ya * &w).unwrap().sum_all().unwrap().backward().unwrap();
    let gb = (yb * &w).unwrap().sum_all().unwrap().backward().unwrap();
    let (ga, gb) = (ga.get(a.as_tensor()).unwrap(), gb.get(b.as_tensor()).unwrap());
    assert!(max_diff(ga, gb) < tol, "gradients differ by {}", max_diff(ga, gb));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn matches_candle(b in 1usize..4, rows in 1usize..40, cols in 1usize..300, seed in 0u64..1000, big in any::<bool>()) {
        check(&[b, rows, cols], seed, DType::F32, if big { 80.0 } else { 4.0 });
        check(&[b, rows, cols], seed, DType::F64, if big { 80.0 } else { 4.0 });
    }
}

#[test]
fn large_rows_take_the_parallel_path() {
    check(&[2, 64, 1024], 3, DType::F32, 10.0);
}

#[test]
fn strided_input_is_made_contiguous() {
    let dev = Device::Cpu;
    let x = Tensor::rand(-3f32, 3.0, (5, 7), &dev).unwrap().t().unwrap();
    let a = lodestar_kernels::softmax_last_dim(&x).unwrap();
    let b = candle_nn::ops::softmax(&x, D::Minus1).unwrap();
    let d = (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
    assert!(d < 1e-6);
}

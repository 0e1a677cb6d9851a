//! The fused batch norm against Candle's `BatchNorm`: training-mode values, batch statistics and
//! the gradients of input, scale and shift; the inference-mode affine map and its gradients;
//! over shapes, in f64 and f32.

use candle_core::{DType, Device, ModuleT, Tensor, Var};
use proptest::prelude::*;

mod common;
use common::{assert_same_gradients, max_diff, twin_vars};

fn rand(shape: &[usize], lo: f32, hi: f32, dtype: DType) -> Tensor {
    Tensor::rand(lo, hi, shape, &Device::Cpu).unwrap().to_dtype(dtype).unwrap()
}

fn check_train(b: usize, c: usize, h: usize, w: usize, offset: f32, dtype: DType) {
    let x = (rand(&[b, c, h, w], -2.0, 2.0, dtype) + offset as f64).unwrap();
    let (weight, bias) = (rand(&[c], 0.5, 1.5, dtype), rand(&[c], -1.0, 1.0, dtype));
    let ((xa, xb), (wa, wb), (ba, bb)) = (twin_vars(&x), twin_vars(&weight), twin_vars(&bias));
    let (ya, stats) = lodestar_kernels::batch_norm_train(xa.as_tensor(), wa.as_tensor(), ba.as_tensor(), 1e-5).unwrap();
    let reference = candle_nn::BatchNorm::new(
        c,
        Tensor::zeros(c, dtype, &Device::Cpu).unwrap(),
        Tensor::ones(c, dtype, &Device::Cpu).unwrap(),
        wb.as_tensor().clone(),
        bb.as_tensor().clone(),
        1e-5,
    )
    .unwrap();
    let yb = reference.forward_t(xb.as_tensor(), true).unwrap();
    let tol = if dtype == DType::F64 { 1e-9 } else { 1e-4 };
    assert!(max_diff(&ya, &yb) < tol, "values differ by {}", max_diff(&ya, &yb));
    // Candle's running mean after one step from 0 with momentum 0.1 is 0.1·μ.
    let mean = Tensor::new(stats.mean.as_slice(), &Device::Cpu).unwrap().to_dtype(dtype).unwrap();
    let expected = (reference.running_mean() * 10.0).unwrap();
    assert!(max_diff(&mean, &expected) < tol * 10.0, "batch means differ");
    assert_eq!(stats.count, b * h * w);
    let g = rand(ya.dims(), -1.0, 1.0, dtype);
    assert_same_gradients(&ya, &yb, &g, &[("input", &xa, &xb), ("weight", &wa, &wb), ("bias", &ba, &bb)], tol * 10.0);
}

fn check_affine(b: usize, c: usize, h: usize, w: usize, dtype: DType) {
    let x = rand(&[b, c, h, w], -2.0, 2.0, dtype);
    let (scale, shift) = (rand(&[c], -2.0, 2.0, dtype), rand(&[c], -1.0, 1.0, dtype));
    let ((xa, xb), (sa, sb), (ta, tb)) = (twin_vars(&x), twin_vars(&scale), twin_vars(&shift));
    let ya = lodestar_kernels::channel_affine(xa.as_tensor(), sa.as_tensor(), ta.as_tensor()).unwrap();
    let r = |t: &Var| t.as_tensor().reshape((1, c, 1, 1)).unwrap();
    let yb = xb.as_tensor().broadcast_mul(&r(&sb)).unwrap().broadcast_add(&r(&tb)).unwrap();
    let tol = if dtype == DType::F64 { 1e-12 } else { 1e-5 };
    assert!(max_diff(&ya, &yb) < tol);
    let g = rand(ya.dims(), -1.0, 1.0, dtype);
    assert_same_gradients(&ya, &yb, &g, &[("input", &xa, &xb), ("scale", &sa, &sb), ("shift", &ta, &tb)], tol * 100.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(30))]
    #[test]
    fn training_batch_norm_matches_candle_f64(b in 1usize..4, c in 1usize..6, h in 1usize..9, w in 1usize..9, offset in -3f32..3.0) {
        prop_assume!(b * h * w > 1);
        check_train(b, c, h, w, offset, DType::F64);
    }

    #[test]
    fn training_batch_norm_matches_candle_f32(b in 1usize..4, c in 1usize..6, h in 2usize..9, w in 2usize..9) {
        check_train(b, c, h, w, 0.0, DType::F32);
    }

    #[test]
    fn channel_affine_matches_broadcast_ops(b in 1usize..4, c in 1usize..6, h in 1usize..9, w in 1usize..9) {
        check_affine(b, c, h, w, DType::F64);
        check_affine(b, c, h, w, DType::F32);
    }
}

#[test]
fn a_plain_input_gets_no_gradient() {
    let x = rand(&[2, 3, 4, 4], -1.0, 1.0, DType::F32);
    let (w, b) = (Var::ones(3, DType::F32, &Device::Cpu).unwrap(), Var::zeros(3, DType::F32, &Device::Cpu).unwrap());
    let (y, _) = lodestar_kernels::batch_norm_train(&x, w.as_tensor(), b.as_tensor(), 1e-5).unwrap();
    let grads = y.sqr().unwrap().sum_all().unwrap().backward().unwrap();
    assert!(grads.get(&x).is_none());
    assert!(grads.get(w.as_tensor()).is_some() && grads.get(b.as_tensor()).is_some());
}

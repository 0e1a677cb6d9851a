//! The fused batch norm against Candle's `BatchNorm`: training-mode values, batch statistics and
//! the gradients of input, scale and shift; the inference-mode affine map and its gradients;
//! each followed by every fused rectifier (against Candle's `relu`, `leaky_relu` and `PReLU`,
//! the slope's gradient included); over shapes, in f64 and f32.

use candle_core::{DType, Device, Module, ModuleT, Tensor, Var};
use lodestar_kernels::Activation;
use proptest::prelude::*;

use crate::common::{assert_same_gradients, max_diff, twin_vars};

fn rand(shape: &[usize], lo: f32, hi: f32, dtype: DType) -> Tensor {
    Tensor::rand(lo, hi, shape, &Device::Cpu).unwrap().to_dtype(dtype).unwrap()
}

/// A rectifier under test: the fused one and Candle's, with twin variables for a PReLU slope.
struct Rectifier {
    kind: usize,
    slope: (Var, Var),
}

impl Rectifier {
    /// 0: none, 1: ReLU, 2: leaky ReLU 0.2, 3: PReLU.
    fn new(kind: usize, dtype: DType) -> Self {
        Self { kind, slope: twin_vars(&rand(&[1], 0.05, 0.5, dtype)) }
    }

    fn fused(&self) -> Activation<'_> {
        match self.kind {
            0 => Activation::Identity,
            1 => Activation::Relu,
            2 => Activation::LeakyRelu(0.2),
            _ => Activation::PRelu(self.slope.0.as_tensor()),
        }
    }

    fn candle(&self, x: &Tensor) -> Tensor {
        match self.kind {
            0 => x.clone(),
            1 => x.relu().unwrap(),
            2 => candle_nn::ops::leaky_relu(x, 0.2).unwrap(),
            _ => candle_nn::PReLU::new(self.slope.1.as_tensor().clone(), true).forward(x).unwrap(),
        }
    }

    fn gradient_pairs(&self) -> Vec<(&'static str, &Var, &Var)> {
        if self.kind == 3 { vec![("slope", &self.slope.0, &self.slope.1)] } else { vec![] }
    }
}

fn check_train(b: usize, c: usize, h: usize, w: usize, offset: f32, dtype: DType, act: usize) {
    let act = Rectifier::new(act, dtype);
    let x = (rand(&[b, c, h, w], -2.0, 2.0, dtype) + offset as f64).unwrap();
    let (weight, bias) = (rand(&[c], 0.5, 1.5, dtype), rand(&[c], -1.0, 1.0, dtype));
    let ((xa, xb), (wa, wb), (ba, bb)) = (twin_vars(&x), twin_vars(&weight), twin_vars(&bias));
    let (ya, stats) =
        lodestar_kernels::batch_norm_act_train(xa.as_tensor(), wa.as_tensor(), ba.as_tensor(), 1e-5, act.fused())
            .unwrap();
    let reference = candle_nn::BatchNorm::new(
        c,
        Tensor::zeros(c, dtype, &Device::Cpu).unwrap(),
        Tensor::ones(c, dtype, &Device::Cpu).unwrap(),
        wb.as_tensor().clone(),
        bb.as_tensor().clone(),
        1e-5,
    )
    .unwrap();
    let yb = act.candle(&reference.forward_t(xb.as_tensor(), true).unwrap());
    let tol = if dtype == DType::F64 { 1e-9 } else { 1e-4 };
    assert!(max_diff(&ya, &yb) < tol, "values differ by {}", max_diff(&ya, &yb));
    // Candle's running mean after one step from 0 with momentum 0.1 is 0.1·μ.
    let mean = Tensor::new(stats.mean.as_slice(), &Device::Cpu).unwrap().to_dtype(dtype).unwrap();
    let expected = (reference.running_mean() * 10.0).unwrap();
    assert!(max_diff(&mean, &expected) < tol * 10.0, "batch means differ");
    assert_eq!(stats.count, b * h * w);
    let g = rand(ya.dims(), -1.0, 1.0, dtype);
    let mut pairs = vec![("input", &xa, &xb), ("weight", &wa, &wb), ("bias", &ba, &bb)];
    pairs.extend(act.gradient_pairs());
    assert_same_gradients(&ya, &yb, &g, &pairs, tol * 10.0);
}

fn check_affine(b: usize, c: usize, h: usize, w: usize, dtype: DType, act: usize) {
    let act = Rectifier::new(act, dtype);
    let x = rand(&[b, c, h, w], -2.0, 2.0, dtype);
    let (scale, shift) = (rand(&[c], -2.0, 2.0, dtype), rand(&[c], -1.0, 1.0, dtype));
    let ((xa, xb), (sa, sb), (ta, tb)) = (twin_vars(&x), twin_vars(&scale), twin_vars(&shift));
    let ya = lodestar_kernels::channel_affine_act(xa.as_tensor(), sa.as_tensor(), ta.as_tensor(), act.fused()).unwrap();
    let r = |t: &Var| t.as_tensor().reshape((1, c, 1, 1)).unwrap();
    let yb = act.candle(&xb.as_tensor().broadcast_mul(&r(&sb)).unwrap().broadcast_add(&r(&tb)).unwrap());
    let tol = if dtype == DType::F64 { 1e-12 } else { 1e-5 };
    assert!(max_diff(&ya, &yb) < tol);
    let g = rand(ya.dims(), -1.0, 1.0, dtype);
    let mut pairs = vec![("input", &xa, &xb), ("scale", &sa, &sb), ("shift", &ta, &tb)];
    pairs.extend(act.gradient_pairs());
    assert_same_gradients(&ya, &yb, &g, &pairs, tol * 100.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(30))]
    #[test]
    fn training_batch_norm_matches_candle_f64(b in 1usize..4, c in 1usize..6, h in 1usize..9, w in 1usize..9, offset in -3f32..3.0, act in 0usize..4) {
        prop_assume!(b * h * w > 1);
        check_train(b, c, h, w, offset, DType::F64, act);
    }

    #[test]
    fn training_batch_norm_matches_candle_f32(b in 1usize..4, c in 1usize..6, h in 2usize..9, w in 2usize..9, act in 0usize..4) {
        check_train(b, c, h, w, 0.0, DType::F32, act);
    }

    #[test]
    fn channel_affine_matches_broadcast_ops(b in 1usize..4, c in 1usize..6, h in 1usize..9, w in 1usize..9, act in 0usize..4) {
        check_affine(b, c, h, w, DType::F64, act);
        check_affine(b, c, h, w, DType::F32, act);
    }

    #[test]
    fn rectifier_matches_candle_leaky_relu(n in 1usize..200, slope in 0f64..0.5) {
        for dtype in [DType::F64, DType::F32] {
            let x = rand(&[n], -2.0, 2.0, dtype);
            let (xa, xb) = twin_vars(&x);
            let ya = lodestar_kernels::rectifier(xa.as_tensor(), slope).unwrap();
            let yb = candle_nn::ops::leaky_relu(xb.as_tensor(), slope).unwrap();
            assert!(max_diff(&ya, &yb) < 1e-6);
            assert_same_gradients(&ya, &yb, &rand(&[n], -1.0, 1.0, dtype), &[("input", &xa, &xb)], 1e-6);
        }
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

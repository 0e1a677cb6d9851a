//! The fused attention against the same computation in Candle's ops: values and the gradients
//! of queries, keys and values, over shapes, in f64 and f32.

use candle_core::{DType, Device, Tensor};
use proptest::prelude::*;

use crate::common::{assert_same_gradients, max_diff, twin_vars};

fn check(b: usize, cq: usize, c: usize, n: usize, scale: f32, dtype: DType) {
    let rand = |shape: &[usize]| Tensor::rand(-scale, scale, shape, &Device::Cpu).unwrap().to_dtype(dtype).unwrap();
    let (q, k, v) = (rand(&[b, cq, n]), rand(&[b, cq, n]), rand(&[b, c, n]));
    let ((qa, qb), (ka, kb), (va, vb)) = (twin_vars(&q), twin_vars(&k), twin_vars(&v));
    let ya = lodestar_kernels::attention(qa.as_tensor(), ka.as_tensor(), va.as_tensor()).unwrap();
    let energy = qb.as_tensor().transpose(1, 2).unwrap().matmul(kb.as_tensor()).unwrap();
    let attn = candle_nn::ops::softmax(&energy, 2).unwrap();
    let yb = vb.as_tensor().matmul(&attn.transpose(1, 2).unwrap()).unwrap();
    assert_eq!(ya.dims(), &[b, c, n]);
    let tol = if dtype == DType::F64 { 1e-10 } else { 1e-4 };
    assert!(max_diff(&ya, &yb) < tol, "values differ by {}", max_diff(&ya, &yb));
    let g = Tensor::rand(-1f32, 1.0, &[b, c, n], &Device::Cpu).unwrap().to_dtype(dtype).unwrap();
    assert_same_gradients(&ya, &yb, &g, &[("query", &qa, &qb), ("key", &ka, &kb), ("value", &va, &vb)], tol * 10.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(30))]
    #[test]
    fn attention_matches_candle_f64(b in 1usize..4, cq in 1usize..4, c in 1usize..6, n in 1usize..40, scale in 0.1f32..4.0) {
        check(b, cq, c, n, scale, DType::F64);
    }

    #[test]
    fn attention_matches_candle_f32(b in 1usize..4, cq in 1usize..4, c in 1usize..6, n in 1usize..40) {
        check(b, cq, c, n, 1.0, DType::F32);
    }
}

#[test]
fn attention_over_a_32x32_map_matches_candle() {
    // N = 1024 as in the discriminators, batch larger than the thread count (images in parallel).
    check(3, 2, 4, 1024, 1.0, DType::F32);
}

#[test]
fn attention_over_several_row_blocks_matches_candle() {
    // N = 576 (a 24×24 map): row blocks of 112, the last one partial; f64 for a tight check of
    // the gradients accumulated across blocks.
    check(2, 3, 5, 576, 1.0, DType::F64);
}

#[test]
fn the_fallback_off_the_fast_path_trains_queries_and_keys() {
    // f16 takes the Candle-ops path (as CUDA does): every input must still get a gradient.
    let rand = |shape: &[usize]| Tensor::rand(-1f32, 1.0, shape, &Device::Cpu).unwrap().to_dtype(DType::F16).unwrap();
    let (q, k, v) = (twin_vars(&rand(&[2, 2, 16])).0, twin_vars(&rand(&[2, 2, 16])).0, twin_vars(&rand(&[2, 3, 16])).0);
    let y = lodestar_kernels::attention(q.as_tensor(), k.as_tensor(), v.as_tensor()).unwrap();
    let grads = y.sqr().unwrap().sum_all().unwrap().backward().unwrap();
    for (name, var) in [("query", &q), ("key", &k), ("value", &v)] {
        assert!(grads.get(var.as_tensor()).is_some(), "no {name} gradient on the fallback path");
    }
}

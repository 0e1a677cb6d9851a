//! The im2col/col2im convolutions against Candle's own: values and gradients (input, weight,
//! bias) over shapes, strides and padding, in f64 (exact up to summation order) and f32.

use candle_core::{DType, Device, Tensor, Var};
use proptest::prelude::*;

use crate::common::{assert_same_gradients, max_diff, twin_vars};

fn rand(shape: &[usize], dtype: DType) -> Tensor {
    Tensor::rand(-1f32, 1.0, shape, &Device::Cpu).unwrap().to_dtype(dtype).unwrap()
}

#[allow(clippy::too_many_arguments)]
fn check(
    transpose: bool,
    b: usize,
    cin: usize,
    cout: usize,
    h: usize,
    w: usize,
    k: usize,
    stride: usize,
    pad: usize,
    dtype: DType,
) {
    let x = rand(&[b, cin, h, w], dtype);
    let wshape = if transpose { [cin, cout, k, k] } else { [cout, cin, k, k] };
    let wt = rand(&wshape, dtype);
    let bias = rand(&[cout], dtype);
    let ((xa, xb), (wa, wb), (ba, bb)) = (twin_vars(&x), twin_vars(&wt), twin_vars(&bias));
    let (ya, yb) = if transpose {
        let ya = lodestar_kernels::conv_transpose2d(xa.as_tensor(), wa.as_tensor(), Some(ba.as_tensor()), stride, pad)
            .unwrap();
        let yb = xb.as_tensor().conv_transpose2d(wb.as_tensor(), pad, 0, stride, 1).unwrap();
        (ya, yb.broadcast_add(&bb.as_tensor().reshape((1, cout, 1, 1)).unwrap()).unwrap())
    } else {
        let ya = lodestar_kernels::conv2d(xa.as_tensor(), wa.as_tensor(), Some(ba.as_tensor()), stride, pad).unwrap();
        let yb = xb.as_tensor().conv2d(wb.as_tensor(), pad, stride, 1, 1).unwrap();
        (ya, yb.broadcast_add(&bb.as_tensor().reshape((1, cout, 1, 1)).unwrap()).unwrap())
    };
    assert_eq!(ya.dims(), yb.dims());
    let tol = if dtype == DType::F64 { 1e-10 } else { 1e-4 };
    assert!(max_diff(&ya, &yb) < tol, "values differ by {}", max_diff(&ya, &yb));
    let g = rand(ya.dims(), dtype);
    assert_same_gradients(&ya, &yb, &g, &[("input", &xa, &xb), ("weight", &wa, &wb), ("bias", &ba, &bb)], tol * 10.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]
    #[test]
    fn conv2d_matches_candle(b in 1usize..3, cin in 1usize..5, cout in 1usize..5, h in 4usize..12, w in 4usize..12,
                             k in prop::sample::select(vec![1usize, 3, 4, 5]), stride in 1usize..3, pad in 0usize..3) {
        // Candle's own conv2d backward fails (a shape error) when the stride does not divide the
        // padded extent; ours does not, but there is nothing to compare it with there.
        prop_assume!(h + 2 * pad >= k && w + 2 * pad >= k);
        prop_assume!((h + 2 * pad - k) % stride == 0 && (w + 2 * pad - k) % stride == 0);
        check(false, b, cin, cout, h, w, k, stride, pad, DType::F64);
    }

    #[test]
    fn conv_transpose2d_matches_candle(b in 1usize..3, cin in 1usize..5, cout in 1usize..5, h in 2usize..9, w in 2usize..9,
                                       k in prop::sample::select(vec![3usize, 4]), stride in 1usize..3, pad in 0usize..2) {
        prop_assume!(pad < k && (k - 2 * pad) % stride == 0 || stride == 1);
        check(true, b, cin, cout, h, w, k, stride, pad, DType::F64);
    }
}

#[test]
fn the_model_shapes_in_f32() {
    check(false, 2, 8, 16, 64, 64, 3, 1, 1, DType::F32);
    check(false, 2, 8, 16, 64, 64, 4, 2, 1, DType::F32);
    check(true, 2, 16, 8, 16, 16, 4, 2, 1, DType::F32);
}

#[test]
fn a_plain_input_gets_no_gradient() {
    // The first layer of every network sees plain data: no input gradient is computed for it.
    let x = rand(&[2, 3, 8, 8], DType::F32);
    let w = Var::from_tensor(&rand(&[4, 3, 3, 3], DType::F32)).unwrap();
    let b = Var::from_tensor(&rand(&[4], DType::F32)).unwrap();
    let y = lodestar_kernels::conv2d(&x, w.as_tensor(), Some(b.as_tensor()), 1, 1).unwrap();
    let grads = y.sqr().unwrap().sum_all().unwrap().backward().unwrap();
    assert!(grads.get(&x).is_none());
    assert!(grads.get(w.as_tensor()).is_some() && grads.get(b.as_tensor()).is_some());
}

#[test]
fn images_larger_than_one_block_match_candle() {
    // Patch matrices of several blocks (the kernels build 2^17 elements at a time), with blocks
    // ending mid grid row: 576 × 400 (blocks of 227), stride 2 at 640 × 400, and a transposed
    // convolution at 1024 × 144 (blocks of 128).
    check(false, 2, 64, 3, 20, 20, 3, 1, 1, DType::F32);
    check(false, 1, 40, 3, 40, 40, 4, 2, 1, DType::F32);
    check(true, 2, 5, 64, 12, 12, 4, 2, 1, DType::F32);
    check(false, 1, 64, 2, 20, 20, 3, 1, 1, DType::F64);
}

/// The inference convolution (bias, per-channel affine, rectifier and a residual in one pass)
/// against the plain convolution followed by `channel_affine_act` and an add.
fn check_infer(transpose: bool, (b, cin, cout, hw): (usize, usize, usize, usize), k: usize, stride: usize, pad: usize) {
    let dtype = DType::F64;
    let x = rand(&[b, cin, hw, hw], dtype);
    let wt = rand(&if transpose { [cin, cout, k, k] } else { [cout, cin, k, k] }, dtype);
    let bias = rand(&[cout], dtype);
    let (scale, shift) = (rand(&[cout], dtype), rand(&[cout], dtype));
    for (slope, act) in [
        (1.0, lodestar_kernels::Activation::Identity),
        (0.0, lodestar_kernels::Activation::Relu),
        (0.2, lodestar_kernels::Activation::LeakyRelu(0.2)),
    ] {
        let epilogue = lodestar_kernels::Epilogue {
            scale: scale.to_vec1::<f64>().unwrap(),
            shift: shift.to_vec1::<f64>().unwrap(),
            slope,
        };
        let infer = |residual: Option<&Tensor>| {
            if transpose {
                lodestar_kernels::conv_transpose2d_infer(&x, &wt, Some(&bias), stride, pad, &epilogue, residual)
            } else {
                lodestar_kernels::conv2d_infer(&x, &wt, Some(&bias), stride, pad, &epilogue, residual)
            }
            .unwrap()
        };
        let plain = if transpose {
            lodestar_kernels::conv_transpose2d(&x, &wt, Some(&bias), stride, pad).unwrap()
        } else {
            lodestar_kernels::conv2d(&x, &wt, Some(&bias), stride, pad).unwrap()
        };
        let reference = lodestar_kernels::channel_affine_act(&plain, &scale, &shift, act).unwrap();
        let fused = infer(None);
        assert!(max_diff(&fused, &reference) < 1e-12, "slope {slope}: differs by {}", max_diff(&fused, &reference));
        let residual = rand(reference.dims(), dtype);
        let (fused, reference) = (infer(Some(&residual)), (reference + &residual).unwrap());
        assert!(max_diff(&fused, &reference) < 1e-12, "slope {slope}, residual: {}", max_diff(&fused, &reference));
    }
}

#[test]
fn inference_convolutions_match_conv_then_affine_and_rectifier() {
    // (B, C_in, C_out, side). From 64 input channels the 3×3 layers run Winograd's F(2×2, 3×3):
    // odd sides (edge tiles), several images in one block of tiles, one image over several.
    for shape in [(1, 1, 1, 4), (2, 3, 5, 8), (3, 4, 2, 16), (2, 64, 3, 7), (3, 64, 8, 6), (1, 64, 40, 33)] {
        check_infer(false, shape, 3, 1, 1);
        check_infer(false, shape, 4, 2, 1);
        check_infer(false, shape, 1, 1, 0);
        check_infer(true, shape, 4, 2, 1);
    }
    let x = rand(&[1, 2, 4, 4], DType::F32);
    let w = rand(&[3, 2, 3, 3], DType::F32);
    let wrong = lodestar_kernels::Epilogue::rectifier(2, 0.0);
    let e = lodestar_kernels::conv2d_infer(&x, &w, None, 1, 1, &wrong, None).unwrap_err();
    assert!(e.to_string().contains("3 output channels"), "{e}");
    let right = lodestar_kernels::Epilogue::rectifier(3, 0.0);
    let e = lodestar_kernels::conv2d_infer(&x, &w, None, 1, 1, &right, Some(&x)).unwrap_err();
    assert!(e.to_string().contains("conv residual: [1, 2, 4, 4]") && e.to_string().contains("[1, 3, 4, 4]"), "{e}");
}

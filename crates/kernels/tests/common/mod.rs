//! Helpers shared by the kernel tests (each test file uses some of them).
#![allow(dead_code)]

use candle_core::{DType, Tensor, Var};

/// The largest absolute difference between two tensors of one shape.
pub fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
    (a - b)
        .unwrap()
        .abs()
        .unwrap()
        .flatten_all()
        .unwrap()
        .max(0)
        .unwrap()
        .to_dtype(DType::F64)
        .unwrap()
        .to_scalar::<f64>()
        .unwrap()
}

/// Two independent variables holding the same values (one per implementation under test).
pub fn twin_vars(t: &Tensor) -> (Var, Var) {
    (Var::from_tensor(t).unwrap(), Var::from_tensor(t).unwrap())
}

/// Back-propagates `Σ y·g` through both outputs and asserts that each named pair of variables
/// gets gradients within `tol` of each other.
pub fn assert_same_gradients(ya: &Tensor, yb: &Tensor, g: &Tensor, pairs: &[(&str, &Var, &Var)], tol: f64) {
    let ga = (ya * g).unwrap().sum_all().unwrap().backward().unwrap();
    let gb = (yb * g).unwrap().sum_all().unwrap().backward().unwrap();
    for (name, a, b) in pairs {
        let d = max_diff(ga.get(a.as_tensor()).unwrap(), gb.get(b.as_tensor()).unwrap());
        assert!(d < tol, "{name} gradients differ by {d}");
    }
}

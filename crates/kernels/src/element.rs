//! What every kernel needs of its element type and its inputs.

use candle_core::{Layout, Result, bail};

/// The float types the kernels run on (f32 for training, f64 for exact reference tests).
pub trait Float:
    Copy
    + Default
    + Send
    + Sync
    + PartialOrd
    + 'static
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::AddAssign
{
    const ZERO: Self;
    const ONE: Self;
    const NEG_INF: Self;
    /// `e^x`: the vectorisable [`exp_f32`] for f32, libm for f64 (the exact reference).
    fn exp(self) -> Self;
    fn from_f64(v: f64) -> Self;
    /// The slice as f32, if that is what it is (f32 GEMMs can go to oneDNN).
    #[cfg_attr(not(feature = "onednn"), allow(dead_code))]
    fn as_f32(s: &[Self]) -> Option<&[f32]>;
    #[cfg_attr(not(feature = "onednn"), allow(dead_code))]
    fn as_f32_mut(s: &mut [Self]) -> Option<&mut [f32]>;
    fn to_f64(self) -> f64;
}

macro_rules! float {
    ($t:ty, $exp:expr, $as_f32:expr, $as_f32_mut:expr) => {
        impl Float for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            const NEG_INF: Self = <$t>::NEG_INFINITY;
            fn exp(self) -> Self {
                $exp(self)
            }
            fn from_f64(v: f64) -> Self {
                v as $t
            }
            fn as_f32(s: &[Self]) -> Option<&[f32]> {
                $as_f32(s)
            }
            fn as_f32_mut(s: &mut [Self]) -> Option<&mut [f32]> {
                $as_f32_mut(s)
            }
            fn to_f64(self) -> f64 {
                self as f64
            }
        }
    };
}
float!(f32, exp_f32, Some, Some);
float!(f64, f64::exp, |_| None, |_| None);

/// Whether a tensor takes the kernels' fast path (a CPU tensor of f32 or f64); anything else
/// (CUDA, half precision) runs on Candle's own ops.
pub(crate) fn on_fast_path(t: &candle_core::Tensor) -> bool {
    t.device().is_cpu() && matches!(t.dtype(), candle_core::DType::F32 | candle_core::DType::F64)
}

/// A custom op's CPU body over same-dtype inputs: binds each storage's contiguous elements as
/// f32 or f64 and wraps the body's `Vec` in the matching storage, with `$out_shape`; any other
/// dtype is an error naming the op.
macro_rules! dispatch {
    ($name:expr, $out_shape:expr, [$($s:ident, $l:ident),+], |$($v:ident),+| $body:expr) => {{
        use candle_core::backend::BackendStorage as _;
        #[allow(unused_parens)] // one input: a parenthesised pattern
        let out = match ($($s),+) {
            ($(candle_core::CpuStorage::F32($v)),+) => {
                $(let $v = $crate::element::contiguous($v, $l, $name)?;)+
                candle_core::CpuStorage::F32($body)
            }
            ($(candle_core::CpuStorage::F64($v)),+) => {
                $(let $v = $crate::element::contiguous($v, $l, $name)?;)+
                candle_core::CpuStorage::F64($body)
            }
            _ => candle_core::bail!("{}: unsupported dtype {:?}", $name, ($($s.dtype()),+)),
        };
        Ok((out, $out_shape))
    }};
}
pub(crate) use dispatch;

/// The elements of a contiguous input, or an error naming the op.
pub(crate) fn contiguous<'a, T>(data: &'a [T], layout: &Layout, what: &str) -> Result<&'a [T]> {
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => bail!("{what}: the input must be contiguous"),
    }
}

/// `e^x` for f32 in a form the compiler vectorises: Cody–Waite range reduction to
/// `x = n·ln2 + r`, |r| ≤ ln2/2, Cephes' `expf` polynomial for `e^r` (about 2 ulp), and `2^n`
/// built from the exponent bits. libm's scalar `expf` made softmax rows a tenth of a training
/// step. Plain multiply-adds, not `mul_add`: without FMA in the target, that is a libm call.
/// Inputs are clamped to [−87.3, 88]: below, the result is about 1e−38 instead of 0.
#[inline(always)]
pub(crate) fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // Adding 1.5·2^23 rounds to the nearest integer, held in the low mantissa bits.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.3, 88.0);
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r + 1.666_666_5e-1)
        * r
        + 0.5;
    let e_r = p * r * r + r + 1.0;
    let bits = (t.to_bits() as i32 - ROUND.to_bits() as i32 + 127) << 23;
    e_r * f32::from_bits(bits as u32)
}

/// Independent partial results in a reduction: two AVX-512 registers of f32, so the compiler
/// can vectorise it (a single running sum is one add per 4 cycles, the adder's latency, and
/// strict float semantics forbid the compiler from splitting it itself). The order is fixed:
/// the result does not depend on threads or alignment.
const LANES: usize = 32;

/// Folds `f` over `xs` lane-wise, then combines the lanes and the tail in order.
#[inline(always)]
pub(crate) fn reduce<T: Float>(xs: &[T], init: T, f: impl Fn(T, T) -> T) -> T {
    let mut acc = [init; LANES];
    let chunks = xs.chunks_exact(LANES);
    let tail = chunks.remainder();
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a = f(*a, v);
        }
    }
    tail.iter().fold(acc.into_iter().fold(init, &f), |a, &v| f(a, v))
}

/// `Σ f(aᵢ, bᵢ)`, lane-wise like [`reduce`].
#[inline(always)]
pub(crate) fn sum_zip<T: Float>(a: &[T], b: &[T], f: impl Fn(T, T) -> T) -> T {
    let mut acc = [T::ZERO; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (ta, tb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for ((s, &p), &q) in acc.iter_mut().zip(x).zip(y) {
            *s += f(p, q);
        }
    }
    ta.iter().zip(tb).fold(acc.into_iter().fold(T::ZERO, |s, v| s + v), |s, (&p, &q)| s + f(p, q))
}

/// `Σ aᵢ·bᵢ`.
#[inline(always)]
pub(crate) fn dot<T: Float>(a: &[T], b: &[T]) -> T {
    sum_zip(a, b, |p, q| p * q)
}

#[cfg(test)]
mod tests {
    #[test]
    fn exp_f32_is_within_a_few_ulp_of_libm() {
        let mut worst = 0f64;
        for i in -870_000..=880_000 {
            let x = i as f32 * 1e-4;
            let (fast, exact) = (super::exp_f32(x) as f64, (x as f64).exp());
            worst = worst.max(((fast - exact) / exact).abs());
        }
        assert!(worst < 4.0 * f32::EPSILON as f64, "worst relative error {worst:e}");
        assert!(super::exp_f32(f32::NAN).is_nan());
        assert!(super::exp_f32(-1e30) < 1e-37 && super::exp_f32(1e30).is_finite());
    }
}

//! What every kernel needs of its element type and its inputs.

use candle_core::{Layout, Result, bail};

/// The float types the kernels run on (f32 for training, f64 for exact reference tests).
pub(crate) trait Float:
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
    fn to_f64(self) -> f64;
}

macro_rules! float {
    ($t:ty, $exp:expr) => {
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
            fn to_f64(self) -> f64 {
                self as f64
            }
        }
    };
}
float!(f32, exp_f32);
float!(f64, f64::exp);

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

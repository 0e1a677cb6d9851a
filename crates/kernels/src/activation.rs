//! Rectifiers: `y = p` for `p > 0`, else `p·slope` (ReLU: slope 0, leaky ReLU: a fixed slope,
//! PReLU: a learned one). Fused into the batch-norm passes, and as a standalone op. Candle's
//! `leaky_relu` and `PReLU` are five graph nodes each (a zeros tensor, maximum, minimum, a
//! multiply and an add), every one a full tensor kept alive until the backward pass.

use crate::element::{Float, dispatch, on_fast_path};
use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

/// What follows a normalisation, computed in the same pass over memory.
#[derive(Debug, Clone, Copy)]
pub enum Activation<'a> {
    Identity,
    Relu,
    /// A fixed negative slope (0.2 in the discriminators).
    LeakyRelu(f64),
    /// PReLU with one learned slope: a one-element tensor, which gets a gradient.
    PRelu(&'a Tensor),
}

impl Activation<'_> {
    /// The fixed negative slope, or `None` for a learned one.
    pub fn fixed_slope(&self) -> Option<f64> {
        match *self {
            Self::Identity => Some(1.0),
            Self::Relu => Some(0.0),
            Self::LeakyRelu(s) => Some(s),
            Self::PRelu(_) => None,
        }
    }

    /// The activation composed from Candle's ops (the path off the CPU, and the reference).
    pub fn apply_unfused(&self, p: &Tensor) -> Result<Tensor> {
        match *self {
            Self::Identity => Ok(p.clone()),
            Self::Relu => p.relu(),
            Self::LeakyRelu(s) => p.maximum(0.0)? + (p.minimum(0.0)? * s)?,
            Self::PRelu(slope) => p.maximum(0.0)? + p.minimum(0.0)?.broadcast_mul(&slope.reshape(())?)?,
        }
    }
}

/// `p` for `p > 0`, else `p·slope`.
#[inline(always)]
pub(crate) fn rectify<T: Float>(p: T, slope: T) -> T {
    if p > T::ZERO { p } else { p * slope }
}

/// A rectifier with a fixed slope on its own, for a layer without a normalisation.
pub fn rectifier(x: &Tensor, slope: f64) -> Result<Tensor> {
    if !on_fast_path(x) {
        return Activation::LeakyRelu(slope).apply_unfused(x);
    }
    x.contiguous()?.apply_op1(Rectifier { slope })
}

#[derive(Debug, Clone, Copy)]
struct Rectifier {
    slope: f64,
}

/// The rectifier's derivative applied to an output gradient (`x` is the op's input).
#[derive(Debug, Clone, Copy)]
struct RectifierGrad {
    slope: f64,
}

const CHUNK: usize = 1 << 14;

fn rectify_all<T: Float>(x: &[T], slope: f64) -> Vec<T> {
    let s = T::from_f64(slope);
    let mut out = vec![T::ZERO; x.len()];
    out.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(|(o, x)| {
        o.iter_mut().zip(x).for_each(|(o, &v)| *o = rectify(v, s));
    });
    out
}

fn rectify_grad<T: Float>(x: &[T], g: &[T], slope: f64) -> Vec<T> {
    let s = T::from_f64(slope);
    let mut out = vec![T::ZERO; x.len()];
    out.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK).zip(g.par_chunks(CHUNK))).for_each(|(o, (x, g))| {
        o.iter_mut().zip(x.iter().zip(g)).for_each(|(o, (&v, &g))| *o = if v > T::ZERO { g } else { g * s });
    });
    out
}

impl CustomOp1 for Rectifier {
    fn name(&self) -> &'static str {
        "lodestar-rectifier"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(self.name(), l.shape().clone(), [s, l], |x| rectify_all(x, self.slope))
    }

    fn bwd(&self, x: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(x.apply_op2_no_bwd(&grad.contiguous()?, &RectifierGrad { slope: self.slope })?))
    }
}

impl candle_core::CustomOp2 for RectifierGrad {
    fn name(&self) -> &'static str {
        "lodestar-rectifier-grad"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(self.name(), l1.shape().clone(), [s1, l1, s2, l2], |x, g| rectify_grad(x, g, self.slope))
    }
}

//! Softmax over the last dimension with a fused backward: forward `y = e^(x−max) / Σ e^(x−max)`
//! in one pass per row; backward `dx = y ⊙ (g − Σ g⊙y)` in one pass per row. Candle's fused
//! `softmax_last_dim` has no backward, and the composed softmax costs five broadcast passes
//! forward and more backward.

use crate::element::{Float, contiguous, dot, on_fast_path, reduce};
use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor, bail};
use rayon::prelude::*;

/// Rows shorter than this are done in one task (rayon overhead dominates below it).
const MIN_PARALLEL_ELEMENTS: usize = 1 << 14;

/// Softmax over the last dimension, differentiable, fused on the CPU.
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    if !on_fast_path(x) {
        return candle_nn::ops::softmax(x, candle_core::D::Minus1);
    }
    x.contiguous()?.apply_op1(Softmax)
}

struct Softmax;
struct SoftmaxBackward;

fn rows_mut<T: Send>(out: &mut [T], dim: usize, f: impl Fn(usize, &mut [T]) + Sync) {
    if out.len() < MIN_PARALLEL_ELEMENTS {
        out.chunks_mut(dim).enumerate().for_each(|(i, r)| f(i, r));
    } else {
        let rows_per_task = (MIN_PARALLEL_ELEMENTS / dim).max(1);
        out.par_chunks_mut(dim * rows_per_task).enumerate().for_each(|(k, block)| {
            for (j, r) in block.chunks_mut(dim).enumerate() {
                f(k * rows_per_task + j, r)
            }
        });
    }
}

/// One row in place: `row ← e^(row − max) / Σ e^(row − max)`.
pub(crate) fn softmax_row<T: Float>(row: &mut [T]) {
    let max = reduce(row, T::NEG_INF, |m, v| if v > m { v } else { m });
    row.iter_mut().for_each(|o| *o = (*o - max).exp());
    let inv = T::ONE / reduce(row, T::ZERO, |s, v| s + v);
    row.iter_mut().for_each(|o| *o = *o * inv);
}

/// One row's backward in place: `g ← y ⊙ (g − Σ g⊙y)` for the softmax output `y`.
pub(crate) fn softmax_backward_row<T: Float>(y: &[T], g: &mut [T]) {
    let d = dot(y, g);
    g.iter_mut().zip(y).for_each(|(o, &a)| *o = a * (*o - d));
}

fn forward<T: Float>(x: &[T], dim: usize) -> Vec<T> {
    let mut out = x.to_vec();
    rows_mut(&mut out, dim, |_, row| softmax_row(row));
    out
}

fn backward<T: Float>(y: &[T], g: &[T], dim: usize) -> Vec<T> {
    let mut out = g.to_vec();
    rows_mut(&mut out, dim, |i, row| softmax_backward_row(&y[i * dim..(i + 1) * dim], row));
    out
}

impl CustomOp1 for Softmax {
    fn name(&self) -> &'static str {
        "lodestar-softmax-last-dim"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let dim = layout.dims().last().copied().unwrap_or(1).max(1);
        let out = match storage {
            CpuStorage::F32(v) => CpuStorage::F32(forward(contiguous(v, layout, self.name())?, dim)),
            CpuStorage::F64(v) => CpuStorage::F64(forward(contiguous(v, layout, self.name())?, dim)),
            s => bail!("{}: unsupported dtype {:?}", self.name(), s.dtype()),
        };
        Ok((out, layout.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(res.apply_op2_no_bwd(&grad_res.contiguous()?, &SoftmaxBackward)?))
    }
}

impl CustomOp2 for SoftmaxBackward {
    fn name(&self) -> &'static str {
        "lodestar-softmax-last-dim-backward"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        if l1.shape() != l2.shape() {
            bail!("{}: shapes {:?} and {:?} differ", self.name(), l1.shape(), l2.shape());
        }
        let dim = l1.dims().last().copied().unwrap_or(1).max(1);
        let n = self.name();
        let out = match (s1, s2) {
            (CpuStorage::F32(y), CpuStorage::F32(g)) => {
                CpuStorage::F32(backward(contiguous(y, l1, n)?, contiguous(g, l2, n)?, dim))
            }
            (CpuStorage::F64(y), CpuStorage::F64(g)) => {
                CpuStorage::F64(backward(contiguous(y, l1, n)?, contiguous(g, l2, n)?, dim))
            }
            _ => bail!("{n}: unsupported dtypes {:?}, {:?}", s1.dtype(), s2.dtype()),
        };
        Ok((out, l1.shape().clone()))
    }
}

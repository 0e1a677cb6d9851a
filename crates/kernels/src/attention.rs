//! SAGAN attention as one graph node: for each image, with queries `Q` and keys `K` (`C' × N`)
//! and values `V` (`C × N`), `out = V · softmax_rows(Qᵀ K)ᵀ` (`C × N`). Composed from Candle ops,
//! the `N × N` energies and attention (N = 1024 on a 32×32 map: 64 MB per batch of 16) were
//! graph nodes, each kept alive for the backward pass and each costing Candle's gradient
//! accumulation a zero-fill and an add. Here they live in per-thread scratch; the backward pass
//! recomputes them (one thin GEMM) and returns dQ, dK, dV:
//!
//! `dV = dOut · A`, `dA = dOutᵀ V`, `dE = A ⊙ (dA − rowsum(dA ⊙ A))`, `dQ = K dEᵀ`, `dK = Q dE`.

use crate::element::{Float, contiguous, on_fast_path};
use crate::gemm::{Mat, gemm, per_image};
use crate::softmax::{softmax_backward_row, softmax_row};
use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor, bail};

/// `v · softmax(qᵀ k)ᵀ` per image, for q, k (B, C', N) and v (B, C, N); differentiable, and
/// fused on the CPU (elsewhere it is Candle's ops).
pub fn attention(q: &Tensor, k: &Tensor, v: &Tensor) -> Result<Tensor> {
    let (b, cq, n) = q.dims3()?;
    let (bv, c, nv) = v.dims3()?;
    if k.dims3()? != (b, cq, n) || (bv, nv) != (b, n) {
        bail!("attention: q {:?}, k {:?} and v {:?} do not fit", q.dims(), k.dims(), v.dims());
    }
    if !on_fast_path(q) {
        let energy = q.transpose(1, 2)?.matmul(k)?;
        // The composed softmax: Candle's fused `softmax_last_dim` has no backward pass.
        let attn = candle_nn::ops::softmax(&energy, candle_core::D::Minus1)?;
        return v.matmul(&attn.transpose(1, 2)?);
    }
    // Queries and keys travel as one tensor (a small copy) so that the op has two arguments and
    // its backward three (query-keys, values, output gradient).
    let qk = Tensor::cat(&[q, k], 1)?.contiguous()?;
    let out = qk.apply_op2(&v.contiguous()?, Attention { cq, c, n })?;
    Ok(out)
}

/// Split of the packed `[q; k]` input: `cq` query (and key) channels, `c` value channels, `n`
/// positions.
#[derive(Debug, Clone, Copy)]
struct Attention {
    cq: usize,
    c: usize,
    n: usize,
}

/// The backward pass: (packed `[q; k]`, v, dOut) → packed `[dq; dk; dv]`.
#[derive(Debug, Clone, Copy)]
struct AttentionBackward(Attention);

impl Attention {
    /// `A = softmax_rows(Qᵀ K)` for one image into `a` (N × N).
    fn attention_matrix<T: Float>(&self, qk: &[T], a: &mut [T], threads: usize) {
        let (cq, n) = (self.cq, self.n);
        let (q, k) = qk.split_at(cq * n);
        gemm(n, n, cq, Mat::transposed(q, n), Mat::rows(k, n), a, false, threads);
        a.chunks_mut(n).for_each(softmax_row);
    }

    fn forward<T: Float>(&self, qk: &[T], v: &[T]) -> Vec<T> {
        let (cq, c, n) = (self.cq, self.c, self.n);
        let batch = v.len() / (c * n);
        let mut out = vec![T::ZERO; batch * c * n];
        per_image(&mut out, c * n, n * n, |i, o, a, threads| {
            self.attention_matrix(&qk[i * 2 * cq * n..][..2 * cq * n], &mut a[..n * n], threads);
            gemm(c, n, n, Mat::rows(&v[i * c * n..][..c * n], n), Mat::transposed(&a[..n * n], n), o, false, threads);
        });
        out
    }

    fn backward<T: Float>(&self, qk: &[T], v: &[T], d_out: &[T]) -> Vec<T> {
        let (cq, c, n) = (self.cq, self.c, self.n);
        let batch = v.len() / (c * n);
        let rows = 2 * cq + c;
        let mut out = vec![T::ZERO; batch * rows * n];
        per_image(&mut out, rows * n, 2 * n * n, |i, grads, scratch, threads| {
            let (a, da) = scratch.split_at_mut(n * n);
            let qk = &qk[i * 2 * cq * n..][..2 * cq * n];
            let (q, k) = qk.split_at(cq * n);
            let (v, d_out) = (&v[i * c * n..][..c * n], &d_out[i * c * n..][..c * n]);
            self.attention_matrix(qk, a, threads);
            let (dq, rest) = grads.split_at_mut(cq * n);
            let (dk, dv) = rest.split_at_mut(cq * n);
            gemm(c, n, n, Mat::rows(d_out, n), Mat::rows(a, n), dv, false, threads);
            gemm(n, n, c, Mat::transposed(d_out, n), Mat::rows(v, n), da, false, threads);
            // dE in place of dA, row by row.
            for (ar, dr) in a.chunks(n).zip(da.chunks_mut(n)) {
                softmax_backward_row(ar, dr);
            }
            gemm(cq, n, n, Mat::rows(k, n), Mat::transposed(da, n), dq, false, threads);
            gemm(cq, n, n, Mat::rows(q, n), Mat::rows(da, n), dk, false, threads);
        });
        out
    }
}

impl CustomOp2 for Attention {
    fn name(&self) -> &'static str {
        "lodestar-attention"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let n = self.name();
        let out = match (s1, s2) {
            (CpuStorage::F32(qk), CpuStorage::F32(v)) => {
                CpuStorage::F32(self.forward(contiguous(qk, l1, n)?, contiguous(v, l2, n)?))
            }
            (CpuStorage::F64(qk), CpuStorage::F64(v)) => {
                CpuStorage::F64(self.forward(contiguous(qk, l1, n)?, contiguous(v, l2, n)?))
            }
            _ => bail!("{n}: unsupported dtypes {:?}, {:?}", s1.dtype(), s2.dtype()),
        };
        Ok((out, Shape::from((l2.dims()[0], self.c, self.n))))
    }

    fn bwd(&self, qk: &Tensor, v: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let grads = qk.apply_op3_no_bwd(v, &grad.contiguous()?, &AttentionBackward(*self))?;
        let d_qk = grads.narrow(1, 0, 2 * self.cq)?;
        let d_v = grads.narrow(1, 2 * self.cq, self.c)?;
        Ok((Some(d_qk), Some(d_v)))
    }
}

impl CustomOp3 for AttentionBackward {
    fn name(&self) -> &'static str {
        "lodestar-attention-backward"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (n, a) = (self.name(), &self.0);
        let out = match (s1, s2, s3) {
            (CpuStorage::F32(qk), CpuStorage::F32(v), CpuStorage::F32(g)) => {
                CpuStorage::F32(a.backward(contiguous(qk, l1, n)?, contiguous(v, l2, n)?, contiguous(g, l3, n)?))
            }
            (CpuStorage::F64(qk), CpuStorage::F64(v), CpuStorage::F64(g)) => {
                CpuStorage::F64(a.backward(contiguous(qk, l1, n)?, contiguous(v, l2, n)?, contiguous(g, l3, n)?))
            }
            _ => bail!("{n}: unsupported dtypes {:?}, {:?}, {:?}", s1.dtype(), s2.dtype(), s3.dtype()),
        };
        Ok((out, Shape::from((l2.dims()[0], 2 * a.cq + a.c, a.n))))
    }
}

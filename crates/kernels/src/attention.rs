//! SAGAN attention as one graph node: for each image, with queries `Q` and keys `K` (`C' × N`)
//! and values `V` (`C × N`), `out = V · softmax_rows(Qᵀ K)ᵀ` (`C × N`). Composed from Candle ops,
//! the `N × N` energies and attention (N = 1024 on a 32×32 map: 64 MB per batch of 16) were
//! graph nodes, each kept alive for the backward pass and each costing Candle's gradient
//! accumulation a zero-fill and an add. Here they live in per-thread scratch, a block of rows
//! at a time (small enough to stay in cache); the backward pass recomputes them (one thin GEMM)
//! and returns dQ, dK, dV, accumulated over the row blocks in order:
//!
//! `dV = dOut · A`, `dA = dOutᵀ V`, `dE = A ⊙ (dA − rowsum(dA ⊙ A))`, `dQ = K dEᵀ`, `dK = Q dE`.

use crate::element::{Float, contiguous, on_fast_path};
use crate::gemm::{Mat, gemm, gemm_into, per_image};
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

/// Elements of one block of attention rows: a block's energies stay in the core's L2 cache
/// from the energy GEMM through the softmax to the GEMMs that use them (the whole `N × N`
/// matrix, 4 MB per image at N = 1024, went through L3 on each of those passes).
const ROW_BLOCK_ELEMENTS: usize = 1 << 16;

impl Attention {
    /// `(i0, rows)` for every block of attention rows.
    fn row_blocks(&self) -> impl Iterator<Item = (usize, usize)> {
        let n = self.n;
        let rows = (ROW_BLOCK_ELEMENTS / n.max(1) / 16 * 16).max(16).min(n).max(1);
        (0..n).step_by(rows).map(move |i0| (i0, rows.min(n - i0)))
    }

    /// Rows `i0..i0 + rows` of `A = softmax_rows(Qᵀ K)` for one image into `a` (rows × N).
    fn attention_rows<T: Float>(&self, q: &[T], k: &[T], (i0, rows): (usize, usize), a: &mut [T], threads: usize) {
        let n = self.n;
        // Qᵀ restricted to rows i0..: element (i, ch) = q[ch·N + i0 + i].
        let q_rows = Mat { data: &q[i0..], row_stride: 1, col_stride: n };
        gemm(rows, n, self.cq, q_rows, Mat::rows(k, n), a, false, threads);
        a.chunks_mut(n).for_each(softmax_row);
    }

    fn forward<T: Float>(&self, qk: &[T], v: &[T]) -> Vec<T> {
        let (cq, c, n) = (self.cq, self.c, self.n);
        let batch = v.len() / (c * n);
        let mut out = vec![T::ZERO; batch * c * n];
        let scratch = self.row_blocks().map(|(_, r)| r * n).max().unwrap_or(0);
        per_image(&mut out, c * n, scratch, |i, o, a, threads| {
            let (q, k) = qk[i * 2 * cq * n..][..2 * cq * n].split_at(cq * n);
            let v = &v[i * c * n..][..c * n];
            for block @ (i0, rows) in self.row_blocks() {
                let a = &mut a[..rows * n];
                self.attention_rows(q, k, block, a, threads);
                // out[:, i0..i0 + rows] = V · A_blockᵀ
                gemm_into(c, rows, n, Mat::rows(v, n), Mat::transposed(a, n), &mut o[i0..], n, false, threads);
            }
        });
        out
    }

    fn backward<T: Float>(&self, qk: &[T], v: &[T], d_out: &[T]) -> Vec<T> {
        let (cq, c, n) = (self.cq, self.c, self.n);
        let batch = v.len() / (c * n);
        let grad_rows = 2 * cq + c;
        let mut out = vec![T::ZERO; batch * grad_rows * n];
        let scratch = 2 * self.row_blocks().map(|(_, r)| r * n).max().unwrap_or(0);
        per_image(&mut out, grad_rows * n, scratch, |i, grads, scratch, threads| {
            let (q, k) = qk[i * 2 * cq * n..][..2 * cq * n].split_at(cq * n);
            let (v, d_out) = (&v[i * c * n..][..c * n], &d_out[i * c * n..][..c * n]);
            let (dq, rest) = grads.split_at_mut(cq * n);
            let (dk, dv) = rest.split_at_mut(cq * n);
            let half = scratch.len() / 2;
            let (a, da) = scratch.split_at_mut(half);
            for block @ (i0, rows) in self.row_blocks() {
                let (a, da) = (&mut a[..rows * n], &mut da[..rows * n]);
                self.attention_rows(q, k, block, a, threads);
                // Columns i0.. of dOut as a c × rows matrix, and its transpose.
                let d_out_cols = Mat { data: &d_out[i0..], row_stride: n, col_stride: 1 };
                let d_out_rows = Mat { data: &d_out[i0..], row_stride: 1, col_stride: n };
                // dV += dOut[:, block] · A_block
                gemm(c, n, rows, d_out_cols, Mat::rows(a, n), dv, i0 > 0, threads);
                // dA_block = dOut[:, block]ᵀ · V, then dE_block in its place.
                gemm(rows, n, c, d_out_rows, Mat::rows(v, n), da, false, threads);
                for (ar, dr) in a.chunks(n).zip(da.chunks_mut(n)) {
                    softmax_backward_row(ar, dr);
                }
                // dQ[:, block] = K · dE_blockᵀ;  dK += Q[:, block] · dE_block
                gemm_into(cq, rows, n, Mat::rows(k, n), Mat::transposed(da, n), &mut dq[i0..], n, false, threads);
                let q_cols = Mat { data: &q[i0..], row_stride: n, col_stride: 1 };
                gemm(cq, n, rows, q_cols, Mat::rows(da, n), dk, i0 > 0, threads);
            }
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

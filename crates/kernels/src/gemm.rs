//! The one place the kernels call the `gemm` crate (the GEMM Candle itself uses on the CPU),
//! behind a bounds-checked safe function.
#![allow(unsafe_code)]

use crate::element::Float;
use rayon::prelude::*;

/// A matrix view: `len`-checked slice plus row and column strides (in elements).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Mat<'a, T> {
    pub data: &'a [T],
    pub row_stride: usize,
    pub col_stride: usize,
}

impl<'a, T> Mat<'a, T> {
    /// A row-major `rows × cols` matrix.
    pub fn rows(data: &'a [T], cols: usize) -> Self {
        Self { data, row_stride: cols, col_stride: 1 }
    }

    /// The transpose of a row-major matrix with `cols` columns, as a view.
    pub fn transposed(data: &'a [T], cols: usize) -> Self {
        Self { data, row_stride: 1, col_stride: cols }
    }

    fn check(&self, rows: usize, cols: usize, what: &str) {
        if rows > 0 && cols > 0 {
            let last = (rows - 1) * self.row_stride + (cols - 1) * self.col_stride;
            assert!(
                last < self.data.len(),
                "gemm: {what} ({rows}×{cols}) does not fit its {} elements",
                self.data.len()
            );
        }
    }
}

/// `c ← a·b` (or `c ← c + a·b` when `accumulate`) for `a` m×k, `b` k×n and `c` a row-major m×n
/// slice. `threads > 1` splits the product across the current rayon pool.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm<T: Float>(
    m: usize,
    n: usize,
    k: usize,
    a: Mat<T>,
    b: Mat<T>,
    c: &mut [T],
    accumulate: bool,
    threads: usize,
) {
    a.check(m, k, "lhs");
    b.check(k, n, "rhs");
    assert!(c.len() >= m * n, "gemm: output ({m}×{n}) does not fit its {} elements", c.len());
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c[..m * n].fill(T::ZERO);
        }
        return;
    }
    let parallelism = if threads > 1 { gemm::Parallelism::Rayon(threads) } else { gemm::Parallelism::None };
    // SAFETY: every index the product reads or writes was checked above to lie inside its slice
    // (the largest is (rows−1)·row_stride + (cols−1)·col_stride); `c` is borrowed mutably, so it
    // aliases neither input; `gemm` supports f32 and f64, the only `Float` types.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a.col_stride as isize,
            a.row_stride as isize,
            b.data.as_ptr(),
            b.col_stride as isize,
            b.row_stride as isize,
            T::ONE,
            T::ONE,
            false,
            false,
            false,
            parallelism,
        )
    }
}

/// Runs `f(image, output chunk, scratch, gemm threads)` over a batch split into `chunk`-sized
/// outputs: images in parallel when there
/// are enough of them (each GEMM single-threaded), else one image at a time with a parallel GEMM.
/// Either way every output element is computed by one GEMM in one order: the bytes do not
/// depend on the number of threads.
pub(crate) fn per_image<T: Float>(
    out: &mut [T],
    chunk: usize,
    scratch: usize,
    f: impl Fn(usize, &mut [T], &mut Vec<T>, usize) + Sync + Send,
) {
    let threads = rayon::current_num_threads();
    let batch = out.len() / chunk.max(1);
    if batch >= threads && threads > 1 {
        out.par_chunks_mut(chunk).enumerate().for_each_init(|| vec![T::ZERO; scratch], |buf, (i, o)| f(i, o, buf, 1));
    } else {
        let mut buf = vec![T::ZERO; scratch];
        for (i, o) in out.chunks_mut(chunk).enumerate() {
            f(i, o, &mut buf, threads);
        }
    }
}

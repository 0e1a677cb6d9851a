//! The one GEMM entry point of the kernels, bounds-checked and safe. By default it is the `gemm`
//! crate (pure Rust, the GEMM Candle itself uses on the CPU). With the `onednn` feature, f32
//! products go to oneDNN's `dnnl_sgemm` (the library behind PyTorch's CPU convolutions, with
//! AVX-512 kernels; see `benches/gemm/README.md` for the measurements behind the choice), each
//! call single-threaded and parallel work split by rows, so every output element is computed
//! by one call in one order: the bytes do not depend on the number of threads.
#![allow(unsafe_code)]

use crate::element::Float;
use rayon::prelude::*;

/// A matrix view: `len`-checked slice plus row and column strides (in elements).
#[derive(Debug, Clone, Copy)]
pub struct Mat<'a, T> {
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
pub fn gemm<T: Float>(
    m: usize,
    n: usize,
    k: usize,
    a: Mat<T>,
    b: Mat<T>,
    c: &mut [T],
    accumulate: bool,
    threads: usize,
) {
    gemm_into(m, n, k, a, b, c, n, accumulate, threads)
}

/// [`gemm`] into an m×n block of a row-major matrix whose rows are `c_stride` apart (`c` starts
/// at the block's first element).
#[allow(clippy::too_many_arguments)]
pub fn gemm_into<T: Float>(
    m: usize,
    n: usize,
    k: usize,
    a: Mat<T>,
    b: Mat<T>,
    c: &mut [T],
    c_stride: usize,
    accumulate: bool,
    threads: usize,
) {
    a.check(m, k, "lhs");
    b.check(k, n, "rhs");
    if m == 0 || n == 0 {
        return;
    }
    assert!(n <= c_stride, "gemm: output rows of {n} overlap at stride {c_stride}");
    let c_len = (m - 1) * c_stride + n;
    assert!(c.len() >= c_len, "gemm: output ({m}×{n}, stride {c_stride}) does not fit its {} elements", c.len());
    let c = &mut c[..c_len];
    if k == 0 {
        if !accumulate {
            c.chunks_mut(c_stride).for_each(|row| row[..n].fill(T::ZERO));
        }
        return;
    }
    #[cfg(feature = "onednn")]
    if let (Some(a32), Some(b32)) = (T::as_f32(a.data), T::as_f32(b.data)) {
        let a32 = Mat { data: a32, row_stride: a.row_stride, col_stride: a.col_stride };
        let b32 = Mat { data: b32, row_stride: b.row_stride, col_stride: b.col_stride };
        if onednn::supports(&a32)
            && onednn::supports(&b32)
            && let Some(c32) = T::as_f32_mut(c)
        {
            onednn::gemm_rows(m, n, k, a32, b32, c32, c_stride, accumulate, threads);
            return;
        }
    }
    let parallelism = if threads > 1 { gemm::Parallelism::Rayon(threads) } else { gemm::Parallelism::None };
    // SAFETY: every index the product reads or writes was checked above to lie inside its slice
    // (the largest is (rows−1)·row_stride + (cols−1)·col_stride, for `c` (m−1)·c_stride + n − 1,
    // the length it was cut to); `c` is borrowed mutably, so it
    // aliases neither input; `gemm` supports f32 and f64, the only `Float` types.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            c_stride as isize,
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
        // At most one split (so one scratch buffer, zero-filled once) per thread.
        let per_thread = batch.div_ceil(threads);
        out.par_chunks_mut(chunk)
            .enumerate()
            .with_min_len(per_thread)
            .for_each_init(|| vec![T::ZERO; scratch], |buf, (i, o)| f(i, o, buf, 1));
    } else {
        let mut buf = vec![T::ZERO; scratch];
        for (i, o) in out.chunks_mut(chunk).enumerate() {
            f(i, o, &mut buf, threads);
        }
    }
}

#[cfg(feature = "onednn")]
mod onednn {
    use super::Mat;
    use rayon::prelude::*;

    #[link(name = "dnnl")]
    unsafe extern "C" {
        #[allow(clippy::too_many_arguments)]
        fn dnnl_sgemm(
            transa: std::ffi::c_char,
            transb: std::ffi::c_char,
            m: i64,
            n: i64,
            k: i64,
            alpha: f32,
            a: *const f32,
            lda: i64,
            b: *const f32,
            ldb: i64,
            beta: f32,
            c: *mut f32,
            ldc: i64,
        ) -> i32;
    }

    // Debian's oneDNN runs on OpenMP: each calling thread asks for a team of one.
    #[link(name = "gomp")]
    unsafe extern "C" {
        fn omp_set_num_threads(n: i32);
    }

    /// oneDNN takes row-major matrices or their transposes: one stride must be 1.
    pub(super) fn supports(m: &Mat<f32>) -> bool {
        m.col_stride == 1 || m.row_stride == 1
    }

    /// oneDNN's transpose flag and leading dimension for a `rows × cols` view. A degenerate view
    /// (one row or one column) may carry any stride there; oneDNN still wants ld ≥ its width.
    fn op(m: &Mat<f32>, rows: usize, cols: usize) -> (std::ffi::c_char, i64) {
        if m.col_stride == 1 {
            (b'N' as _, m.row_stride.max(cols).max(1) as i64)
        } else {
            (b'T' as _, m.col_stride.max(rows).max(1) as i64)
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn sgemm(m: usize, n: usize, k: usize, a: Mat<f32>, b: Mat<f32>, c: &mut [f32], ldc: usize, accumulate: bool) {
        let ((ta, lda), (tb, ldb)) = (op(&a, m, k), op(&b, k, n));
        // SAFETY: the caller checked that `a`, `b` and `c` hold every element the product
        // touches (rows·row_stride + cols·col_stride bounds, and (m−1)·ldc + n for `c`); `c` is an
        // exclusive borrow; oneDNN reads and writes nothing else.
        let status = unsafe {
            omp_set_num_threads(1);
            dnnl_sgemm(
                ta,
                tb,
                m as i64,
                n as i64,
                k as i64,
                1.0,
                a.data.as_ptr(),
                lda,
                b.data.as_ptr(),
                ldb,
                if accumulate { 1.0 } else { 0.0 },
                c.as_mut_ptr(),
                ldc as i64,
            )
        };
        assert_eq!(status, 0, "dnnl_sgemm failed ({status}) on {m}×{n}×{k}");
    }

    /// Splits the product by rows of `c` across `threads` rayon tasks.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn gemm_rows(
        m: usize,
        n: usize,
        k: usize,
        a: Mat<f32>,
        b: Mat<f32>,
        c: &mut [f32],
        ldc: usize,
        accumulate: bool,
        threads: usize,
    ) {
        let block = m.div_ceil(threads.max(1)).max(1);
        if block >= m {
            return sgemm(m, n, k, a, b, c, ldc, accumulate);
        }
        // `c` is cut to (m−1)·ldc + n: every chunk but the last is `block` whole rows.
        c.par_chunks_mut(block * ldc).enumerate().for_each(|(i, c)| {
            let rows = (c.len() + ldc - n) / ldc;
            let a = Mat { data: &a.data[i * block * a.row_stride..], ..a };
            sgemm(rows, n, k, a, b, c, ldc, accumulate);
        });
    }
}

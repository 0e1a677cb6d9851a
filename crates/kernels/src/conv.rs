//! 2-D convolution and transposed convolution, each one graph node, on im2col/col2im plus the
//! GEMM. Per image, with `W` the weight as an `M × K` matrix and `cols(x)` the `K × L` patch
//! matrix of an image (`K` = channels·k², `L` = kernel positions):
//!
//! * forward:     `y = W · cols(x) + bias`                 (a convolution, NCHW out directly)
//! * adjoint:     `x = col2im(Wᵀ · y) + bias`               (a transposed convolution)
//! * weight grad: `∂W = Σ_images ∂y · cols(x)ᵀ`
//!
//! A convolution's input gradient is the adjoint of its output gradient and vice versa, so two
//! ops and one weight-gradient op cover both layers, forward and backward. A gradient is only
//! computed for an argument the graph tracks (never for plain input data), the patch matrix is
//! rebuilt in the backward pass rather than kept alive between passes, and the bias is added in
//! the op, so no broadcast, permute or copy node appears in the graph. Candle's own CPU backward
//! runs a direct transposed-convolution loop and computes every input gradient.

use crate::activation::{Activation, rectify};
use crate::element::{Float, contiguous, on_fast_path};
use crate::gemm::{Mat, gemm, gemm_into, per_image};
use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor, bail};

mod winograd;

/// The geometry of a square-kernel convolution over an image: `channels × height × width` in,
/// a `grid_h × grid_w` grid of kernel positions out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Geometry {
    channels: usize,
    height: usize,
    width: usize,
    kernel: usize,
    stride: usize,
    padding: usize,
    grid_h: usize,
    grid_w: usize,
}

impl Geometry {
    fn new(channels: usize, height: usize, width: usize, kernel: usize, stride: usize, padding: usize) -> Result<Self> {
        let span = |n: usize| (n + 2 * padding).checked_sub(kernel).map(|d| d / stride + 1);
        match (span(height), span(width)) {
            (Some(grid_h), Some(grid_w)) if stride > 0 && kernel > 0 => {
                Ok(Self { channels, height, width, kernel, stride, padding, grid_h, grid_w })
            }
            _ => bail!(
                "conv: kernel {kernel} (stride {stride}, padding {padding}) does not fit a {height}×{width} image"
            ),
        }
    }

    /// Rows of the patch matrix: `channels · kernel²`.
    fn k(&self) -> usize {
        self.channels * self.kernel * self.kernel
    }

    /// Columns of the patch matrix: kernel positions.
    fn positions(&self) -> usize {
        self.grid_h * self.grid_w
    }

    fn image(&self) -> usize {
        self.channels * self.height * self.width
    }

    /// A stride-1 kernel whose grid of positions is the image itself (`k = 2·padding + 1`).
    fn is_same_size(&self) -> bool {
        self.stride == 1 && self.kernel == 2 * self.padding + 1
    }

    /// A 1×1, stride-1, unpadded kernel: the image is its own patch matrix.
    fn is_pointwise(&self) -> bool {
        self.kernel == 1 && self.stride == 1 && self.padding == 0
    }

    /// The image coordinate a kernel tap reads, if inside the image.
    #[inline]
    fn source(&self, grid: usize, tap: usize, extent: usize) -> Option<usize> {
        (grid * self.stride + tap).checked_sub(self.padding).filter(|&v| v < extent)
    }

    /// The grid columns `lo..hi` whose tap `kx` lands inside the image, clipped to `gx0..gx1`:
    /// column `gx` reads image column `gx·stride + kx − padding`.
    #[inline]
    fn inside(&self, kx: usize, gx0: usize, gx1: usize) -> (usize, usize) {
        let s = self.stride;
        let lo = self.padding.saturating_sub(kx).div_ceil(s).clamp(gx0, gx1);
        let hi = (self.width + self.padding).saturating_sub(kx).div_ceil(s).clamp(lo, gx1);
        (lo, hi)
    }

    /// Calls `f(row, c, kx, iy, gx0, gx1, at)` for every patch-matrix row `row` = (c, ky, kx) and
    /// every grid row segment `gx0..gx1` of the positions `l0..l0 + n` whose tap reads image row
    /// `iy` (`None`: a padding row), where `at` is the segment's first column within the block.
    #[inline]
    fn for_each_segment(
        &self,
        l0: usize,
        n: usize,
        mut f: impl FnMut(usize, usize, usize, Option<usize>, usize, usize, usize),
    ) {
        let (k, gw) = (self.kernel, self.grid_w);
        let rows = (l0 / gw)..(l0 + n).div_ceil(gw);
        for c in 0..self.channels {
            for ky in 0..k {
                for kx in 0..k {
                    let row = (c * k + ky) * k + kx;
                    for gy in rows.clone() {
                        let iy = self.source(gy, ky, self.height);
                        let gx0 = l0.saturating_sub(gy * gw);
                        let gx1 = (l0 + n - gy * gw).min(gw);
                        f(row, c, kx, iy, gx0, gx1, gy * gw + gx0 - l0);
                    }
                }
            }
        }
    }
}

/// Columns `l0..l0 + n` of one image's `K × L` patch matrix, as a `K × n` matrix in `cols`.
/// Every element is written once (padding as zeros), with no fill pass first.
fn im2col<T: Float>(image: &[T], g: &Geometry, l0: usize, n: usize, cols: &mut [T]) {
    if g.is_same_size() {
        return im2col_same_size(image, g, l0, n, cols);
    }
    let plane = g.height * g.width;
    let cols = &mut cols[..g.k() * n];
    g.for_each_segment(l0, n, |row, c, kx, iy, gx0, gx1, at| {
        let dst = &mut cols[row * n + at..][..gx1 - gx0];
        let Some(iy) = iy else {
            dst.fill(T::ZERO);
            return;
        };
        let line = &image[c * plane + iy * g.width..][..g.width];
        let (lo, hi) = g.inside(kx, gx0, gx1);
        dst[..lo - gx0].fill(T::ZERO);
        dst[hi - gx0..].fill(T::ZERO);
        if lo == hi {
            return;
        }
        let (first, inner) = (lo * g.stride + kx - g.padding, &mut dst[lo - gx0..hi - gx0]);
        if g.stride == 1 {
            inner.copy_from_slice(&line[first..][..hi - lo]);
        } else {
            inner.iter_mut().zip(line[first..].iter().step_by(g.stride)).for_each(|(d, &v)| *d = v);
        }
    });
}

/// `im2col` for a stride-1 kernel whose grid is the image (`k = 2·padding + 1`, the 3×3 "same"
/// convolution). Then tap (ky, kx) of position `l` reads plane element `l + (ky − p)·W + (kx − p)`,
/// so each patch row is one contiguous run of the plane, copied at once, with zeros where it
/// leaves the plane (top and bottom padding) and on the columns where it wraps across a row edge
/// (left and right padding). The general path copies one grid row at a time.
fn im2col_same_size<T: Float>(image: &[T], g: &Geometry, l0: usize, n: usize, cols: &mut [T]) {
    let (w, p, k) = (g.width, g.padding, g.kernel);
    let plane = g.height * w;
    let cols = &mut cols[..g.k() * n];
    let rows = (l0 / w)..(l0 + n).div_ceil(w);
    for (c, image) in image.chunks_exact(plane).enumerate() {
        for ky in 0..k {
            for kx in 0..k {
                let dst = &mut cols[((c * k + ky) * k + kx) * n..][..n];
                // Plane index read by position l: l + shift, with shift = (ky − p)·W + kx − p.
                let (ahead, behind) = (ky * w + kx, p * w + p);
                // Positions l0 + i read in-plane for a ≤ i < b.
                let a = (behind.saturating_sub(ahead)).saturating_sub(l0).min(n);
                let b = (plane + behind).saturating_sub(ahead).saturating_sub(l0).clamp(a, n);
                dst[..a].fill(T::ZERO);
                dst[b..].fill(T::ZERO);
                if a < b {
                    let from = l0 + a + ahead - behind;
                    dst[a..b].copy_from_slice(&image[from..from + (b - a)]);
                }
                // Columns whose tap falls left (kx < p) or right (kx > p) of the image wrapped
                // onto the neighbouring row: zeros.
                let wrapped = if kx < p { 0..p - kx } else { w - (kx - p)..w };
                for gy in rows.clone() {
                    let lo = (gy * w + wrapped.start).max(l0);
                    let hi = (gy * w + wrapped.end).min(l0 + n);
                    if lo < hi {
                        dst[lo - l0..hi - l0].fill(T::ZERO);
                    }
                }
            }
        }
    }
}

/// The adjoint of `im2col`: a `K × n` block of patch-matrix columns `l0..l0 + n` added into
/// one image (C × H × W).
fn col2im<T: Float>(cols: &[T], g: &Geometry, l0: usize, n: usize, image: &mut [T]) {
    let plane = g.height * g.width;
    g.for_each_segment(l0, n, |row, c, kx, iy, gx0, gx1, at| {
        let Some(iy) = iy else { return };
        let line = &mut image[c * plane + iy * g.width..][..g.width];
        let src = &cols[row * n + at..][..gx1 - gx0];
        let (lo, hi) = g.inside(kx, gx0, gx1);
        if lo == hi {
            return;
        }
        let (first, inner) = (lo * g.stride + kx - g.padding, &src[lo - gx0..hi - gx0]);
        line[first..].iter_mut().step_by(g.stride).zip(inner).for_each(|(d, &v)| *d += v);
    });
}

/// Patch-matrix elements per block: a block of positions is built, used and overwritten while
/// it is in the core's L2 cache (a whole image's patch matrix, up to tens of MB, was not; the
/// `paper` step went 19.8 s → 17.5 s).
const BLOCK_ELEMENTS: usize = 1 << 17;

impl Geometry {
    /// Positions per block: as many as fit `BLOCK_ELEMENTS`, at least 128 (GEMM width), in
    /// multiples of 64 (the micro-kernel's height): the `gemm` crate reads such a block of a
    /// narrow layer's patches in place, where any other size made it repack them on every call.
    fn block(&self) -> usize {
        ((BLOCK_ELEMENTS / self.k().max(1)) / 64 * 64).max(128).min(self.positions()).max(1)
    }

    /// Scratch elements for one block of the patch matrix (none for a pointwise kernel).
    fn scratch(&self) -> usize {
        if self.is_pointwise() { 0 } else { self.k() * self.block() }
    }

    /// `(l0, n)` for every block of positions.
    fn blocks(&self) -> impl Iterator<Item = (usize, usize)> {
        let (l, nb) = (self.positions(), self.block());
        (0..l).step_by(nb).map(move |l0| (l0, nb.min(l - l0)))
    }
}

/// Per-channel `y = rectify(y·scale + shift)` run in a convolution's bias pass, for inference: a
/// batch norm with its running statistics and the rectifier after it (see `conv2d_infer`). The
/// bias is folded into `shift` there, and a residual may be added after the rectifier.
#[derive(Debug, Clone, PartialEq)]
pub struct Epilogue {
    pub scale: Vec<f64>,
    pub shift: Vec<f64>,
    /// The rectifier's negative slope: 1 none, 0 ReLU.
    pub slope: f64,
}

impl Epilogue {
    /// A rectifier alone over `channels` channels.
    pub fn rectifier(channels: usize, slope: f64) -> Self {
        Self { scale: vec![1.0; channels], shift: vec![0.0; channels], slope }
    }
}

/// What a convolution does to its output after the GEMM: add a bias (training), or run an
/// epilogue (inference; the bias folded into it) and then add a residual if there is one.
#[derive(Debug, Clone, Copy)]
enum Tail<'a, T> {
    Bias(Option<&'a [T]>),
    Epilogue(&'a Epilogue, Option<&'a [T]>),
}

impl<'a, T> Tail<'a, T> {
    /// This tail for image `i` of a batch whose outputs are `len` elements each.
    fn image(self, i: usize, len: usize) -> Self {
        match self {
            Self::Epilogue(e, Some(r)) => Self::Epilogue(e, Some(&r[i * len..][..len])),
            other => other,
        }
    }
}

/// Applies the tail to one image's output, a `plane`-sized plane per channel.
fn finish<T: Float>(out: &mut [T], tail: Tail<T>, plane: usize) {
    match tail {
        Tail::Epilogue(e, residual) => {
            let s = T::from_f64(e.slope);
            for (c, row) in out.chunks_mut(plane).enumerate() {
                let (a, t) = (T::from_f64(e.scale[c]), T::from_f64(e.shift[c]));
                match residual {
                    Some(r) => {
                        let r = &r[c * plane..][..plane];
                        row.iter_mut().zip(r).for_each(|(v, &r)| *v = rectify(*v * a + t, s) + r);
                    }
                    None => row.iter_mut().for_each(|v| *v = rectify(*v * a + t, s)),
                }
            }
        }
        Tail::Bias(bias) => {
            if let Some(bias) = bias {
                for (row, &b) in out.chunks_mut(plane).zip(bias) {
                    row.iter_mut().for_each(|v| *v += b);
                }
            }
        }
    }
}

/// Columns `l0..l0 + n` of an `rows × l` row-major matrix, as a view.
fn columns<T>(data: &[T], l: usize, l0: usize) -> Mat<'_, T> {
    Mat { data: &data[l0..], row_stride: l, col_stride: 1 }
}

/// `y_b = tail(W · cols(x_b))` for every image: (B, C, H, W) → (B, M, grid_h, grid_w).
fn forward<T: Float>(x: &[T], w: &[T], tail: Tail<T>, g: &Geometry, m: usize) -> Vec<T> {
    let (k, l) = (g.k(), g.positions());
    let batch = x.len() / g.image();
    let mut out = vec![T::ZERO; batch * m * l];
    per_image(&mut out, m * l, g.scratch(), |i, y, cols, threads| {
        let image = &x[i * g.image()..][..g.image()];
        for (l0, n) in g.blocks() {
            let patches = if g.is_pointwise() {
                columns(image, l, l0)
            } else {
                im2col(image, g, l0, n, cols);
                Mat::rows(&cols[..k * n], n)
            };
            gemm_into(m, n, k, Mat::rows(w, k), patches, &mut y[l0..], l, false, threads);
        }
        finish(y, tail.image(i, m * l), l);
    });
    out
}

/// `x_b = tail(col2im(Wᵀ · y_b))` for every image: (B, M, grid_h, grid_w) → (B, C, H, W).
fn adjoint<T: Float>(y: &[T], w: &[T], tail: Tail<T>, g: &Geometry, m: usize) -> Vec<T> {
    let (k, l) = (g.k(), g.positions());
    let batch = y.len() / (m * l);
    let mut out = vec![T::ZERO; batch * g.image()];
    per_image(&mut out, g.image(), g.scratch(), |i, x, cols, threads| {
        let rows = &y[i * m * l..][..m * l];
        if g.is_pointwise() {
            gemm(k, l, m, Mat::transposed(w, k), Mat::rows(rows, l), x, false, threads);
        } else {
            for (l0, n) in g.blocks() {
                gemm(k, n, m, Mat::transposed(w, k), columns(rows, l, l0), cols, false, threads);
                col2im(cols, g, l0, n, x);
            }
        }
        finish(x, tail.image(i, g.image()), g.height * g.width);
    });
    out
}

/// `∂W = Σ_b dy_b · cols(x_b)ᵀ`, an `M × K` matrix. Each image's product is its own, and they
/// are summed in image order, so the result does not depend on the number of threads.
fn weight_grad<T: Float>(dy: &[T], x: &[T], g: &Geometry, m: usize) -> Vec<T> {
    let (k, l) = (g.k(), g.positions());
    let batch = x.len() / g.image();
    let mut partial = vec![T::ZERO; batch * m * k];
    per_image(&mut partial, m * k, g.scratch(), |i, dw, cols, threads| {
        let image = &x[i * g.image()..][..g.image()];
        let rows = &dy[i * m * l..][..m * l];
        for (l0, n) in g.blocks() {
            let patches_t = if g.is_pointwise() {
                Mat { data: &image[l0..], row_stride: 1, col_stride: l }
            } else {
                im2col(image, g, l0, n, cols);
                Mat::transposed(&cols[..k * n], n)
            };
            gemm(m, k, n, columns(rows, l, l0), patches_t, dw, l0 > 0, threads);
        }
    });
    let (first, rest) = partial.split_at_mut(m * k);
    for other in rest.chunks(m * k) {
        first.iter_mut().zip(other).for_each(|(a, &b)| *a += b);
    }
    partial.truncate(m * k);
    partial
}

/// Which of the two products an op computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Direction {
    /// A convolution: image → grid.
    Forward,
    /// A transposed convolution: grid → image.
    Adjoint,
}

/// `Forward` or `Adjoint` over (input, weight as `M × K`) and an optional third argument: the
/// bias, or for inference (with an epilogue, which then holds the bias, and no backward pass) a
/// residual added to the output.
#[derive(Debug, Clone)]
struct ConvOp {
    geometry: Geometry,
    /// Rows of the weight matrix (output channels of a convolution, input channels of a
    /// transposed one).
    m: usize,
    direction: Direction,
    epilogue: Option<Epilogue>,
}

/// The weight gradient of a `ConvOp`, shaped like its weight.
#[derive(Debug, Clone)]
struct WeightGradOp {
    geometry: Geometry,
    m: usize,
    weight_shape: Shape,
}

impl ConvOp {
    fn out_shape(&self, batch: usize) -> Shape {
        let g = &self.geometry;
        match self.direction {
            Direction::Forward => Shape::from((batch, self.m, g.grid_h, g.grid_w)),
            Direction::Adjoint => Shape::from((batch, g.channels, g.height, g.width)),
        }
    }

    fn run<T: Float>(&self, input: &[T], w: &[T], third: Option<&[T]>) -> Vec<T> {
        let tail = match &self.epilogue {
            Some(e) => Tail::Epilogue(e, third),
            None => Tail::Bias(third),
        };
        match self.direction {
            // Inference's 3×3 layers by Winograd's F(2×2, 3×3); training stays on im2col.
            Direction::Forward if self.epilogue.is_some() && winograd::applies(&self.geometry) => {
                winograd::forward(input, w, tail, &self.geometry, self.m)
            }
            Direction::Forward => forward(input, w, tail, &self.geometry, self.m),
            Direction::Adjoint => adjoint(input, w, tail, &self.geometry, self.m),
        }
    }

    fn cpu(
        &self,
        name: &str,
        (s1, l1): (&CpuStorage, &Layout),
        (s2, l2): (&CpuStorage, &Layout),
        third: Option<(&CpuStorage, &Layout)>,
    ) -> Result<(CpuStorage, Shape)> {
        let batch = l1.dims()[0];
        let what = if self.epilogue.is_some() { "residual" } else { "bias" };
        let out = match (s1, s2) {
            (CpuStorage::F32(x), CpuStorage::F32(w)) => {
                let b = match third {
                    Some((CpuStorage::F32(b), lb)) => Some(contiguous(b, lb, name)?),
                    Some((s, _)) => bail!("{name}: {what} dtype {:?} differs from f32", s.dtype()),
                    None => None,
                };
                CpuStorage::F32(self.run(contiguous(x, l1, name)?, contiguous(w, l2, name)?, b))
            }
            (CpuStorage::F64(x), CpuStorage::F64(w)) => {
                let b = match third {
                    Some((CpuStorage::F64(b), lb)) => Some(contiguous(b, lb, name)?),
                    Some((s, _)) => bail!("{name}: {what} dtype {:?} differs from f64", s.dtype()),
                    None => None,
                };
                CpuStorage::F64(self.run(contiguous(x, l1, name)?, contiguous(w, l2, name)?, b))
            }
            _ => bail!("{name}: unsupported dtypes {:?}, {:?}", s1.dtype(), s2.dtype()),
        };
        Ok((out, self.out_shape(batch)))
    }

    /// Gradients of (input, weight) for an output gradient, each only if the graph tracks it.
    fn grads(&self, input: &Tensor, w: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        if self.epilogue.is_some() {
            bail!("{}: an inference convolution (with an epilogue) has no backward pass", CustomOp2::name(self));
        }
        let dual = ConvOp {
            direction: match self.direction {
                Direction::Forward => Direction::Adjoint,
                Direction::Adjoint => Direction::Forward,
            },
            ..self.clone()
        };
        let d_input = match input.track_op() {
            true => Some(grad.apply_op2_no_bwd(w, &dual)?),
            false => None,
        };
        let d_weight = match w.track_op() {
            true => {
                let wg = WeightGradOp { geometry: self.geometry, m: self.m, weight_shape: w.shape().clone() };
                Some(match self.direction {
                    // ∂W = ∂y · cols(x)ᵀ
                    Direction::Forward => grad.apply_op2_no_bwd(input, &wg)?,
                    // x_out = col2im(Wᵀ·y): ∂W = y · cols(∂x_out)ᵀ
                    Direction::Adjoint => input.apply_op2_no_bwd(&grad, &wg)?,
                })
            }
            false => None,
        };
        Ok((d_input, d_weight))
    }

    /// The bias gradient: the output gradient summed over images and positions.
    fn bias_grad(grad: &Tensor) -> Result<Tensor> {
        crate::batch_norm::channel_sum(grad)
    }
}

impl CustomOp2 for ConvOp {
    fn name(&self) -> &'static str {
        match self.direction {
            Direction::Forward => "lodestar-conv2d",
            Direction::Adjoint => "lodestar-conv-transpose2d",
        }
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        self.cpu(CustomOp2::name(self), (s1, l1), (s2, l2), None)
    }

    fn bwd(&self, a: &Tensor, w: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        self.grads(a, w, grad)
    }
}

impl CustomOp3 for ConvOp {
    fn name(&self) -> &'static str {
        CustomOp2::name(self)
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
        self.cpu(CustomOp2::name(self), (s1, l1), (s2, l2), Some((s3, l3)))
    }

    fn bwd(
        &self,
        a: &Tensor,
        w: &Tensor,
        bias: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (d_input, d_weight) = self.grads(a, w, grad)?;
        let d_bias = if bias.track_op() { Some(Self::bias_grad(grad)?) } else { None };
        Ok((d_input, d_weight, d_bias))
    }
}

impl CustomOp2 for WeightGradOp {
    fn name(&self) -> &'static str {
        "lodestar-conv-weight-grad"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let (n, g) = (self.name(), &self.geometry);
        let out = match (s1, s2) {
            (CpuStorage::F32(dy), CpuStorage::F32(x)) => {
                CpuStorage::F32(weight_grad(contiguous(dy, l1, n)?, contiguous(x, l2, n)?, g, self.m))
            }
            (CpuStorage::F64(dy), CpuStorage::F64(x)) => {
                CpuStorage::F64(weight_grad(contiguous(dy, l1, n)?, contiguous(x, l2, n)?, g, self.m))
            }
            _ => bail!("{n}: unsupported dtypes {:?}, {:?}", s1.dtype(), s2.dtype()),
        };
        Ok((out, self.weight_shape.clone()))
    }
}

/// Runs the op; `third` is its bias, or with an epilogue its residual.
fn apply(op: ConvOp, x: &Tensor, w: &Tensor, third: Option<&Tensor>) -> Result<Tensor> {
    let (x, w) = (x.contiguous()?, w.contiguous()?);
    match (third, op.epilogue.is_some()) {
        (Some(b), false) => x.apply_op3(&w, &b.contiguous()?, op),
        (None, false) => x.apply_op2(&w, op),
        (Some(b), true) => x.apply_op3_no_bwd(&w, &b.contiguous()?, &op),
        (None, true) => x.apply_op2_no_bwd(&w, &op),
    }
}

/// The epilogue composed from Candle's ops (off the CPU).
fn epilogue_unfused(y: &Tensor, e: &Epilogue) -> Result<Tensor> {
    let c = e.scale.len();
    let per_channel = |v: &[f64]| Tensor::new(v, y.device())?.to_dtype(y.dtype())?.reshape((1, c, 1, 1));
    let p = y.broadcast_mul(&per_channel(&e.scale)?)?.broadcast_add(&per_channel(&e.shift)?)?;
    Activation::LeakyRelu(e.slope).apply_unfused(&p)
}

/// What an inference convolution does after the product: an epilogue, then a residual added.
#[derive(Debug, Clone, Copy)]
struct Inference<'a> {
    epilogue: &'a Epilogue,
    residual: Option<&'a Tensor>,
}

impl Inference<'_> {
    fn check(infer: Option<&Self>, channels: usize) -> Result<()> {
        let Some(e) = infer.map(|i| i.epilogue) else { return Ok(()) };
        if e.scale.len() != channels || e.shift.len() != channels {
            bail!(
                "conv epilogue: {} scales and {} shifts for {channels} output channels",
                e.scale.len(),
                e.shift.len()
            );
        }
        Ok(())
    }
}

/// Candle's convolution output `y` off the CPU: plus the bias, then the inference tail if any.
fn finish_unfused(y: Tensor, bias: Option<&Tensor>, infer: Option<Inference>) -> Result<Tensor> {
    let y = match bias {
        Some(bias) => y.broadcast_add(&bias.reshape((1, (), 1, 1))?)?,
        None => y,
    };
    let Some(infer) = infer else { return Ok(y) };
    let y = epilogue_unfused(&y.detach(), infer.epilogue)?;
    match infer.residual {
        Some(r) => y + r.detach(),
        None => Ok(y),
    }
}

impl Epilogue {
    /// This epilogue applied to `conv + bias`, as one on `conv`: the bias folded into the shift.
    fn with_bias(&self, bias: Option<&Tensor>) -> Result<Self> {
        let Some(bias) = bias else { return Ok(self.clone()) };
        let bias = bias.flatten_all()?.to_dtype(candle_core::DType::F64)?.to_vec1::<f64>()?;
        if bias.len() != self.shift.len() {
            bail!("conv epilogue: {} shifts for a bias of {}", self.shift.len(), bias.len());
        }
        let shift = self.shift.iter().zip(&self.scale).zip(&bias).map(|((t, a), b)| t + a * b).collect();
        Ok(Self { scale: self.scale.clone(), shift, slope: self.slope })
    }
}

/// Runs `op` on the CPU kernels: with its bias (training), or as an inference convolution.
fn run(mut op: ConvOp, x: &Tensor, w: &Tensor, bias: Option<&Tensor>, infer: Option<Inference>) -> Result<Tensor> {
    let Some(infer) = infer else { return apply(op, x, w, bias) };
    if let Some(r) = infer.residual {
        let expected = op.out_shape(x.dims()[0]);
        if r.shape() != &expected || r.dtype() != x.dtype() {
            bail!("conv residual: {:?} {:?}, expected the output's {expected:?} {:?}", r.dims(), r.dtype(), x.dtype());
        }
    }
    op.epilogue = Some(infer.epilogue.with_bias(bias)?);
    apply(op, x, w, infer.residual)
}

/// Inference: `rectify((conv2d(x, w) + bias)·scale + shift) + residual` per output channel in
/// one pass after the product, with no backward pass (the result tracks no gradient).
pub fn conv2d_infer(
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    stride: usize,
    padding: usize,
    epilogue: &Epilogue,
    residual: Option<&Tensor>,
) -> Result<Tensor> {
    conv2d_with(x, w, bias, stride, padding, Some(Inference { epilogue, residual }))
}

/// Inference: `rectify((conv_transpose2d(x, w) + bias)·scale + shift) + residual`, as
/// `conv2d_infer`.
pub fn conv_transpose2d_infer(
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    stride: usize,
    padding: usize,
    epilogue: &Epilogue,
    residual: Option<&Tensor>,
) -> Result<Tensor> {
    conv_transpose2d_with(x, w, bias, stride, padding, Some(Inference { epilogue, residual }))
}

/// `conv2d(x, w) + bias` for x (B, Cin, H, W), w (Cout, Cin, k, k), square kernel, dilation 1.
pub fn conv2d(x: &Tensor, w: &Tensor, bias: Option<&Tensor>, stride: usize, padding: usize) -> Result<Tensor> {
    conv2d_with(x, w, bias, stride, padding, None)
}

fn conv2d_with(
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    stride: usize,
    padding: usize,
    infer: Option<Inference>,
) -> Result<Tensor> {
    let (cout, cin, k, k2) = w.dims4()?;
    let (_, c, h, wd) = x.dims4()?;
    if k != k2 || c != cin {
        bail!("conv2d: weight {:?} does not fit input {:?}", w.dims(), x.dims());
    }
    Inference::check(infer.as_ref(), cout)?;
    if !on_fast_path(x) {
        return finish_unfused(x.conv2d(w, padding, stride, 1, 1)?, bias, infer);
    }
    let geometry = Geometry::new(c, h, wd, k, stride, padding)?;
    run(ConvOp { geometry, m: cout, direction: Direction::Forward, epilogue: None }, x, w, bias, infer)
}

/// `conv_transpose2d(x, w) + bias` for x (B, Cin, H, W), w (Cin, Cout, k, k), no output padding.
pub fn conv_transpose2d(
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    stride: usize,
    padding: usize,
) -> Result<Tensor> {
    conv_transpose2d_with(x, w, bias, stride, padding, None)
}

fn conv_transpose2d_with(
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    stride: usize,
    padding: usize,
    infer: Option<Inference>,
) -> Result<Tensor> {
    let (cin, cout, k, k2) = w.dims4()?;
    let (_, c, h, wd) = x.dims4()?;
    if k != k2 || c != cin {
        bail!("conv_transpose2d: weight {:?} does not fit input {:?}", w.dims(), x.dims());
    }
    Inference::check(infer.as_ref(), cout)?;
    if !on_fast_path(x) {
        return finish_unfused(x.conv_transpose2d(w, padding, 0, stride, 1)?, bias, infer);
    }
    let out_h = ((h - 1) * stride + k).checked_sub(2 * padding);
    let out_w = ((wd - 1) * stride + k).checked_sub(2 * padding);
    let (Some(out_h), Some(out_w)) = (out_h, out_w) else {
        bail!("conv_transpose2d: padding {padding} exceeds the output of a {h}×{wd} input");
    };
    let geometry = Geometry::new(cout, out_h, out_w, k, stride, padding)?;
    if (geometry.grid_h, geometry.grid_w) != (h, wd) {
        bail!("conv_transpose2d: stride {stride} padding {padding} kernel {k} gives no exact adjoint for {h}×{wd}");
    }
    run(ConvOp { geometry, m: cin, direction: Direction::Adjoint, epilogue: None }, x, w, bias, infer)
}

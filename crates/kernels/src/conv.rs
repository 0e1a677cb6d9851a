//! 2-D convolution and transposed convolution as im2col/col2im plus one GEMM, with backward
//! passes that are GEMMs too. `Im2Col` and `Col2Im` are each other's adjoint, so each is the
//! other's backward, and Candle's autograd does the rest through `matmul`. Candle's own CPU
//! backward runs a direct transposed-convolution loop, and its input gradient is computed even
//! for plain data; here a gradient is only computed where the graph asks for one.

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor, bail};
use rayon::prelude::*;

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
            (Some(grid_h), Some(grid_w)) if stride > 0 => {
                Ok(Self { channels, height, width, kernel, stride, padding, grid_h, grid_w })
            }
            _ => bail!(
                "conv: kernel {kernel} (stride {stride}, padding {padding}) does not fit a {height}×{width} image"
            ),
        }
    }

    /// Columns per row: `channels · kernel²`.
    fn k(&self) -> usize {
        self.channels * self.kernel * self.kernel
    }

    fn positions(&self) -> usize {
        self.grid_h * self.grid_w
    }

    fn image(&self) -> usize {
        self.channels * self.height * self.width
    }

    /// The image coordinate a kernel tap reads, if inside the image.
    #[inline]
    fn source(&self, grid: usize, tap: usize, extent: usize) -> Option<usize> {
        (grid * self.stride + tap).checked_sub(self.padding).filter(|&v| v < extent)
    }
}

/// (B, C, H, W) → (B, positions, C·k²): one row of patch values per kernel position.
struct Im2Col(Geometry);
/// The adjoint: (B, positions, C·k²) → (B, C, H, W), overlapping taps summed.
struct Col2Im(Geometry);

fn data<'a, T>(v: &'a [T], layout: &Layout, name: &str) -> Result<&'a [T]> {
    match layout.contiguous_offsets() {
        Some((a, b)) => Ok(&v[a..b]),
        None => bail!("{name}: the input must be contiguous"),
    }
}

fn im2col<T: Copy + Default + Send + Sync>(src: &[T], g: &Geometry, batch: usize) -> Vec<T> {
    let (k, kk) = (g.kernel, g.k());
    let mut out = vec![T::default(); batch * g.positions() * kk];
    out.par_chunks_mut(g.grid_w * kk).enumerate().for_each(|(row, chunk)| {
        let (b, gy) = (row / g.grid_h, row % g.grid_h);
        let image = &src[b * g.image()..(b + 1) * g.image()];
        for gx in 0..g.grid_w {
            let dst = &mut chunk[gx * kk..(gx + 1) * kk];
            for c in 0..g.channels {
                let plane = &image[c * g.height * g.width..(c + 1) * g.height * g.width];
                for ky in 0..k {
                    let Some(iy) = g.source(gy, ky, g.height) else { continue };
                    let line = &plane[iy * g.width..(iy + 1) * g.width];
                    let base = (c * k + ky) * k;
                    for kx in 0..k {
                        if let Some(ix) = g.source(gx, kx, g.width) {
                            dst[base + kx] = line[ix];
                        }
                    }
                }
            }
        }
    });
    out
}

fn col2im<T: Copy + Default + Send + Sync + std::ops::AddAssign>(cols: &[T], g: &Geometry, batch: usize) -> Vec<T> {
    let (k, kk, plane) = (g.kernel, g.k(), g.height * g.width);
    let mut out = vec![T::default(); batch * g.image()];
    // One task per (image, channel) plane: planes never overlap, so no two tasks write a cell.
    out.par_chunks_mut(plane).enumerate().for_each(|(p, dst)| {
        let (b, c) = (p / g.channels, p % g.channels);
        let rows = &cols[b * g.positions() * kk..(b + 1) * g.positions() * kk];
        for gy in 0..g.grid_h {
            for ky in 0..k {
                let Some(iy) = g.source(gy, ky, g.height) else { continue };
                for gx in 0..g.grid_w {
                    let src = &rows[(gy * g.grid_w + gx) * kk + (c * k + ky) * k..][..k];
                    for (kx, &v) in src.iter().enumerate() {
                        if let Some(ix) = g.source(gx, kx, g.width) {
                            dst[iy * g.width + ix] += v;
                        }
                    }
                }
            }
        }
    });
    out
}

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "lodestar-im2col"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = &self.0;
        let b = l.dims()[0];
        let out = match s {
            CpuStorage::F32(v) => CpuStorage::F32(im2col(data(v, l, self.name())?, g, b)),
            CpuStorage::F64(v) => CpuStorage::F64(im2col(data(v, l, self.name())?, g, b)),
            _ => bail!("{}: unsupported dtype {:?}", self.name(), s.dtype()),
        };
        Ok((out, Shape::from((b, g.positions(), g.k()))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1(Col2Im(self.0))?))
    }
}

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "lodestar-col2im"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = &self.0;
        let b = l.dims()[0];
        let out = match s {
            CpuStorage::F32(v) => CpuStorage::F32(col2im(data(v, l, self.name())?, g, b)),
            CpuStorage::F64(v) => CpuStorage::F64(col2im(data(v, l, self.name())?, g, b)),
            _ => bail!("{}: unsupported dtype {:?}", self.name(), s.dtype()),
        };
        Ok((out, Shape::from((b, g.channels, g.height, g.width))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1(Im2Col(self.0))?))
    }
}

fn use_fallback(x: &Tensor) -> bool {
    !x.device().is_cpu() || !matches!(x.dtype(), candle_core::DType::F32 | candle_core::DType::F64)
}

/// `conv2d(x, w) + bias` for x (B, Cin, H, W), w (Cout, Cin, k, k), square kernel, dilation 1.
pub fn conv2d(x: &Tensor, w: &Tensor, bias: Option<&Tensor>, stride: usize, padding: usize) -> Result<Tensor> {
    let (cout, cin, k, k2) = w.dims4()?;
    let (b, c, h, wd) = x.dims4()?;
    if k != k2 || c != cin {
        bail!("conv2d: weight {:?} does not fit input {:?}", w.dims(), x.dims());
    }
    let y = if use_fallback(x) {
        x.conv2d(w, padding, stride, 1, 1)?
    } else {
        let g = Geometry::new(c, h, wd, k, stride, padding)?;
        let cols = x.contiguous()?.apply_op1(Im2Col(g))?; // B × L × K
        let out = cols.reshape((b * g.positions(), g.k()))?.matmul(&w.reshape((cout, g.k()))?.t()?)?; // BL × Cout
        out.reshape((b, g.grid_h, g.grid_w, cout))?.permute((0, 3, 1, 2))?.contiguous()?
    };
    match bias {
        Some(bias) => y.broadcast_add(&bias.reshape((1, cout, 1, 1))?),
        None => Ok(y),
    }
}

/// `conv_transpose2d(x, w) + bias` for x (B, Cin, H, W), w (Cin, Cout, k, k), no output padding.
pub fn conv_transpose2d(
    x: &Tensor,
    w: &Tensor,
    bias: Option<&Tensor>,
    stride: usize,
    padding: usize,
) -> Result<Tensor> {
    let (cin, cout, k, k2) = w.dims4()?;
    let (b, c, h, wd) = x.dims4()?;
    if k != k2 || c != cin {
        bail!("conv_transpose2d: weight {:?} does not fit input {:?}", w.dims(), x.dims());
    }
    let y = if use_fallback(x) {
        x.conv_transpose2d(w, padding, 0, stride, 1)?
    } else {
        let out_h = (h - 1) * stride + k - 2 * padding;
        let out_w = (wd - 1) * stride + k - 2 * padding;
        let g = Geometry::new(cout, out_h, out_w, k, stride, padding)?;
        if (g.grid_h, g.grid_w) != (h, wd) {
            bail!("conv_transpose2d: stride {stride} padding {padding} kernel {k} gives no exact adjoint for {h}×{wd}");
        }
        let rows = x.permute((0, 2, 3, 1))?.contiguous()?.reshape((b * h * wd, cin))?; // BHW × Cin
        let cols = rows.matmul(&w.reshape((cin, g.k()))?)?; // BHW × Cout·k²
        cols.reshape((b, h * wd, g.k()))?.apply_op1(Col2Im(g))?
    };
    match bias {
        Some(bias) => y.broadcast_add(&bias.reshape((1, cout, 1, 1))?),
        None => Ok(y),
    }
}

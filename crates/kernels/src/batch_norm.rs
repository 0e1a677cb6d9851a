//! Batch normalisation over (B, C, H, W) per channel, fused. Training: one pass for the batch
//! statistics, one for `y = (x − μ)/σ · γ + β`; backward: one pass for the two per-channel sums
//! `Σg` and `Σg·x̂`, one for `dx = γ/σ · (g − Σg/M − x̂·Σg·x̂/M)`. Candle's `BatchNorm` transposes
//! and copies the input and runs about ten broadcast ops each way, each a graph node that
//! Candle's gradient accumulation zero-fills and adds. Inference is a per-channel affine map.

use crate::element::{Float, contiguous, on_fast_path, reduce, sum_zip};
use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, DType, Layout, Result, Shape, Tensor, bail};
use rayon::prelude::*;

/// Per-channel statistics of one batch: mean and biased variance over `count` values each.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchStats {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    /// Values per channel (B·H·W), for an unbiased running variance.
    pub count: usize,
}

/// Training-mode batch norm of x (B, C, H, W) with scale `weight` and shift `bias` (C): the
/// normalised output, differentiable in all three, and the batch statistics it used (for the
/// caller's running averages).
pub fn batch_norm_train(x: &Tensor, weight: &Tensor, bias: &Tensor, eps: f64) -> Result<(Tensor, BatchStats)> {
    let (b, c, h, w) = x.dims4()?;
    if weight.dims1()? != c || bias.dims1()? != c {
        bail!("batch_norm: weight {:?} and bias {:?} do not fit input {:?}", weight.dims(), bias.dims(), x.dims());
    }
    let count = b * h * w;
    if !on_fast_path(x) {
        let mean = x.mean_keepdim((0, 2, 3))?;
        let centred = x.broadcast_sub(&mean)?;
        let var = centred.sqr()?.mean_keepdim((0, 2, 3))?;
        let y = centred.broadcast_div(&(&var + eps)?.sqrt()?)?;
        let y = y.broadcast_mul(&weight.reshape((1, c, 1, 1))?)?.broadcast_add(&bias.reshape((1, c, 1, 1))?)?;
        let to_vec = |t: &Tensor| t.flatten_all()?.to_dtype(DType::F64)?.to_vec1::<f64>();
        return Ok((y, BatchStats { mean: to_vec(&mean)?, var: to_vec(&var)?, count }));
    }
    let x = x.contiguous()?;
    let stats = x.apply_op1_no_bwd(&Stats)?.to_dtype(DType::F64)?.to_vec2::<f64>()?;
    let (mean, var) = (stats[0].clone(), stats[1].clone());
    let inv_std = var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect();
    let op = Normalise { mean: mean.clone(), inv_std, planes: Planes { channels: c, size: h * w } };
    let y = x.apply_op3(&weight.contiguous()?, &bias.contiguous()?, op)?;
    Ok((y, BatchStats { mean, var, count }))
}

/// `y = x·scale + shift` per channel for x (B, C, H, W) and scale, shift (C); differentiable in
/// all three (inference-mode batch norm, with scale and shift from the running statistics).
pub fn channel_affine(x: &Tensor, scale: &Tensor, shift: &Tensor) -> Result<Tensor> {
    let (_, c, h, w) = x.dims4()?;
    if scale.dims1()? != c || shift.dims1()? != c {
        bail!("channel_affine: scale {:?} and shift {:?} do not fit input {:?}", scale.dims(), shift.dims(), x.dims());
    }
    if !on_fast_path(x) {
        let r = |t: &Tensor| t.reshape((1, c, 1, 1));
        return x.broadcast_mul(&r(scale)?)?.broadcast_add(&r(shift)?);
    }
    x.contiguous()?.apply_op3(&scale.contiguous()?, &shift.contiguous()?, Affine(Planes { channels: c, size: h * w }))
}

/// The NCHW layout: `channels` per image, `size` = H·W values per plane.
#[derive(Debug, Clone, Copy)]
struct Planes {
    channels: usize,
    size: usize,
}

impl Planes {
    /// The planes of channel `c`, in image order.
    fn channel<'a, T>(&self, data: &'a [T], c: usize) -> impl Iterator<Item = &'a [T]> {
        let stride = self.channels * self.size;
        (0..data.len() / stride.max(1)).map(move |b| &data[b * stride + c * self.size..][..self.size])
    }

    /// Per-channel sums of `f(channel, plane, image)` over a channel's planes, each channel by
    /// one task in image order (the bytes do not depend on the number of threads).
    fn sums<T: Float>(&self, f: impl Fn(usize, &[T], usize) -> (f64, f64) + Sync, data: &[T]) -> Vec<(f64, f64)> {
        (0..self.channels)
            .into_par_iter()
            .map(|c| {
                self.channel(data, c).enumerate().fold((0.0, 0.0), |acc, (b, plane)| {
                    let (s0, s1) = f(c, plane, b);
                    (acc.0 + s0, acc.1 + s1)
                })
            })
            .collect()
    }

    /// `f(channel, plane index, plane in, plane out)` over every plane, in parallel.
    fn map<T: Float>(&self, data: &[T], f: impl Fn(usize, usize, &[T], &mut [T]) + Sync) -> Vec<T> {
        let mut out = vec![T::ZERO; data.len()];
        out.par_chunks_mut(self.size).zip(data.par_chunks(self.size)).enumerate().for_each(|(p, (o, x))| {
            f(p % self.channels, p, x, o);
        });
        out
    }
}

/// (B, C, H, W) → (2, C): mean and biased variance per channel, in two passes over each
/// channel (its planes stay in cache) for accuracy.
#[derive(Debug)]
struct Stats;

fn stats<T: Float>(x: &[T], p: Planes) -> Vec<T> {
    let count = (x.len() / p.channels.max(1)).max(1) as f64;
    // Each plane is summed lane-wise in T, planes are accumulated in f64.
    let sums = p.sums(|_, plane, _| (reduce(plane, T::ZERO, |a, v| a + v).to_f64(), 0.0), x);
    let mean: Vec<f64> = sums.iter().map(|s| s.0 / count).collect();
    let sq = p.sums(
        |c, plane, _| {
            let m = T::from_f64(mean[c]);
            (sum_zip(plane, plane, |v, _| (v - m) * (v - m)).to_f64(), 0.0)
        },
        x,
    );
    mean.iter().map(|&m| T::from_f64(m)).chain(sq.iter().map(|s| T::from_f64(s.0 / count))).collect()
}

/// `y = (x − μ)·inv_std·γ + β` with the batch's μ and inv_std.
#[derive(Debug)]
struct Normalise {
    mean: Vec<f64>,
    inv_std: Vec<f64>,
    planes: Planes,
}

impl Normalise {
    fn forward<T: Float>(&self, x: &[T], w: &[T], b: &[T]) -> Vec<T> {
        let (scale, shift): (Vec<T>, Vec<T>) = (0..self.planes.channels)
            .map(|c| {
                let s = w[c].to_f64() * self.inv_std[c];
                (T::from_f64(s), T::from_f64(b[c].to_f64() - self.mean[c] * s))
            })
            .unzip();
        self.planes.map(x, |c, _, xs, o| {
            let (s, t) = (scale[c], shift[c]);
            o.iter_mut().zip(xs).for_each(|(o, &v)| *o = v * s + t);
        })
    }
}

/// (x, g) → (2, C): `Σg` and `Σg·x̂` per channel, x̂ = (x − μ)·inv_std.
#[derive(Debug)]
struct GradSums<'a>(&'a Normalise);

/// (x, g) → dx = γ·inv_std·(g − Σg/M − x̂·Σg·x̂/M), with γ and the sums fixed.
#[derive(Debug)]
struct GradInput<'a> {
    norm: &'a Normalise,
    weight: Vec<f64>,
    sums: Vec<Vec<f64>>,
}

impl GradSums<'_> {
    fn run<T: Float>(&self, x: &[T], g: &[T]) -> Vec<T> {
        let n = self.0;
        let p = n.planes;
        let stride = p.channels * p.size;
        let sums = p.sums(
            |c, plane, b| {
                let gs = &g[b * stride + c * p.size..][..p.size];
                let (m, s) = (T::from_f64(n.mean[c]), T::from_f64(n.inv_std[c]));
                let sum_g = reduce(gs, T::ZERO, |a, v| a + v);
                (sum_g.to_f64(), sum_zip(plane, gs, |x, g| g * ((x - m) * s)).to_f64())
            },
            x,
        );
        sums.iter().map(|s| T::from_f64(s.0)).chain(sums.iter().map(|s| T::from_f64(s.1))).collect()
    }
}

impl GradInput<'_> {
    fn run<T: Float>(&self, x: &[T], g: &[T]) -> Vec<T> {
        let n = self.norm;
        let p = n.planes;
        let count = (x.len() / p.channels.max(1)).max(1) as f64;
        // dx = a·g + b·x + c per channel, folding μ, inv_std and the sums into three constants.
        let coef: Vec<(T, T, T)> = (0..p.channels)
            .map(|c| {
                let (m, s) = (n.mean[c], n.inv_std[c]);
                let k = self.weight[c] * s;
                let (sg, sgx) = (self.sums[0][c] / count, self.sums[1][c] / count);
                // k·(g − sg − (x − m)·s·sgx)
                let bx = -k * s * sgx;
                (T::from_f64(k), T::from_f64(bx), T::from_f64(-k * sg - bx * m))
            })
            .collect();
        let stride = p.channels * p.size;
        p.map(x, |c, plane, xs, o| {
            let (a, b, cc) = coef[c];
            let gs = &g[(plane / p.channels) * stride + c * p.size..][..p.size];
            o.iter_mut().zip(xs).zip(gs).for_each(|((o, &x), &g)| *o = a * g + b * x + cc);
        })
    }
}

/// `y = x·scale + shift` per channel.
#[derive(Debug, Clone, Copy)]
struct Affine(Planes);

/// (x, g) → (2, C): `Σg` and `Σg·x` per channel (the shift and scale gradients of `Affine`).
#[derive(Debug, Clone, Copy)]
struct AffineGradSums(Planes);

fn affine<T: Float>(x: &[T], scale: &[T], shift: &[T], p: Planes) -> Vec<T> {
    p.map(x, |c, _, xs, o| {
        let (s, t) = (scale[c], shift[c]);
        o.iter_mut().zip(xs).for_each(|(o, &v)| *o = v * s + t);
    })
}

fn affine_grad_sums<T: Float>(x: &[T], g: &[T], p: Planes) -> Vec<T> {
    let stride = p.channels * p.size;
    let sums = p.sums(
        |c, plane, b| {
            let gs = &g[b * stride + c * p.size..][..p.size];
            (reduce(gs, T::ZERO, |a, v| a + v).to_f64(), sum_zip(plane, gs, |x, g| g * x).to_f64())
        },
        x,
    );
    sums.iter().map(|s| T::from_f64(s.0)).chain(sums.iter().map(|s| T::from_f64(s.1))).collect()
}

macro_rules! dispatch {
    ($name:expr, $out_shape:expr, [$($s:ident, $l:ident),+], |$($v:ident),+| $body:expr) => {{
        let out = match ($($s),+) {
            ($(CpuStorage::F32($v)),+) => {
                $(let $v = contiguous($v, $l, $name)?;)+
                CpuStorage::F32($body)
            }
            ($(CpuStorage::F64($v)),+) => {
                $(let $v = contiguous($v, $l, $name)?;)+
                CpuStorage::F64($body)
            }
            _ => bail!("{}: unsupported dtype {:?}", $name, ($($s.dtype()),+)),
        };
        Ok((out, $out_shape))
    }};
}

fn planes_of(l: &Layout) -> Result<Planes> {
    match *l.dims() {
        [_, c, h, w] => Ok(Planes { channels: c, size: h * w }),
        ref d => bail!("batch norm: expected a (B, C, H, W) input, got {d:?}"),
    }
}

impl CustomOp1 for Stats {
    fn name(&self) -> &'static str {
        "lodestar-batch-norm-stats"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let p = planes_of(l)?;
        let out = match s {
            CpuStorage::F32(x) => CpuStorage::F32(stats(contiguous(x, l, self.name())?, p)),
            CpuStorage::F64(x) => CpuStorage::F64(stats(contiguous(x, l, self.name())?, p)),
            _ => bail!("{}: unsupported dtype {:?}", self.name(), s.dtype()),
        };
        Ok((out, Shape::from((2, p.channels))))
    }
}

impl CustomOp3 for Normalise {
    fn name(&self) -> &'static str {
        "lodestar-batch-norm"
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
        dispatch!(self.name(), l1.shape().clone(), [s1, l1, s2, l2, s3, l3], |x, w, b| self.forward(x, w, b))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let sums = x.apply_op2_no_bwd(&grad, &GradSums(self))?; // (2, C)
        let d_x = match x.track_op() {
            true => {
                let weight = w.to_dtype(DType::F64)?.to_vec1::<f64>()?;
                let sums = sums.to_dtype(DType::F64)?.to_vec2::<f64>()?;
                Some(x.apply_op2_no_bwd(&grad, &GradInput { norm: self, weight, sums })?)
            }
            false => None,
        };
        let d_w = if w.track_op() { Some(sums.get(1)?) } else { None };
        let d_b = if b.track_op() { Some(sums.get(0)?) } else { None };
        Ok((d_x, d_w, d_b))
    }
}

impl CustomOp2 for GradSums<'_> {
    fn name(&self) -> &'static str {
        "lodestar-batch-norm-grad-sums"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(self.name(), Shape::from((2, self.0.planes.channels)), [s1, l1, s2, l2], |x, g| self.run(x, g))
    }
}

impl CustomOp2 for GradInput<'_> {
    fn name(&self) -> &'static str {
        "lodestar-batch-norm-grad-input"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(self.name(), l1.shape().clone(), [s1, l1, s2, l2], |x, g| self.run(x, g))
    }
}

impl CustomOp3 for Affine {
    fn name(&self) -> &'static str {
        "lodestar-channel-affine"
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
        dispatch!(self.name(), l1.shape().clone(), [s1, l1, s2, l2, s3, l3], |x, s, t| affine(x, s, t, self.0))
    }

    fn bwd(
        &self,
        x: &Tensor,
        scale: &Tensor,
        shift: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let grad = grad.contiguous()?;
        let d_x = match x.track_op() {
            true => Some(grad.apply_op3_no_bwd(scale, &scale.zeros_like()?, self)?),
            false => None,
        };
        let (d_scale, d_shift) = if scale.track_op() || shift.track_op() {
            let sums = x.apply_op2_no_bwd(&grad, &AffineGradSums(self.0))?;
            (scale.track_op().then(|| sums.get(1)).transpose()?, shift.track_op().then(|| sums.get(0)).transpose()?)
        } else {
            (None, None)
        };
        Ok((d_x, d_scale, d_shift))
    }
}

impl CustomOp2 for AffineGradSums {
    fn name(&self) -> &'static str {
        "lodestar-channel-affine-grad-sums"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(self.name(), Shape::from((2, self.0.channels)), [s1, l1, s2, l2], |x, g| affine_grad_sums(
            x, g, self.0
        ))
    }
}

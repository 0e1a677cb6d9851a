//! Batch normalisation over (B, C, H, W) per channel, fused with the rectifier after it.
//! Training: one pass for the batch statistics, one for `y = act((x − μ)/σ · γ + β)`; backward:
//! one pass for the per-channel sums `Σg'` and `Σg'·x̂` (`g'` the gradient before the
//! rectifier, recomputed from x), one for `dx = γ/σ · (g' − Σg'/M − x̂·Σg'·x̂/M)`. Only x is
//! kept for the backward pass. Candle's `BatchNorm` transposes and copies the input and runs
//! about ten broadcast ops each way, each a graph node that Candle's gradient accumulation
//! zero-fills and adds, and its activations are five more nodes. Inference is a per-channel
//! affine map with the same fused rectifier.

use crate::activation::{Activation, rectify};
use crate::element::{Float, dispatch, on_fast_path, reduce, sum_zip};
use candle_core::{CpuStorage, CustomOp1, CustomOp2, DType, Layout, Result, Shape, Tensor, bail};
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
    batch_norm_act_train(x, weight, bias, eps, Activation::Identity)
}

/// `act(batch_norm(x))` in training mode: one pass forward, two backward, and only the input is
/// kept for the backward pass (the normalised values are recomputed there).
pub fn batch_norm_act_train(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    eps: f64,
    act: Activation,
) -> Result<(Tensor, BatchStats)> {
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
        return Ok((act.apply_unfused(&y)?, BatchStats { mean: to_vec(&mean)?, var: to_vec(&var)?, count }));
    }
    let x = x.contiguous()?;
    let stats = x.apply_op1_no_bwd(&Stats)?.to_dtype(DType::F64)?.to_vec2::<f64>()?;
    let (mean, var) = (stats[0].clone(), stats[1].clone());
    let inv_std = var.iter().map(|v| 1.0 / (v + eps).sqrt()).collect();
    let op =
        Normalise { mean: mean.clone(), inv_std, planes: Planes { channels: c, size: h * w }, slope: Slope::of(&act) };
    let y = x.apply_op2(&parameters(weight, bias, act)?, op)?;
    Ok((y, BatchStats { mean, var, count }))
}

/// `y = x·scale + shift` per channel for x (B, C, H, W) and scale, shift (C); differentiable in
/// all three (inference-mode batch norm, with scale and shift from the running statistics).
pub fn channel_affine(x: &Tensor, scale: &Tensor, shift: &Tensor) -> Result<Tensor> {
    channel_affine_act(x, scale, shift, Activation::Identity)
}

/// `act(x·scale + shift)` per channel, in one pass.
pub fn channel_affine_act(x: &Tensor, scale: &Tensor, shift: &Tensor, act: Activation) -> Result<Tensor> {
    let (_, c, h, w) = x.dims4()?;
    if scale.dims1()? != c || shift.dims1()? != c {
        bail!("channel_affine: scale {:?} and shift {:?} do not fit input {:?}", scale.dims(), shift.dims(), x.dims());
    }
    if !on_fast_path(x) {
        let r = |t: &Tensor| t.reshape((1, c, 1, 1));
        return act.apply_unfused(&x.broadcast_mul(&r(scale)?)?.broadcast_add(&r(shift)?)?);
    }
    let op = Affine { planes: Planes { channels: c, size: h * w }, slope: Slope::of(&act) };
    x.contiguous()?.apply_op2(&parameters(scale, shift, act)?, op)
}

/// The per-channel parameters as one differentiable vector: scale, shift, then a learned slope
/// if there is one (Candle's custom ops take at most three arguments; `cat` routes each part's
/// gradient back).
fn parameters(scale: &Tensor, shift: &Tensor, act: Activation) -> Result<Tensor> {
    match act {
        Activation::PRelu(slope) if slope.elem_count() != 1 => {
            bail!("batch norm: a PReLU slope must be one value, got shape {:?}", slope.dims())
        }
        Activation::PRelu(slope) => Tensor::cat(&[scale, shift, &slope.flatten_all()?], 0),
        _ => Tensor::cat(&[scale, shift], 0),
    }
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
    fn sums<T: Float, const N: usize>(
        &self,
        f: impl Fn(usize, &[T], usize) -> [f64; N] + Sync,
        data: &[T],
    ) -> Vec<[f64; N]> {
        (0..self.channels)
            .into_par_iter()
            .map(|c| {
                self.channel(data, c).enumerate().fold([0.0; N], |mut acc, (b, plane)| {
                    acc.iter_mut().zip(f(c, plane, b)).for_each(|(a, s)| *a += s);
                    acc
                })
            })
            .collect()
    }

    /// The sum of each channel: planes summed lane-wise in T, accumulated in f64.
    fn channel_sums<T: Float>(&self, data: &[T]) -> Vec<f64> {
        self.sums(|_, plane, _| [reduce(plane, T::ZERO, |a, v| a + v).to_f64()], data).iter().map(|s| s[0]).collect()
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
    let mean: Vec<f64> = p.channel_sums(x).iter().map(|s| s / count).collect();
    let sq = p.sums(
        |c, plane, _| {
            let m = T::from_f64(mean[c]);
            [sum_zip(plane, plane, |v, _| (v - m) * (v - m)).to_f64()]
        },
        x,
    );
    mean.iter().map(|&m| T::from_f64(m)).chain(sq.iter().map(|s| T::from_f64(s[0] / count))).collect()
}

/// (B, C, H, W) → (C): the sum of each channel, planes summed lane-wise and accumulated in f64
/// in image order. A convolution's bias gradient; Candle's `sum((0, 2, 3))` reduces over
/// strided dimensions one element at a time.
pub(crate) fn channel_sum(x: &Tensor) -> Result<Tensor> {
    if !on_fast_path(x) {
        return x.sum((0, 2, 3));
    }
    x.contiguous()?.apply_op1_no_bwd(&ChannelSum)
}

#[derive(Debug)]
struct ChannelSum;

impl CustomOp1 for ChannelSum {
    fn name(&self) -> &'static str {
        "lodestar-channel-sum"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let p = planes_of(l)?;
        dispatch!(self.name(), Shape::from(p.channels), [s, l], |x| p
            .channel_sums(x)
            .into_iter()
            .map(Float::from_f64)
            .collect())
    }
}

/// The rectifier's negative slope: fixed, or learned (the last parameter).
#[derive(Debug, Clone, Copy)]
enum Slope {
    Fixed(f64),
    Learned,
}

impl Slope {
    fn of(act: &Activation) -> Self {
        act.fixed_slope().map_or(Self::Learned, Self::Fixed)
    }

    fn value(&self, params: &[f64]) -> f64 {
        match *self {
            Self::Fixed(s) => s,
            Self::Learned => params[params.len() - 1],
        }
    }
}

/// `y = rectify(x·scale + shift)` per channel: what the forward pass computes and the backward
/// pass recomputes instead of keeping.
#[derive(Debug)]
struct Rectified {
    planes: Planes,
    scale: Vec<f64>,
    shift: Vec<f64>,
    slope: f64,
}

impl Rectified {
    fn coef<T: Float>(&self) -> (Vec<(T, T)>, T) {
        let coef = self.scale.iter().zip(&self.shift).map(|(&a, &b)| (T::from_f64(a), T::from_f64(b))).collect();
        (coef, T::from_f64(self.slope))
    }

    fn forward<T: Float>(&self, x: &[T]) -> Vec<T> {
        let (coef, s) = self.coef::<T>();
        self.planes.map(x, |c, _, xs, o| {
            let (a, b) = coef[c];
            o.iter_mut().zip(xs).for_each(|(o, &v)| *o = rectify(v * a + b, s));
        })
    }
}

/// The output gradient through the rectifier: `g` where the pre-activation is positive, else
/// `g·slope`.
#[inline(always)]
fn through<T: Float>(x: T, g: T, a: T, b: T, s: T) -> T {
    if x * a + b > T::ZERO { g } else { g * s }
}

/// (x, g) → (3, C): per channel `Σg'`, `Σg'·(x − centre)` and `Σg·min(p, 0)`, with `p` the
/// pre-activation and `g'` the gradient before the rectifier.
#[derive(Debug)]
struct GradSums<'a> {
    pre: &'a Rectified,
    centre: Vec<f64>,
    learned: bool,
}

impl GradSums<'_> {
    fn run<T: Float>(&self, x: &[T], g: &[T]) -> Vec<T> {
        let p = self.pre.planes;
        let (coef, s) = self.pre.coef::<T>();
        let stride = p.channels * p.size;
        let sums = p.sums(
            |c, plane, b| {
                let gs = &g[b * stride + c * p.size..][..p.size];
                let ((a, t), m) = (coef[c], T::from_f64(self.centre[c]));
                let slope_sum = match self.learned {
                    true => sum_zip(plane, gs, |x, g| {
                        let p = x * a + t;
                        if p > T::ZERO { T::ZERO } else { g * p }
                    }),
                    false => T::ZERO,
                };
                [
                    sum_zip(plane, gs, |x, g| through(x, g, a, t, s)).to_f64(),
                    sum_zip(plane, gs, |x, g| through(x, g, a, t, s) * (x - m)).to_f64(),
                    slope_sum.to_f64(),
                ]
            },
            x,
        );
        (0..3).flat_map(|i| sums.iter().map(move |s| T::from_f64(s[i]))).collect()
    }
}

/// (x, g) → `a·g' + b·x + c` per channel (`g'` as in `GradSums`).
#[derive(Debug)]
struct GradInput<'a> {
    pre: &'a Rectified,
    coef: Vec<(f64, f64, f64)>,
}

impl GradInput<'_> {
    fn run<T: Float>(&self, x: &[T], g: &[T]) -> Vec<T> {
        let p = self.pre.planes;
        let (pre, s) = self.pre.coef::<T>();
        let coef: Vec<(T, T, T)> =
            self.coef.iter().map(|&(a, b, c)| (T::from_f64(a), T::from_f64(b), T::from_f64(c))).collect();
        let stride = p.channels * p.size;
        p.map(x, |c, plane, xs, o| {
            let ((a, b, cc), (pa, pb)) = (coef[c], pre[c]);
            let gs = &g[(plane / p.channels) * stride + c * p.size..][..p.size];
            o.iter_mut().zip(xs).zip(gs).for_each(|((o, &x), &g)| *o = a * through(x, g, pa, pb, s) + b * x + cc);
        })
    }
}

/// The backward pass shared by both ops: the three sums and, if tracked, the input gradient
/// `a·g' + b·x + c` from per-channel constants made of them.
fn backward(
    x: &Tensor,
    grad: &Tensor,
    pre: &Rectified,
    centre: Vec<f64>,
    learned: bool,
    input_coef: impl FnOnce(&[Vec<f64>]) -> Vec<(f64, f64, f64)>,
) -> Result<(Option<Tensor>, Vec<Vec<f64>>)> {
    let grad = grad.contiguous()?;
    let sums = x.apply_op2_no_bwd(&grad, &GradSums { pre, centre, learned })?;
    let sums = sums.to_dtype(DType::F64)?.to_vec2::<f64>()?;
    let d_x = match x.track_op() {
        true => Some(x.apply_op2_no_bwd(&grad, &GradInput { pre, coef: input_coef(&sums) })?),
        false => None,
    };
    Ok((d_x, sums))
}

/// The parameters' gradient: scale, shift, then the slope's if learned.
fn parameter_grad(
    d_scale: Vec<f64>,
    d_shift: &[f64],
    slope_sums: &[f64],
    slope: Slope,
    like: &Tensor,
) -> Result<Tensor> {
    let mut v = d_scale;
    v.extend_from_slice(d_shift);
    if let Slope::Learned = slope {
        v.push(slope_sums.iter().sum());
    }
    Tensor::new(v, like.device())?.to_dtype(like.dtype())
}

fn as_f64<T: Float>(v: &[T]) -> Vec<f64> {
    v.iter().map(|x| x.to_f64()).collect()
}

/// `y = rectify((x − μ)·inv_std·γ + β)` with the batch's μ and inv_std; arguments (x, params).
#[derive(Debug)]
struct Normalise {
    mean: Vec<f64>,
    inv_std: Vec<f64>,
    planes: Planes,
    slope: Slope,
}

impl Normalise {
    fn rectified(&self, params: &[f64]) -> Rectified {
        let c = self.planes.channels;
        let scale: Vec<f64> = (0..c).map(|i| params[i] * self.inv_std[i]).collect();
        let shift = (0..c).map(|i| params[c + i] - self.mean[i] * scale[i]).collect();
        Rectified { planes: self.planes, scale, shift, slope: self.slope.value(params) }
    }
}

/// `y = rectify(x·scale + shift)` per channel; arguments (x, params).
#[derive(Debug, Clone, Copy)]
struct Affine {
    planes: Planes,
    slope: Slope,
}

impl Affine {
    fn rectified(&self, params: &[f64]) -> Rectified {
        let c = self.planes.channels;
        Rectified {
            planes: self.planes,
            scale: params[..c].to_vec(),
            shift: params[c..2 * c].to_vec(),
            slope: self.slope.value(params),
        }
    }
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
        dispatch!(self.name(), Shape::from((2, p.channels)), [s, l], |x| stats(x, p))
    }
}

impl CustomOp2 for Normalise {
    fn name(&self) -> &'static str {
        "lodestar-batch-norm"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(self.name(), l1.shape().clone(), [s1, l1, s2, l2], |x, params| self
            .rectified(&as_f64(params))
            .forward(x))
    }

    fn bwd(
        &self,
        x: &Tensor,
        params: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let pv = params.to_dtype(DType::F64)?.to_vec1::<f64>()?;
        let pre = self.rectified(&pv);
        let count = (x.elem_count() / self.planes.channels.max(1)).max(1) as f64;
        // Σg'·x̂ per channel, x̂ = (x − μ)·inv_std.
        let sum_gx =
            |sums: &[Vec<f64>]| -> Vec<f64> { sums[1].iter().zip(&self.inv_std).map(|(s, i)| s * i).collect() };
        let (d_x, sums) = backward(x, grad, &pre, self.mean.clone(), matches!(self.slope, Slope::Learned), |sums| {
            // dx = k·(g' − Σg'/M − x̂·Σg'x̂/M), k = γ·inv_std, folded into a·g' + b·x + c.
            let sgx = sum_gx(sums);
            (0..self.planes.channels)
                .map(|c| {
                    let (m, s) = (self.mean[c], self.inv_std[c]);
                    let k = pv[c] * s;
                    let bx = -k * s * sgx[c] / count;
                    (k, bx, -k * sums[0][c] / count - bx * m)
                })
                .collect()
        })?;
        let d_params = match params.track_op() {
            true => Some(parameter_grad(sum_gx(&sums), &sums[0], &sums[2], self.slope, params)?),
            false => None,
        };
        Ok((d_x, d_params))
    }
}

impl CustomOp2 for GradSums<'_> {
    fn name(&self) -> &'static str {
        "lodestar-batch-norm-grad-sums"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(self.name(), Shape::from((3, self.pre.planes.channels)), [s1, l1, s2, l2], |x, g| self.run(x, g))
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

impl CustomOp2 for Affine {
    fn name(&self) -> &'static str {
        "lodestar-channel-affine"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        dispatch!(self.name(), l1.shape().clone(), [s1, l1, s2, l2], |x, params| self
            .rectified(&as_f64(params))
            .forward(x))
    }

    fn bwd(
        &self,
        x: &Tensor,
        params: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let pre = self.rectified(&params.to_dtype(DType::F64)?.to_vec1::<f64>()?);
        let centre = vec![0.0; self.planes.channels];
        let (d_x, sums) = backward(x, grad, &pre, centre, matches!(self.slope, Slope::Learned), |_| {
            pre.scale.iter().map(|&a| (a, 0.0, 0.0)).collect()
        })?;
        let d_params = match params.track_op() {
            true => Some(parameter_grad(sums[1].clone(), &sums[0], &sums[2], self.slope, params)?),
            false => None,
        };
        Ok((d_x, d_params))
    }
}

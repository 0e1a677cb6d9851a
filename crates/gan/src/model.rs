//! The generator and the two discriminators of PathGAN tag 2.0 (the paper's architecture), at a
//! configurable width `h` (64 in the paper; every channel count scales by h/64).

use crate::layers::{Activation, BatchNorm, Conv, DownStage, SelfAttention, UpStage, bn, conv, conv3, conv4s2};
use candle_core::{Module, ModuleT, Result, Tensor};
use candle_nn::VarBuilder;
use lodestar_kernels::rectifier;

fn scaled(c: usize, width: usize) -> usize {
    (c * width / 64).max(1)
}

/// G(map, point, noise) → region image, all 64×64 (3, 3, 1 channels in; 3 out, tanh).
#[derive(Debug, Clone)]
pub struct Generator {
    map_in: Conv,
    point_in: Conv,
    noise_in: Conv,
    down: [DownStage; 4],
    up: [UpStage; 3],
    up0_conv: Conv,
    up0_bn: BatchNorm,
    up0_res: DownStage,
    out: Conv,
}

impl Generator {
    pub fn new(width: usize, vb: VarBuilder) -> Result<Self> {
        let s = |c| scaled(c, width);
        let h = s(64);
        Ok(Self {
            map_in: conv3(3, s(16), vb.pp("map_in"))?,
            point_in: conv3(3, s(16), vb.pp("point_in"))?,
            noise_in: conv3(1, s(32), vb.pp("noise_in"))?,
            down: [
                DownStage::new(s(16) + s(16) + s(32), h, false, vb.pp("down0"))?,
                DownStage::new(h, 2 * h, true, vb.pp("down1"))?,
                DownStage::new(2 * h, 4 * h, true, vb.pp("down2"))?,
                DownStage::new(4 * h, 8 * h, true, vb.pp("down3"))?,
            ],
            up: [
                UpStage::new(8 * h, 4 * h, vb.pp("up3"))?,
                UpStage::new(4 * h, 2 * h, vb.pp("up2"))?,
                UpStage::new(2 * h, h, vb.pp("up1"))?,
            ],
            up0_conv: conv3(2 * h, h / 2, vb.pp("up0").pp("conv"))?,
            up0_bn: bn(h / 2, vb.pp("up0").pp("bn"))?,
            up0_res: DownStage::new(h / 2, h / 2, false, vb.pp("up0"))?,
            out: conv(h / 2, 3, 1, 1, 0, vb.pp("out"))?,
        })
    }

    pub fn forward_t(&self, map: &Tensor, point: &Tensor, noise: &Tensor, train: bool) -> Result<Tensor> {
        let m = rectifier(&self.map_in.forward(map)?, 0.0)?;
        let p = rectifier(&self.point_in.forward(point)?, 0.0)?;
        let n = rectifier(&self.noise_in.forward(noise)?, 0.0)?;
        let x = Tensor::cat(&[&m, &p, &n], 1)?;
        let d0 = self.down[0].forward_t(&x, train)?;
        let mut y = d0.clone();
        for stage in &self.down[1..] {
            y = stage.forward_t(&y, train)?;
        }
        for stage in &self.up {
            y = stage.forward_t(&y, train)?;
        }
        // The one skip, at the last up stage: [up1 output, down0 output].
        let y = Tensor::cat(&[&y, &d0], 1)?;
        let y = self.up0_bn.forward_act(&self.up0_conv.forward(&y)?, train, Activation::Relu)?;
        let y = self.up0_res.forward_t(&y, train)?;
        self.out.forward(&y)?.tanh()
    }
}

impl Generator {
    /// The inference path: the function `forward_t(.., false)` computes, with every batch norm
    /// and rectifier run inside the convolution before it (one pass instead of three). It
    /// builds no graph, so nothing it returns has a gradient — the counterpart of PyTorch's
    /// `eval()` under `no_grad()`.
    pub fn infer(&self, map: &Tensor, point: &Tensor, noise: &Tensor) -> Result<Tensor> {
        let m = self.map_in.infer_rectified(map, 0.0)?;
        let p = self.point_in.infer_rectified(point, 0.0)?;
        let n = self.noise_in.infer_rectified(noise, 0.0)?;
        let x = Tensor::cat(&[&m, &p, &n], 1)?;
        let d0 = self.down[0].infer(&x)?;
        let mut y = d0.clone();
        for stage in &self.down[1..] {
            y = stage.infer(&y)?;
        }
        for stage in &self.up {
            y = stage.infer(&y)?;
        }
        let y = Tensor::cat(&[&y, &d0], 1)?;
        let y = self.up0_conv.infer(&y, &self.up0_bn.epilogue(Activation::Relu)?)?;
        let y = self.up0_res.infer(&y)?;
        self.out.infer_rectified(&y, 1.0)?.tanh()
    }
}

/// Which conditioning image a discriminator looks at beside the region.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DiscriminatorKind {
    /// D_map(map, region): branch widths 32 and 32.
    Map,
    /// D_point(point, region): branch widths 48 and 16.
    Point,
}

/// D(condition, region) → one logit per sample. Self-attention after the first layer (on each
/// input branch, 32×32) and after the third (8×8).
#[derive(Debug, Clone)]
pub struct Discriminator {
    in_a: Conv,
    in_a_bn: BatchNorm,
    in_b: Conv,
    attn_a: SelfAttention,
    attn_b: SelfAttention,
    down1: (Conv, BatchNorm),
    down2: (Conv, BatchNorm),
    attn3: SelfAttention,
    down3: (Conv, BatchNorm),
    out: Conv,
}

const SLOPE: f64 = 0.2;

impl Discriminator {
    pub fn new(kind: DiscriminatorKind, width: usize, vb: VarBuilder) -> Result<Self> {
        let s = |c| scaled(c, width);
        let (a, b) = match kind {
            DiscriminatorKind::Map => (s(32), s(32)),
            DiscriminatorKind::Point => (s(48), s(16)),
        };
        let h = s(64);
        let stage = |c_in, c_out, name: &str| -> Result<(Conv, BatchNorm)> {
            Ok((conv4s2(c_in, c_out, vb.pp(name).pp("conv"))?, bn(c_out, vb.pp(name).pp("bn"))?))
        };
        Ok(Self {
            in_a: conv4s2(3, a, vb.pp("in_a").pp("conv"))?,
            in_a_bn: bn(a, vb.pp("in_a").pp("bn"))?,
            in_b: conv4s2(3, b, vb.pp("in_b").pp("conv"))?,
            attn_a: SelfAttention::new(a, vb.pp("attn_a"))?,
            attn_b: SelfAttention::new(b, vb.pp("attn_b"))?,
            down1: stage(a + b, 2 * h, "down1")?,
            down2: stage(2 * h, 4 * h, "down2")?,
            attn3: SelfAttention::new(4 * h, vb.pp("attn3"))?,
            down3: stage(4 * h, 8 * h, "down3")?,
            out: conv(8 * h, 1, 4, 1, 0, vb.pp("out"))?,
        })
    }

    /// Logits, shape (batch,).
    pub fn forward_t(&self, condition: &Tensor, region: &Tensor, train: bool) -> Result<Tensor> {
        let lrelu = Activation::LeakyRelu(SLOPE);
        let stage = |(conv, bn): &(Conv, BatchNorm), x: &Tensor| bn.forward_act(&conv.forward(x)?, train, lrelu);
        let a = self.in_a_bn.forward_act(&self.in_a.forward(condition)?, train, lrelu)?;
        let b = rectifier(&self.in_b.forward(region)?, SLOPE)?;
        let x = Tensor::cat(&[&self.attn_a.forward(&a)?, &self.attn_b.forward(&b)?], 1)?;
        let x = stage(&self.down1, &x)?;
        let x = stage(&self.down2, &x)?;
        let x = self.attn3.forward(&x)?;
        let x = stage(&self.down3, &x)?;
        let logits = self.out.forward(&x)?;
        logits.flatten_all()
    }
}

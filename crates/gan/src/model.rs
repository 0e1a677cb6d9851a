//! The generator and the two discriminators of PathGAN tag 2.0 (the paper's architecture), at a
//! configurable width `h` (64 in the paper; every channel count scales by h/64), and the `fast`
//! preset's shallow generator, built for one-core latency (issue 27).

use crate::layers::{Activation, BatchNorm, Conv, DownStage, SelfAttention, UpStage, bn, conv, conv3, conv4s2};
use candle_core::{Module, ModuleT, Result, Tensor};
use candle_nn::VarBuilder;
use lodestar_kernels::rectifier;

fn scaled(c: usize, width: usize) -> usize {
    (c * width / 64).max(1)
}

/// G(map, point, noise) → region image, all 64×64 (3, 3, 1 channels in; 3 out, tanh): PathGAN's
/// network or the fast one. Both take and give the same images, so the trainer, the
/// discriminators and the predictor do not know which they hold.
#[derive(Debug, Clone)]
pub enum Generator {
    PathGan(PathGanGenerator),
    Fast(FastGenerator),
}

impl Generator {
    /// PathGAN's generator at width `width`.
    pub fn new(width: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self::PathGan(PathGanGenerator::new(width, vb)?))
    }

    /// The fast generator at base width `width`.
    pub fn fast(width: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self::Fast(FastGenerator::new(width, vb)?))
    }

    pub fn forward_t(&self, map: &Tensor, point: &Tensor, noise: &Tensor, train: bool) -> Result<Tensor> {
        match self {
            Self::PathGan(g) => g.forward_t(map, point, noise, train),
            Self::Fast(g) => g.forward_t(map, point, noise, train),
        }
    }

    /// The inference path: what `forward_t(.., false)` computes, with every batch norm and
    /// rectifier run inside the convolution before it, and no graph.
    pub fn infer(&self, map: &Tensor, point: &Tensor, noise: &Tensor) -> Result<Tensor> {
        self.infer_logits(map, point, noise)?.tanh()
    }

    /// [`Generator::infer`] before its final tanh, for a caller that needs only some channels
    /// (the region read-out uses red and blue; tanh is a tenth of the `fast` preset's query).
    pub fn infer_logits(&self, map: &Tensor, point: &Tensor, noise: &Tensor) -> Result<Tensor> {
        match self {
            Self::PathGan(g) => g.infer_logits(map, point, noise),
            Self::Fast(g) => g.infer_logits(map, point, noise),
        }
    }
}

/// PathGAN 2.0's generator: 64×64 in and out, eight stages of two residual blocks down to 8×8
/// and back, one skip at 64×64.
#[derive(Debug, Clone)]
pub struct PathGanGenerator {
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

impl PathGanGenerator {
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

impl PathGanGenerator {
    /// The inference path before its final tanh: the function `forward_t(.., false)` computes,
    /// with every batch norm and rectifier run inside the convolution before it (one pass
    /// instead of three). It builds no graph, so nothing it returns has a gradient — the
    /// counterpart of PyTorch's `eval()` under `no_grad()`.
    pub fn infer_logits(&self, map: &Tensor, point: &Tensor, noise: &Tensor) -> Result<Tensor> {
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
        self.out.infer_rectified(&y, 1.0)
    }
}

/// The `fast` preset's generator, for a planning query's latency on one core. PathGAN's, even
/// at `tiny` width, spends most of its time at 64×64 and in 43 small convolutions; this one has
/// 23. It reads the three inputs with one halving convolution (only the last two layers run at
/// 64×64), has one residual block per stage instead of two, goes one level deeper (4×4, so every
/// output pixel sees the whole map) and sums a U-Net skip into each up stage instead of
/// concatenating. Channels: w at 32×32, 2w at 16×16, 4w at 8×8, 8w at 4×4, w/2 at 64×64.
#[derive(Debug, Clone)]
pub struct FastGenerator {
    stem: Conv,
    stem_bn: BatchNorm,
    down: [DownStage; 4],
    up: [UpStage; 3],
    head: UpStage,
    out: Conv,
}

impl FastGenerator {
    pub fn new(width: usize, vb: VarBuilder) -> Result<Self> {
        let w = width.max(2);
        Ok(Self {
            stem: conv4s2(3 + 3 + 1, w, vb.pp("stem").pp("conv"))?,
            stem_bn: bn(w, vb.pp("stem").pp("bn"))?,
            down: [
                DownStage::with_blocks(w, w, false, 1, vb.pp("down0"))?,
                DownStage::with_blocks(w, 2 * w, true, 1, vb.pp("down1"))?,
                DownStage::with_blocks(2 * w, 4 * w, true, 1, vb.pp("down2"))?,
                DownStage::with_blocks(4 * w, 8 * w, true, 1, vb.pp("down3"))?,
            ],
            up: [
                UpStage::with_blocks(8 * w, 4 * w, 1, vb.pp("up3"))?,
                UpStage::with_blocks(4 * w, 2 * w, 1, vb.pp("up2"))?,
                UpStage::with_blocks(2 * w, w, 1, vb.pp("up1"))?,
            ],
            head: UpStage::with_blocks(w, w / 2, 0, vb.pp("head"))?,
            out: conv3(w / 2, 3, vb.pp("out"))?,
        })
    }

    pub fn forward_t(&self, map: &Tensor, point: &Tensor, noise: &Tensor, train: bool) -> Result<Tensor> {
        let x = Tensor::cat(&[map, point, noise], 1)?;
        let x = self.stem_bn.forward_act(&self.stem.forward(&x)?, train, Activation::Relu)?;
        let mut skips = Vec::with_capacity(3);
        let mut y = x;
        for stage in &self.down {
            y = stage.forward_t(&y, train)?;
            skips.push(y.clone());
        }
        skips.pop();
        for stage in &self.up {
            y = stage.forward_skip(&y, skips.pop().as_ref(), train)?;
        }
        let y = self.head.forward_skip(&y, None, train)?;
        self.out.forward(&y)?.tanh()
    }

    /// Inference before the final tanh, as [`PathGanGenerator::infer_logits`].
    pub fn infer_logits(&self, map: &Tensor, point: &Tensor, noise: &Tensor) -> Result<Tensor> {
        let x = Tensor::cat(&[map, point, noise], 1)?;
        let x = self.stem.infer(&x, &self.stem_bn.epilogue(Activation::Relu)?)?;
        let mut skips = Vec::with_capacity(3);
        let mut y = x;
        for stage in &self.down {
            y = stage.infer(&y)?;
            skips.push(y.clone());
        }
        skips.pop();
        for stage in &self.up {
            y = stage.infer_skip(&y, skips.pop().as_ref())?;
        }
        let y = self.head.infer_skip(&y, None)?;
        self.out.infer_rectified(&y, 1.0)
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

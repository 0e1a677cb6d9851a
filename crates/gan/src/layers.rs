//! Building blocks: residual blocks, SAGAN self-attention, down and up stages.

use candle_core::{D, Module, ModuleT, Result, Tensor};
use candle_nn::{BatchNorm, Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig, PReLU, VarBuilder};

/// A 3×3 convolution, stride 1, padding 1, with bias.
pub fn conv3(c_in: usize, c_out: usize, vb: VarBuilder) -> Result<Conv2d> {
    candle_nn::conv2d(c_in, c_out, 3, Conv2dConfig { padding: 1, ..Default::default() }, vb)
}

/// A 4×4 convolution, stride 2, padding 1 (halves the side), with bias.
pub fn conv4s2(c_in: usize, c_out: usize, vb: VarBuilder) -> Result<Conv2d> {
    candle_nn::conv2d(c_in, c_out, 4, Conv2dConfig { padding: 1, stride: 2, ..Default::default() }, vb)
}

/// A 4×4 transposed convolution, stride 2, padding 1 (doubles the side), with bias.
pub fn convt4s2(c_in: usize, c_out: usize, vb: VarBuilder) -> Result<ConvTranspose2d> {
    candle_nn::conv_transpose2d(
        c_in,
        c_out,
        4,
        ConvTranspose2dConfig { padding: 1, stride: 2, ..Default::default() },
        vb,
    )
}

pub fn bn(c: usize, vb: VarBuilder) -> Result<BatchNorm> {
    candle_nn::batch_norm(c, candle_nn::BatchNormConfig::default(), vb)
}

/// Conv3×3 → BN → PReLU → Conv3×3 → BN, plus the input. (PathGAN adds the input a second time
/// around each block, `F(x) + 2x`; the paper's residual cell does not, and neither does lodestar.)
#[derive(Debug, Clone)]
pub struct ResBlock {
    conv1: Conv2d,
    bn1: BatchNorm,
    prelu: PReLU,
    conv2: Conv2d,
    bn2: BatchNorm,
}

impl ResBlock {
    pub fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            conv1: conv3(c, c, vb.pp("conv1"))?,
            bn1: bn(c, vb.pp("bn1"))?,
            prelu: candle_nn::prelu(None, vb.pp("prelu"))?,
            conv2: conv3(c, c, vb.pp("conv2"))?,
            bn2: bn(c, vb.pp("bn2"))?,
        })
    }
}

impl ModuleT for ResBlock {
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let y = self.conv1.forward(x)?.apply_t(&self.bn1, train)?;
        let y = self.prelu.forward(&y)?;
        let y = self.conv2.forward(&y)?.apply_t(&self.bn2, train)?;
        y + x
    }
}

/// SAGAN self-attention: query and key 1×1 to max(1, C/8), value 1×1 to C, softmax over the
/// keys, `γ·out + x` with a learnable γ that starts at 0 (so the block starts as the identity).
#[derive(Debug, Clone)]
pub struct SelfAttention {
    query: Conv2d,
    key: Conv2d,
    value: Conv2d,
    gamma: Tensor,
}

pub fn qk_channels(c: usize) -> usize {
    (c / 8).max(1)
}

impl SelfAttention {
    pub fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        let c8 = qk_channels(c);
        Ok(Self {
            query: candle_nn::conv2d(c, c8, 1, Default::default(), vb.pp("query"))?,
            key: candle_nn::conv2d(c, c8, 1, Default::default(), vb.pp("key"))?,
            value: candle_nn::conv2d(c, c, 1, Default::default(), vb.pp("value"))?,
            gamma: vb.get_with_hints(1, "gamma", candle_nn::Init::Const(0.0))?,
        })
    }
}

impl Module for SelfAttention {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let n = h * w;
        let q = self.query.forward(x)?.reshape((b, (), n))?; // B×C'×N
        let k = self.key.forward(x)?.reshape((b, (), n))?; // B×C'×N
        let v = self.value.forward(x)?.reshape((b, c, n))?; // B×C×N
        let energy = q.transpose(1, 2)?.contiguous()?.matmul(&k)?; // B×N×N
        // Composed softmax: Candle's fused `softmax_last_dim` has no backward pass, which would
        // silently leave query and key untrained.
        let attn = candle_nn::ops::softmax(&energy, D::Minus1)?;
        let out = v.matmul(&attn.transpose(1, 2)?.contiguous()?)?.reshape((b, c, h, w))?;
        out.broadcast_mul(&self.gamma)? + x
    }
}

/// An optional halving convolution (Conv k4 s2 → BN → ReLU), then two residual blocks.
#[derive(Debug, Clone)]
pub struct DownStage {
    down: Option<(Conv2d, BatchNorm)>,
    res: [ResBlock; 2],
}

impl DownStage {
    pub fn new(c_in: usize, c_out: usize, halve: bool, vb: VarBuilder) -> Result<Self> {
        let down = if halve { Some((conv4s2(c_in, c_out, vb.pp("conv"))?, bn(c_out, vb.pp("bn"))?)) } else { None };
        Ok(Self { down, res: [ResBlock::new(c_out, vb.pp("res0"))?, ResBlock::new(c_out, vb.pp("res1"))?] })
    }
}

impl ModuleT for DownStage {
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let mut y = match &self.down {
            Some((conv, bn)) => conv.forward(x)?.apply_t(bn, train)?.relu()?,
            None => x.clone(),
        };
        for r in &self.res {
            y = r.forward_t(&y, train)?;
        }
        Ok(y)
    }
}

/// A doubling transposed convolution (ConvT k4 s2 → BN → ReLU), then two residual blocks.
#[derive(Debug, Clone)]
pub struct UpStage {
    up: ConvTranspose2d,
    bn: BatchNorm,
    res: [ResBlock; 2],
}

impl UpStage {
    pub fn new(c_in: usize, c_out: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            up: convt4s2(c_in, c_out, vb.pp("conv"))?,
            bn: bn(c_out, vb.pp("bn"))?,
            res: [ResBlock::new(c_out, vb.pp("res0"))?, ResBlock::new(c_out, vb.pp("res1"))?],
        })
    }
}

impl ModuleT for UpStage {
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let mut y = self.up.forward(x)?.apply_t(&self.bn, train)?.relu()?;
        for r in &self.res {
            y = r.forward_t(&y, train)?;
        }
        Ok(y)
    }
}

/// Mean over every element.
pub fn mean_all(x: &Tensor) -> Result<Tensor> {
    x.flatten_all()?.mean(D::Minus1)
}

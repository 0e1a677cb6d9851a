//! Building blocks: residual blocks, SAGAN self-attention, down and up stages.

use candle_core::Var;
use candle_core::{D, DType, Module, ModuleT, Result, Tensor};
use candle_nn::{Conv2dConfig, ConvTranspose2dConfig, VarBuilder};
pub use lodestar_kernels::{Activation, Epilogue};

/// A convolution or transposed convolution. Its variables are made by `candle_nn` (so the
/// initialisation and checkpoint keys, `weight` and `bias`, are Candle's), and it runs on
/// `lodestar-kernels`' im2col + GEMM kernels, whose backward passes are GEMMs too.
#[derive(Debug, Clone)]
pub struct Conv {
    weight: Tensor,
    bias: Option<Tensor>,
    stride: usize,
    padding: usize,
    transposed: bool,
}

impl Module for Conv {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        if self.transposed {
            lodestar_kernels::conv_transpose2d(x, &self.weight, self.bias.as_ref(), self.stride, self.padding)
        } else {
            lodestar_kernels::conv2d(x, &self.weight, self.bias.as_ref(), self.stride, self.padding)
        }
    }
}

impl Conv {
    /// Inference: `rectify((conv(x) + bias)·scale + shift)` per output channel in one pass, with
    /// no graph (no gradients).
    pub fn infer(&self, x: &Tensor, epilogue: &Epilogue) -> Result<Tensor> {
        self.infer_add(x, epilogue, None)
    }

    /// `infer`, plus `residual` (shaped like the output) in the same pass.
    pub fn infer_add(&self, x: &Tensor, epilogue: &Epilogue, residual: Option<&Tensor>) -> Result<Tensor> {
        let (b, w, (s, p)) = (self.bias.as_ref(), &self.weight, (self.stride, self.padding));
        if self.transposed {
            lodestar_kernels::conv_transpose2d_infer(x, w, b, s, p, epilogue, residual)
        } else {
            lodestar_kernels::conv2d_infer(x, w, b, s, p, epilogue, residual)
        }
    }

    /// `infer` with a rectifier alone (slope 1: none).
    pub fn infer_rectified(&self, x: &Tensor, slope: f64) -> Result<Tensor> {
        let (a, b, _, _) = self.weight.dims4()?;
        self.infer(x, &Epilogue::rectifier(if self.transposed { b } else { a }, slope))
    }
}

/// A k×k convolution with bias.
pub fn conv(c_in: usize, c_out: usize, k: usize, stride: usize, padding: usize, vb: VarBuilder) -> Result<Conv> {
    let layer = candle_nn::conv2d(c_in, c_out, k, Conv2dConfig { padding, stride, ..Default::default() }, vb)?;
    Ok(Conv { weight: layer.weight().clone(), bias: layer.bias().cloned(), stride, padding, transposed: false })
}

/// A 3×3 convolution, stride 1, padding 1, with bias.
pub fn conv3(c_in: usize, c_out: usize, vb: VarBuilder) -> Result<Conv> {
    conv(c_in, c_out, 3, 1, 1, vb)
}

/// A 4×4 convolution, stride 2, padding 1 (halves the side), with bias.
pub fn conv4s2(c_in: usize, c_out: usize, vb: VarBuilder) -> Result<Conv> {
    conv(c_in, c_out, 4, 2, 1, vb)
}

/// A 4×4 transposed convolution, stride 2, padding 1 (doubles the side), with bias.
pub fn convt4s2(c_in: usize, c_out: usize, vb: VarBuilder) -> Result<Conv> {
    let layer = candle_nn::conv_transpose2d(
        c_in,
        c_out,
        4,
        ConvTranspose2dConfig { padding: 1, stride: 2, ..Default::default() },
        vb,
    )?;
    Ok(Conv { weight: layer.weight().clone(), bias: layer.bias().cloned(), stride: 2, padding: 1, transposed: true })
}

/// Batch normalisation with Candle's variables, keys and defaults (`weight`, `bias`,
/// `running_mean`, `running_var`; eps 1e-5, momentum 0.1), run on `lodestar-kernels`' fused
/// kernels. Training normalises with the batch statistics and moves the running averages
/// (the variance unbiased, as Candle and PyTorch do); inference uses the running averages. The
/// rectifier that follows it in every layer runs in the same pass (`forward_act`).
#[derive(Debug, Clone)]
pub struct BatchNorm {
    weight: Tensor,
    bias: Tensor,
    running_mean: Var,
    running_var: Var,
    eps: f64,
    momentum: f64,
}

pub fn bn(c: usize, vb: VarBuilder) -> Result<BatchNorm> {
    let config = candle_nn::BatchNormConfig::default();
    let layer = candle_nn::batch_norm(c, config, vb)?;
    let Some((weight, bias)) = layer.weight_and_bias() else {
        candle_core::bail!("batch norm: the default configuration is affine");
    };
    Ok(BatchNorm {
        weight: weight.clone(),
        bias: bias.clone(),
        // The variables of the VarMap itself (from_tensor on a variable shares its storage), so
        // updates land in checkpoints.
        running_mean: Var::from_tensor(layer.running_mean())?,
        running_var: Var::from_tensor(layer.running_var())?,
        eps: config.eps,
        momentum: layer.momentum(),
    })
}

impl ModuleT for BatchNorm {
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.forward_act(x, train, Activation::Identity)
    }
}

impl BatchNorm {
    /// `act(batch_norm(x))`, fused.
    pub fn forward_act(&self, x: &Tensor, train: bool, act: Activation) -> Result<Tensor> {
        if train {
            let (y, stats) = lodestar_kernels::batch_norm_act_train(x, &self.weight, &self.bias, self.eps, act)?;
            let n = stats.count as f64;
            let m = self.momentum;
            let (dev, dtype) = (x.device(), self.running_mean.dtype());
            let update = |var: &Var, batch: Vec<f64>, correction: f64| -> Result<()> {
                let batch = Tensor::from_vec(batch, var.dims(), dev)?.to_dtype(dtype)?;
                var.set(&((var.as_tensor() * (1.0 - m))? + (batch * (m * correction))?)?)
            };
            update(&self.running_mean, stats.mean, 1.0)?;
            update(&self.running_var, stats.var, if n > 1.0 { n / (n - 1.0) } else { 1.0 })?;
            Ok(y)
        } else {
            let mean = self.running_mean.as_detached_tensor();
            let var = self.running_var.as_detached_tensor();
            let scale = self.weight.broadcast_div(&(var + self.eps)?.sqrt()?)?;
            let shift = (&self.bias - (mean * &scale)?)?;
            lodestar_kernels::channel_affine_act(x, &scale, &shift, act)
        }
    }
}

impl BatchNorm {
    /// This layer in inference mode, and the rectifier after it, as a convolution epilogue.
    pub fn epilogue(&self, act: Activation) -> Result<Epilogue> {
        let values = |t: &Tensor| t.flatten_all()?.to_dtype(DType::F64)?.to_vec1::<f64>();
        let (weight, bias) = (values(&self.weight)?, values(&self.bias)?);
        let (mean, var) = (values(self.running_mean.as_tensor())?, values(self.running_var.as_tensor())?);
        let scale: Vec<f64> = weight.iter().zip(&var).map(|(w, v)| w / (v + self.eps).sqrt()).collect();
        let shift = bias.iter().zip(&mean).zip(&scale).map(|((b, m), s)| b - m * s).collect();
        let slope = match (act.fixed_slope(), act) {
            (Some(s), _) => s,
            (None, Activation::PRelu(slope)) => values(slope)?[0],
            (None, _) => candle_core::bail!("batch norm: no slope for {act:?}"),
        };
        Ok(Epilogue { scale, shift, slope })
    }
}

/// Conv3×3 → BN → PReLU → Conv3×3 → BN, plus the input. (PathGAN adds the input a second time
/// around each block, `F(x) + 2x`; the paper's residual cell does not, and neither does lodestar.)
#[derive(Debug, Clone)]
pub struct ResBlock {
    conv1: Conv,
    bn1: BatchNorm,
    /// PReLU's one learned slope (`prelu.weight`, as `candle_nn::prelu` names it).
    prelu: Tensor,
    conv2: Conv,
    bn2: BatchNorm,
}

impl ResBlock {
    pub fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            conv1: conv3(c, c, vb.pp("conv1"))?,
            bn1: bn(c, vb.pp("bn1"))?,
            prelu: candle_nn::prelu(None, vb.pp("prelu"))?.weight().clone(),
            conv2: conv3(c, c, vb.pp("conv2"))?,
            bn2: bn(c, vb.pp("bn2"))?,
        })
    }
}

impl ModuleT for ResBlock {
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let y = self.bn1.forward_act(&self.conv1.forward(x)?, train, Activation::PRelu(&self.prelu))?;
        let y = self.conv2.forward(&y)?.apply_t(&self.bn2, train)?;
        y + x
    }
}

impl ResBlock {
    /// Inference, each batch norm and rectifier inside its convolution; no graph.
    pub fn infer(&self, x: &Tensor) -> Result<Tensor> {
        let y = self.conv1.infer(x, &self.bn1.epilogue(Activation::PRelu(&self.prelu))?)?;
        self.conv2.infer_add(&y, &self.bn2.epilogue(Activation::Identity)?, Some(x))
    }
}

/// SAGAN self-attention: query and key 1×1 to max(1, C/8), value 1×1 to C, softmax over the
/// keys, `γ·out + x` with a learnable γ that starts at 0 (so the block starts as the identity).
#[derive(Debug, Clone)]
pub struct SelfAttention {
    query: Conv,
    key: Conv,
    value: Conv,
    gamma: Tensor,
}

pub fn qk_channels(c: usize) -> usize {
    (c / 8).max(1)
}

impl SelfAttention {
    pub fn new(c: usize, vb: VarBuilder) -> Result<Self> {
        let c8 = qk_channels(c);
        Ok(Self {
            query: conv(c, c8, 1, 1, 0, vb.pp("query"))?,
            key: conv(c, c8, 1, 1, 0, vb.pp("key"))?,
            value: conv(c, c, 1, 1, 0, vb.pp("value"))?,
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
        // One fused node: the N×N energies and attention never enter the graph.
        let out = lodestar_kernels::attention(&q, &k, &v)?.reshape((b, c, h, w))?;
        out.broadcast_mul(&self.gamma)? + x
    }
}

/// An optional halving convolution (Conv k4 s2 → BN → ReLU), then residual blocks (two in
/// PathGAN's generator).
#[derive(Debug, Clone)]
pub struct DownStage {
    down: Option<(Conv, BatchNorm)>,
    res: Vec<ResBlock>,
}

/// `blocks` residual blocks of `c` channels, keyed `res0`, `res1`, ….
fn res_blocks(c: usize, blocks: usize, vb: &VarBuilder) -> Result<Vec<ResBlock>> {
    (0..blocks).map(|i| ResBlock::new(c, vb.pp(format!("res{i}")))).collect()
}

impl DownStage {
    /// PathGAN's stage: two residual blocks.
    pub fn new(c_in: usize, c_out: usize, halve: bool, vb: VarBuilder) -> Result<Self> {
        Self::with_blocks(c_in, c_out, halve, 2, vb)
    }

    pub fn with_blocks(c_in: usize, c_out: usize, halve: bool, blocks: usize, vb: VarBuilder) -> Result<Self> {
        let down = if halve { Some((conv4s2(c_in, c_out, vb.pp("conv"))?, bn(c_out, vb.pp("bn"))?)) } else { None };
        Ok(Self { down, res: res_blocks(c_out, blocks, &vb)? })
    }
}

impl ModuleT for DownStage {
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        let mut y = match &self.down {
            Some((conv, bn)) => bn.forward_act(&conv.forward(x)?, train, Activation::Relu)?,
            None => x.clone(),
        };
        for r in &self.res {
            y = r.forward_t(&y, train)?;
        }
        Ok(y)
    }
}

impl DownStage {
    /// Inference, as `ResBlock::infer`.
    pub fn infer(&self, x: &Tensor) -> Result<Tensor> {
        let mut y = match &self.down {
            Some((conv, bn)) => conv.infer(x, &bn.epilogue(Activation::Relu)?)?,
            None => x.clone(),
        };
        for r in &self.res {
            y = r.infer(&y)?;
        }
        Ok(y)
    }
}

/// A doubling transposed convolution (ConvT k4 s2 → BN → ReLU), optionally plus a skip input
/// (the fast generator's U-Net sum), then residual blocks (two in PathGAN's generator).
#[derive(Debug, Clone)]
pub struct UpStage {
    up: Conv,
    bn: BatchNorm,
    res: Vec<ResBlock>,
}

impl UpStage {
    /// PathGAN's stage: two residual blocks.
    pub fn new(c_in: usize, c_out: usize, vb: VarBuilder) -> Result<Self> {
        Self::with_blocks(c_in, c_out, 2, vb)
    }

    pub fn with_blocks(c_in: usize, c_out: usize, blocks: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            up: convt4s2(c_in, c_out, vb.pp("conv"))?,
            bn: bn(c_out, vb.pp("bn"))?,
            res: res_blocks(c_out, blocks, &vb)?,
        })
    }

    /// `res(relu(bn(up(x))) + skip)`.
    pub fn forward_skip(&self, x: &Tensor, skip: Option<&Tensor>, train: bool) -> Result<Tensor> {
        let mut y = self.bn.forward_act(&self.up.forward(x)?, train, Activation::Relu)?;
        if let Some(skip) = skip {
            y = (y + skip)?;
        }
        for r in &self.res {
            y = r.forward_t(&y, train)?;
        }
        Ok(y)
    }

    /// Inference of [`UpStage::forward_skip`], the skip added inside the convolution's pass.
    pub fn infer_skip(&self, x: &Tensor, skip: Option<&Tensor>) -> Result<Tensor> {
        let mut y = self.up.infer_add(x, &self.bn.epilogue(Activation::Relu)?, skip)?;
        for r in &self.res {
            y = r.infer(&y)?;
        }
        Ok(y)
    }
}

impl ModuleT for UpStage {
    fn forward_t(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.forward_skip(x, None, train)
    }
}

impl UpStage {
    /// Inference, as `ResBlock::infer`.
    pub fn infer(&self, x: &Tensor) -> Result<Tensor> {
        self.infer_skip(x, None)
    }
}

/// Mean over every element.
pub fn mean_all(x: &Tensor) -> Result<Tensor> {
    x.flatten_all()?.mean(D::Minus1)
}

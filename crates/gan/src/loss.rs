//! Losses: numerically stable BCE with logits, the discriminator losses, and the generator loss
//! with the paper's dynamic weighting.

use crate::layers::mean_all;
use candle_core::{Result, Tensor};

/// Mean binary cross-entropy with logits against a constant target:
/// `max(x, 0) − x·t + log(1 + e^−|x|)`, which never overflows (Candle's built-in takes the
/// sigmoid first and does).
pub fn bce_with_logits(logits: &Tensor, target: f64) -> Result<Tensor> {
    let softplus = (logits.abs()?.neg()?.exp()? + 1.0)?.log()?;
    let per = ((logits.relu()? - (logits * target)?)? + softplus)?;
    mean_all(&per)
}

/// A discriminator's loss: `(BCE(D(real), 1) + BCE(D(fake), 0)) / 2`.
pub fn discriminator_loss(real_logits: &Tensor, fake_logits: &Tensor) -> Result<Tensor> {
    (bce_with_logits(real_logits, 1.0)? + bce_with_logits(fake_logits, 0.0)?)? * 0.5
}

/// The dynamic weights `(α1, α2)` from the current discriminator losses, taken as constants:
/// `α1 = k·L_Dmap / (L_Dpoint + k·L_Dmap)`, `α2 = L_Dpoint / (L_Dpoint + k·L_Dmap)`.
pub fn dynamic_weights(l_dmap: f64, l_dpoint: f64, k: f64) -> (f64, f64) {
    let denom = l_dpoint + k * l_dmap;
    if denom.is_nan() || denom <= 0.0 {
        // Both discriminators perfect (or a NaN upstream): weigh the two terms by k alone.
        return (k / (1.0 + k), 1.0 / (1.0 + k));
    }
    (k * l_dmap / denom, l_dpoint / denom)
}

/// Optional pixel loss against the ground truth (both images in [−1, 1]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PixelLoss {
    L1,
    Mse,
    /// Binary cross-entropy of each channel read as a probability, `q = (y + 1) / 2` against
    /// `t = (real + 1) / 2`. Through the generator's tanh its gradient is `2(q − t)` per
    /// pre-activation, so unlike MSE it does not vanish on a confidently wrong pixel.
    Bce,
}

/// Probabilities are kept this far from 0 and 1, so `ln` stays finite in f32.
const BCE_CLAMP: f64 = 1e-6;

/// Mean BCE of `fake` against `real`, both in [−1, 1] (see [`PixelLoss::Bce`]).
fn pixel_bce(fake: &Tensor, real: &Tensor) -> Result<Tensor> {
    let q = ((fake + 1.0)? * 0.5)?.clamp(BCE_CLAMP, 1.0 - BCE_CLAMP)?;
    let t = ((real + 1.0)? * 0.5)?;
    let one_minus_q = q.affine(-1.0, 1.0)?;
    let one_minus_t = t.affine(-1.0, 1.0)?;
    let per = ((t * q.log()?)? + (one_minus_t * one_minus_q.log()?)?)?;
    mean_all(&per.neg()?)
}

/// The generator loss parts.
#[derive(Debug, Clone)]
pub struct GeneratorLoss {
    pub total: Tensor,
    pub adversarial_map: f64,
    pub adversarial_point: f64,
    pub pixel: f64,
    pub alpha1: f64,
    pub alpha2: f64,
}

/// `α1·BCE(D_map(G), 1) + α2·BCE(D_point(G), 1) [+ λ·pixel(G, real)]`.
pub fn generator_loss(
    d_map_fake: &Tensor,
    d_point_fake: &Tensor,
    weights: (f64, f64),
    pixel: Option<(PixelLoss, f64, &Tensor, &Tensor)>,
) -> Result<GeneratorLoss> {
    let lm = bce_with_logits(d_map_fake, 1.0)?;
    let lp = bce_with_logits(d_point_fake, 1.0)?;
    let mut total = ((&lm * weights.0)? + (&lp * weights.1)?)?;
    let mut pixel_value = 0.0;
    if let Some((kind, lambda, fake, real)) = pixel
        && lambda > 0.0
    {
        let p = match kind {
            PixelLoss::L1 => mean_all(&(fake - real)?.abs()?)?,
            PixelLoss::Mse => mean_all(&(fake - real)?.sqr()?)?,
            PixelLoss::Bce => pixel_bce(fake, real)?,
        };
        pixel_value = p.to_scalar::<f32>()? as f64;
        total = (total + (p * lambda)?)?;
    }
    Ok(GeneratorLoss {
        adversarial_map: lm.to_scalar::<f32>()? as f64,
        adversarial_point: lp.to_scalar::<f32>()? as f64,
        pixel: pixel_value,
        alpha1: weights.0,
        alpha2: weights.1,
        total,
    })
}

//! Validation: the generator's thresholded predictions on held-out items, scored by IoU and
//! Dice, with the first predictions kept for the sheet.

use crate::loader::{Item, Position, assemble};
use crate::metrics::{ValRecord, predictions_sheet};
use crate::tensorboard::wall_time;
use crate::train::TrainError;
use candle_core::Device;
use lodestar_gan::{Gan, ModelConfig};
use lodestar_world::RegionMask;
use lodestar_world::raster::MODEL_SIZE;

/// A validation pass: mean IoU and Dice of the generator's thresholded predictions on held-out
/// items, and the first predictions for the sheet.
#[derive(Debug, Clone)]
pub struct Validation {
    pub iou: f64,
    pub dice: f64,
    pub examples: Vec<RegionMask>,
}

/// How many predictions a validation keeps for its sheet.
const SHEET_ROWS: usize = 6;

/// Validates the generator on held-out items.
pub fn validate(gan: &Gan, items: &[Item], model: &ModelConfig, device: &Device) -> Result<Validation, TrainError> {
    if items.is_empty() {
        return Ok(Validation { iou: f64::NAN, dice: f64::NAN, examples: Vec::new() });
    }
    let s = MODEL_SIZE as usize;
    let (mut iou, mut dice, mut examples) = (0.0, 0.0, Vec::new());
    for chunk in items.chunks(32) {
        let b = assemble(chunk, model.point_radius, Position::default(), 0);
        let [map, point, noise, _] = b.tensors(device)?;
        let out = gan.generator.model.infer(&map, &point, &noise)?;
        let out = out.flatten_all()?.to_device(&Device::Cpu)?.to_vec1::<f32>()?;
        for (i, item) in chunk.iter().enumerate() {
            let pred =
                RegionMask::from_model_image(&out[i * 3 * s * s..(i + 1) * 3 * s * s], MODEL_SIZE, model.threshold);
            iou += pred.iou(&item.region);
            dice += pred.dice(&item.region);
            if examples.len() < SHEET_ROWS {
                examples.push(pred);
            }
        }
    }
    Ok(Validation { iou: iou / items.len() as f64, dice: dice / items.len() as f64, examples })
}

/// A validation's metrics line and predictions sheet.
pub(crate) fn validation_record(step: u64, v: &Validation, items: &[Item]) -> (ValRecord, image::RgbImage) {
    let record = ValRecord { step, wall_time: wall_time(), iou: v.iou, dice: v.dice, samples: items.len() };
    (record, predictions_sheet(items, &v.examples))
}

//! Inference: a trained generator turns (map, start, goal) into a region a planner samples from.

use crate::checkpoint::{CheckpointError, load};
use crate::gan::Gan;
use crate::preset::Conditioning;
use crate::preset::Preset;
use candle_core::{Device, Tensor};
use lodestar_world::raster::{MODEL_SIZE, ModelImage, map_image, points_image, poses_image};
use lodestar_world::{Grid, Point, Pose, RegionMask, Repair};
use rand::Rng;
use std::path::Path;

/// A predicted region: the 64×64 mask and the map-resolution free cells it covers.
#[derive(Debug, Clone)]
pub struct Region {
    pub mask: RegionMask,
    /// Indices `y * width + x` of free map cells in the region (what heuristic RRT* samples).
    pub cells: Vec<u32>,
    /// The network's own output: its pixels below the neutral cut 0 (the sign of its tanh),
    /// before the post-processing, the checkpoint's threshold and repair (equal to `mask` with
    /// threshold 0 and no repair).
    pub raw: RegionMask,
}

/// The seeded 1×64×64 noise image of a sample: U[0, 1), as the paper's implementation draws it.
pub fn noise_image(seed: u64, path: &[u64]) -> Vec<f32> {
    let mut rng = lodestar_world::rng::stream(seed, path);
    (0..(MODEL_SIZE * MODEL_SIZE)).map(|_| rng.random::<f32>()).collect()
}

/// A generator loaded for inference.
#[derive(Debug)]
pub struct RegionPredictor {
    gan: Gan,
    device: Device,
    /// Pixels with (R + B)/2 below this (in [-1, 1]) are in the region: 0 takes the network's
    /// own cut, a negative value only the pixels it is confident of.
    pub threshold: f32,
    pub point_radius: u32,
    /// Applied after thresholding; `Region::raw` keeps the output before both.
    pub repair: Repair,
    /// Whether the generator was trained on poses (a car's) or points.
    pub conditioning: Conditioning,
    /// The checkpoint's `meta.json` as read by [`RegionPredictor::load`] (`None` without one).
    pub meta: Option<crate::checkpoint::ModelMeta>,
}

impl RegionPredictor {
    /// Loads `dir/generator.safetensors` (the preset comes from its metadata), read as
    /// `dir/meta.json`'s model config says (threshold, point radius, repair) when there is one.
    pub fn load(dir: &Path) -> Result<Self, CheckpointError> {
        let path = dir.join(lodestar_checkpoint::GENERATOR);
        let bytes = std::fs::read(&path).map_err(|source| CheckpointError::Io { path: path.clone(), source })?;
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)
            .map_err(|e| CheckpointError::Format { path: path.clone(), message: e.to_string() })?;
        let name = header.metadata().as_ref().and_then(|m| m.get("preset").cloned()).unwrap_or_default();
        let preset: Preset = name.parse().map_err(|message| CheckpointError::Format { path: path.clone(), message })?;
        let device = Device::Cpu;
        let gan =
            Gan::new(preset, 0, &device).map_err(|source| CheckpointError::Candle { path: path.clone(), source })?;
        load(&gan.generator.vars, &path, preset)?;
        let mut predictor = Self {
            gan,
            device,
            threshold: 0.0,
            point_radius: 1,
            repair: Repair::None,
            conditioning: Conditioning::Point,
            meta: None,
        };
        // The checkpoint says how its generator is read: threshold, point radius, repair.
        if let Some(meta) = crate::checkpoint::ModelMeta::load_if_present(dir)? {
            if meta.model.preset != preset {
                return Err(CheckpointError::Preset {
                    path: dir.join(lodestar_checkpoint::META),
                    found: meta.model.preset.name().to_owned(),
                    expected: preset,
                });
            }
            predictor.threshold = meta.model.threshold;
            predictor.point_radius = meta.model.point_radius;
            predictor.repair = meta.model.repair;
            predictor.conditioning = meta.model.conditioning;
            predictor.meta = Some(meta);
        }
        Ok(predictor)
    }

    /// From networks already in memory (e.g. during training).
    pub fn from_gan(gan: Gan) -> Self {
        Self {
            gan,
            device: Device::Cpu,
            threshold: 0.0,
            point_radius: 1,
            repair: Repair::None,
            conditioning: Conditioning::Point,
            meta: None,
        }
    }

    pub fn preset(&self) -> Preset {
        self.gan.preset
    }

    /// Predicts one region per query, in one batch; query `i` draws its noise from `(seed, [i])`.
    /// A pose-conditioned generator needs headings: give it [`RegionPredictor::predict_poses`].
    pub fn predict_batch(&self, queries: &[(&Grid, Point, Point)], seed: u64) -> candle_core::Result<Vec<Region>> {
        if self.conditioning == Conditioning::Pose {
            return Err(candle_core::Error::Msg(
                "this generator is pose-conditioned (model.conditioning = \"pose\", a car's): it needs start and \
                 goal poses with headings (`lodestar plan --robot car --start X,Y,θ --goal X,Y,θ`)"
                    .into(),
            ));
        }
        let images = queries
            .iter()
            .map(|(grid, start, goal)| {
                points_image(*start, *goal, grid.width(), grid.height(), MODEL_SIZE, self.point_radius)
            })
            .collect();
        let points: Vec<_> = queries.iter().map(|(grid, start, goal)| (*grid, *start, *goal)).collect();
        self.predict_images(&points, images, seed)
    }

    /// [`RegionPredictor::predict_batch`] for start and goal poses: a pose-conditioned generator
    /// sees their headings; a point generator sees their points only (a 2-D region for a car).
    pub fn predict_poses(&self, queries: &[(&Grid, Pose, Pose)], seed: u64) -> candle_core::Result<Vec<Region>> {
        let images = queries
            .iter()
            .map(|(grid, start, goal)| {
                let (w, h) = (grid.width(), grid.height());
                match self.conditioning {
                    Conditioning::Pose => poses_image(*start, *goal, w, h, MODEL_SIZE, self.point_radius),
                    Conditioning::Point => {
                        points_image(start.point(), goal.point(), w, h, MODEL_SIZE, self.point_radius)
                    }
                }
            })
            .collect();
        let points: Vec<_> = queries.iter().map(|(grid, start, goal)| (*grid, start.point(), goal.point())).collect();
        self.predict_images(&points, images, seed)
    }

    fn predict_images(
        &self,
        queries: &[(&Grid, Point, Point)],
        condition: Vec<ModelImage>,
        seed: u64,
    ) -> candle_core::Result<Vec<Region>> {
        let s = MODEL_SIZE as usize;
        let n = queries.len();
        let (mut maps, mut noise) = (Vec::new(), Vec::new());
        for (i, (grid, _, _)) in queries.iter().enumerate() {
            maps.extend(map_image(grid, MODEL_SIZE));
            noise.extend(noise_image(seed, &[i as u64]));
        }
        let points: Vec<f32> = condition.into_iter().flatten().collect();
        let t = |v: Vec<f32>, c: usize| Tensor::from_vec(v, (n, c, s, s), &self.device);
        let logits = self.gan.generator.model.infer_logits(&t(maps, 3)?, &t(points, 3)?, &t(noise, 1)?)?;
        let mut out = logits.flatten_all()?.to_vec1::<f32>()?;
        // The read-out uses red and blue only: their tanh (f32::tanh, Candle's own) is the
        // network's output; green stays a logit, unread.
        for image in out.chunks_exact_mut(3 * s * s) {
            let (red, rest) = image.split_at_mut(s * s);
            for v in red.iter_mut().chain(&mut rest[s * s..]) {
                *v = v.tanh();
            }
        }
        Ok(queries
            .iter()
            .enumerate()
            .map(|(i, (grid, start, goal))| {
                let image = &out[i * 3 * s * s..(i + 1) * 3 * s * s];
                let raw = RegionMask::from_model_image(image, MODEL_SIZE, 0.0);
                let mask = if self.threshold == 0.0 {
                    self.repair.apply(&raw, grid, *start, *goal)
                } else {
                    self.repair.apply(
                        &RegionMask::from_model_image(image, MODEL_SIZE, self.threshold),
                        grid,
                        *start,
                        *goal,
                    )
                };
                let cells = mask.free_cells(grid);
                Region { mask, cells, raw }
            })
            .collect())
    }

    /// One query.
    pub fn predict(&self, grid: &Grid, start: Point, goal: Point, seed: u64) -> candle_core::Result<Region> {
        Ok(self.predict_batch(&[(grid, start, goal)], seed)?.remove(0))
    }
}

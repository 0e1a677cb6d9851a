//! The streaming data loader: reads a dataset's shards through [`Dataset`] (which verifies every
//! shard it reads), shuffles, and turns samples into model-image batches ahead of the trainer.
//!
//! The order is a pure function of (seed, epoch) and the manifest: shards are permuted per
//! epoch, taken `shuffle_window` at a time, and the samples of each window permuted together.
//! Decoding and rasterising run on the rayon pool, but results are collected in plan order, so
//! the thread count never changes a batch. The loader's whole state is a [`Position`].

use lodestar_gan::Conditioning;
use lodestar_shards::{Dataset, DatasetError, RegionKind, Sample};
use lodestar_world::raster::{
    MODEL_SIZE, ModelImage, map_image, points_image, poses_image, region_image, square_symmetry,
};
use lodestar_world::rng::{mix64, stream};
use lodestar_world::{Point, Pose, RegionMask};
use rand::seq::SliceRandom;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};

#[derive(Debug, thiserror::Error)]
pub enum LoaderError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("{location}: {source}")]
    Io { location: String, source: std::io::Error },
    #[error("{location}: `{field}`: {message}")]
    Invalid { location: String, field: &'static str, message: String },
    #[error("{location}: no training sample: every map is held out for validation or has no task")]
    NoTrainingSamples { location: String },
}

impl lodestar_world::Classify for LoaderError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        match self {
            Self::Dataset(d) => d.kind(),
            // Settings that can never work (a bad field, no training sample): do not retry.
            Self::Invalid { .. } | Self::NoTrainingSamples { .. } => lodestar_world::ErrorKind::BadInput,
            Self::Io { .. } => lodestar_world::ErrorKind::Failed,
        }
    }
}

/// Where the loader is: the next sample is number `cursor` of epoch `epoch`'s order (counting
/// held-out samples too, so the position never depends on the split's bookkeeping).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Position {
    pub epoch: u64,
    pub cursor: u64,
}

/// The train/validation split, by map: a map is held out when a hash of (seed, shard, map) falls
/// below the fraction, so every task of a map goes the same way, and a grown dataset keeps the
/// old maps on their side. If the hash picks no map (a tiny dataset), the map with the lowest
/// hash is held out; if it picks all, the highest is kept for training.
#[derive(Debug, Clone)]
pub struct Split {
    seed: u64,
    threshold: u64,
    forced_in: Option<(usize, u32, u32)>,
    forced_out: Option<(usize, u32, u32)>,
}

impl Split {
    pub fn new(dataset: &Dataset, fraction: f64, seed: u64) -> Self {
        let threshold = (fraction.clamp(0.0, 1.0) * u64::MAX as f64) as u64;
        let mut split = Self { seed, threshold, forced_in: None, forced_out: None };
        // Streamed, not collected: a part may hold up to MAX_DATASET_MAPS maps.
        let maps = || {
            dataset
                .shards()
                .iter()
                .flat_map(|s| (0..dataset.maps_per_shard(s.part)).map(move |m| (s.part, s.entry.index, m)))
        };
        let (total, held) =
            maps().fold((0usize, 0usize), |(n, h), (p, s, m)| (n + 1, h + (split.hash(p, s, m) < threshold) as usize));
        if held == 0 {
            split.forced_in = maps().min_by_key(|&(p, s, m)| split.hash(p, s, m));
        } else if held == total && total > 1 {
            split.forced_out = maps().max_by_key(|&(p, s, m)| split.hash(p, s, m));
        }
        split
    }

    fn hash(&self, part: usize, shard: u32, map: u32) -> u64 {
        let h = mix64(mix64(self.seed ^ 0x0073_706c_6974) ^ ((shard as u64) << 32 | map as u64));
        if part == 0 { h } else { mix64(h ^ mix64(part as u64)) }
    }

    /// Whether map `map` of shard `shard` (its index in its part's manifest) of part `part` is
    /// held out.
    pub fn is_validation(&self, part: usize, shard: u32, map: u32) -> bool {
        if self.forced_in == Some((part, shard, map)) {
            return true;
        }
        if self.forced_out == Some((part, shard, map)) {
            return false;
        }
        self.hash(part, shard, map) < self.threshold
    }
}

/// One window of an epoch's plan: the shards (positions in [`Dataset::shards`]) it reads and
/// its samples (shard position, ordinal) in shuffled order.
#[derive(Debug, Clone)]
pub struct Window {
    pub shards: Vec<usize>,
    pub items: Vec<(usize, u64)>,
}

/// The order of epoch `epoch`: a function of (seed, epoch) and the manifests only.
pub fn epoch_plan(dataset: &Dataset, seed: u64, epoch: u64, window: u32) -> Vec<Window> {
    let all = dataset.shards();
    let mut shards: Vec<usize> = (0..all.len()).collect();
    shards.shuffle(&mut stream(seed, &[0x0053_4841_5244, epoch]));
    shards
        .chunks(window.max(1) as usize)
        .enumerate()
        .map(|(w, chunk)| {
            let mut items: Vec<(usize, u64)> =
                chunk.iter().flat_map(|&s| (0..all[s].entry.samples).map(move |o| (s, o))).collect();
            items.shuffle(&mut stream(seed, &[0x5341_4d50_4c45, epoch, w as u64]));
            Window { shards: chunk.to_vec(), items }
        })
        .collect()
}

/// Batches of model images, channel-major, ready for `Tensor::from_vec`.
#[derive(Debug, Clone)]
pub struct Batch {
    pub size: usize,
    /// N×3×64×64 each; noise N×1×64×64.
    pub map: Vec<f32>,
    pub point: Vec<f32>,
    pub noise: Vec<f32>,
    pub region: Vec<f32>,
    /// The loader's position after this batch.
    pub next: Position,
    /// Epoch of the batch's last sample.
    pub epoch: u64,
}

impl Batch {
    /// (map, point, noise, region) tensors on `device`.
    pub fn tensors(&self, device: &candle_core::Device) -> candle_core::Result<[candle_core::Tensor; 4]> {
        let s = MODEL_SIZE as usize;
        let t = |v: &[f32], c: usize| candle_core::Tensor::from_slice(v, (self.size, c, s, s), device);
        Ok([t(&self.map, 3)?, t(&self.point, 3)?, t(&self.noise, 1)?, t(&self.region, 3)?])
    }
}

/// The seeded U[0, 1) noise image of the sample at `cursor` of `epoch` (stateless, so resuming
/// draws the same noise).
pub fn training_noise(seed: u64, epoch: u64, cursor: u64) -> Vec<f32> {
    lodestar_gan::noise_image(seed, &[0x004e_4f49_5345, epoch, cursor])
}

/// A sample reduced to what a batch needs.
#[derive(Debug, Clone)]
pub struct Item {
    pub map_image: Arc<ModelImage>,
    pub start: Point,
    pub goal: Point,
    /// The start and goal headings, for a pose-conditioned model (`None`: a point model).
    pub headings: Option<(f64, f64)>,
    pub map_size: (u32, u32),
    pub region: RegionMask,
    pub family: String,
    pub noise: Vec<f32>,
    /// The symmetry of the square applied to its images (0: none; see `square_symmetry`).
    pub symmetry: u8,
}

/// Builds a batch from items (rasterising in parallel; order kept).
pub fn assemble(items: &[Item], point_radius: u32, next: Position, epoch: u64) -> Batch {
    let images: Vec<(ModelImage, ModelImage, ModelImage)> = items
        .par_iter()
        .map(|it| {
            let (w, h) = it.map_size;
            let points = match it.headings {
                Some((a, b)) => {
                    let pose = |p: Point, theta| Pose::new(p.x, p.y, theta);
                    poses_image(pose(it.start, a), pose(it.goal, b), w, h, MODEL_SIZE, point_radius)
                }
                None => points_image(it.start, it.goal, w, h, MODEL_SIZE, point_radius),
            };
            let turn = |img: &[f32]| square_symmetry(img, MODEL_SIZE, it.symmetry);
            (turn(&it.map_image), turn(&points), turn(&region_image(&it.region)))
        })
        .collect();
    let mut b = Batch {
        size: items.len(),
        map: Vec::new(),
        point: Vec::new(),
        noise: Vec::new(),
        region: Vec::new(),
        next,
        epoch,
    };
    for (it, (m, p, r)) in items.iter().zip(images) {
        b.map.extend(m);
        b.point.extend(p);
        b.region.extend(r);
        b.noise.extend_from_slice(&it.noise);
    }
    b
}

/// A map's identity in a dataset: (part, shard index, map index).
type MapKey = (usize, u32, u32);

fn key(part: usize, s: &Sample) -> MapKey {
    (part, s.shard_index, s.map_index)
}

/// Map images of a set of samples, one per distinct map, computed in parallel.
fn map_images<'a>(samples: impl Iterator<Item = (usize, &'a Sample)>) -> HashMap<MapKey, Arc<ModelImage>> {
    let mut firsts: Vec<(usize, &Sample)> = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for (part, s) in samples {
        if seen.insert(key(part, s)) {
            firsts.push((part, s));
        }
    }
    firsts
        .par_iter()
        .map(|&(part, s)| (key(part, s), Arc::new(map_image(&s.grid, MODEL_SIZE))))
        .collect::<Vec<_>>()
        .into_iter()
        .collect()
}

/// What the loader keeps of a training sample between decoding its shard and its batch: the map
/// reduced to its model image (shared by the samples of a map), the task and the target. A
/// decoded sample also holds its full map and 50 paths: tens of KB, megabytes for large maps.
#[derive(Debug)]
struct Kept {
    map_image: Arc<ModelImage>,
    start: Point,
    goal: Point,
    headings: Option<(f64, f64)>,
    map_size: (u32, u32),
    region: RegionMask,
    family: String,
}

/// The most a [`Kept`] sample takes: its target (one byte per model pixel), a map image of its
/// own (RGB f32; the samples of a map share one), the family name and the struct.
pub const KEPT_SAMPLE_BYTES: u64 = (MODEL_SIZE * MODEL_SIZE) as u64 * (1 + 3 * 4) + 256;

/// The training samples of a window's shards by shard position, indexed by ordinal (`None`:
/// held out). Shards are read one at a time and their chunks decoded in parallel, each chunk
/// reduced to [`Kept`] samples as it is decoded, so a window holds its kept samples, one shard's
/// bytes and one decoded chunk per thread ([`window_memories`]).
fn keep_window(
    dataset: &Dataset,
    split: &Split,
    options: &LoaderOptions,
    shards: &[usize],
) -> Result<HashMap<usize, Vec<Option<Kept>>>, LoaderError> {
    let mut out = HashMap::with_capacity(shards.len());
    for &s in shards {
        let part = dataset.shards()[s].part;
        let keep = |samples: Vec<Sample>| -> Result<Vec<Option<Kept>>, LoaderError> {
            // A map's samples are consecutive: one image per map (per chunk it spans).
            let mut last: Option<(MapKey, Arc<ModelImage>)> = None;
            samples
                .into_iter()
                .map(|sample| {
                    if split.is_validation(part, sample.shard_index, sample.map_index) {
                        return Ok(None);
                    }
                    let k = key(part, &sample);
                    let image = match &last {
                        Some((at, image)) if *at == k => image.clone(),
                        _ => {
                            let image = Arc::new(map_image(&sample.grid, MODEL_SIZE));
                            last = Some((k, image.clone()));
                            image
                        }
                    };
                    let region = target_of(&sample, options.target, || dataset.shard_location(s))?;
                    let headings = headings_of(&sample, options.conditioning, || dataset.shard_location(s))?;
                    Ok(Some(Kept {
                        map_image: image,
                        start: sample.start,
                        goal: sample.goal,
                        headings,
                        map_size: (sample.grid.width(), sample.grid.height()),
                        region,
                        family: sample.map_family,
                    }))
                })
                .collect()
        };
        out.insert(s, dataset.map_chunks(s, keep)?);
    }
    Ok(out)
}

/// Upper bounds of what the loader holds for its largest window of 1, 2, … `window` shards: the
/// kept samples ([`KEPT_SAMPLE_BYTES`] each) of the shards with the most samples, plus the bytes
/// of the largest shard, which is read whole. Decoding adds one chunk per loader thread (the
/// writer's chunks are 256 KB uncompressed).
fn window_memories(dataset: &Dataset, window: u32) -> Vec<u64> {
    let mut samples: Vec<u64> = dataset.shards().iter().map(|s| s.entry.samples).collect();
    samples.sort_unstable_by(|a, b| b.cmp(a));
    let largest = dataset.shards().iter().map(|s| s.entry.bytes).max().unwrap_or(0);
    samples
        .iter()
        .take(window.max(1) as usize)
        .scan(0u64, |kept, &n| {
            *kept = kept.saturating_add(n.saturating_mul(KEPT_SAMPLE_BYTES));
            Some(kept.saturating_add(largest))
        })
        .collect()
}

/// The bound of a window of `window` shards ([`window_memories`]), or a refusal when it is over
/// `bound`, naming both keys and the widest window that fits.
pub fn check_window_memory(dataset: &Dataset, window: u32, bound: u64) -> Result<u64, LoaderError> {
    let bounds = window_memories(dataset, window);
    let need = bounds.last().copied().unwrap_or(0);
    if need <= bound {
        return Ok(need);
    }
    let fits = bounds.iter().rposition(|&b| b <= bound).map(|i| i + 1);
    Err(LoaderError::Invalid {
        location: dataset.location(),
        field: "training.shuffle_window",
        message: format!(
            "a window of {window} shards holds up to {need} bytes, over training.loader_memory = {bound}; {}",
            match fits {
                Some(w) => format!("set training.shuffle_window = {w} or raise training.loader_memory"),
                None => "raise training.loader_memory (one shard does not fit)".to_owned(),
            }
        ),
    })
}

/// Options of [`Loader::start`].
#[derive(Debug, Clone)]
pub struct LoaderOptions {
    pub batch_size: usize,
    pub seed: u64,
    pub shuffle_window: u32,
    pub prefetch: usize,
    pub point_radius: u32,
    /// Decoding threads (0: one per core).
    pub threads: usize,
    /// The region the model learns.
    pub target: RegionKind,
    /// Points or poses in the condition image.
    pub conditioning: Conditioning,
    /// Turn each training sample by one of the 8 symmetries of the square, drawn from (seed,
    /// epoch, position), so resuming draws the same ones.
    pub augment: bool,
}

/// The symmetry of the training sample at `cursor` of `epoch`.
pub fn training_symmetry(seed: u64, epoch: u64, cursor: u64) -> u8 {
    use rand::Rng;
    lodestar_world::rng::stream(seed, &[0x0041_5547, epoch, cursor]).random_range(0..8u8)
}

/// A sample's region of `kind`, or an error naming the shard and the missing field.
fn target_of(sample: &Sample, kind: RegionKind, location: impl FnOnce() -> String) -> Result<RegionMask, LoaderError> {
    sample.target(kind).cloned().ok_or_else(|| LoaderError::Invalid {
        location: location(),
        field: "near_optimal_region",
        message: format!(
            "sample {} has no {kind} region, which training.target asks for; generate the dataset with \
             generation.near_optimal = true",
            sample.ordinal
        ),
    })
}

/// A sample's start and goal headings when the model is pose-conditioned, or an error naming the
/// shard when the sample is a point robot's.
fn headings_of(
    sample: &Sample,
    conditioning: Conditioning,
    location: impl FnOnce() -> String,
) -> Result<Option<(f64, f64)>, LoaderError> {
    match (conditioning, &sample.car) {
        (Conditioning::Point, _) => Ok(None),
        (Conditioning::Pose, Some(car)) => Ok(Some((car.start_heading, car.goal_heading))),
        (Conditioning::Pose, None) => Err(LoaderError::Invalid {
            location: location(),
            field: "car",
            message: format!(
                "sample {} is a point robot's task, with no headings, and model.conditioning = \"pose\" needs a \
                 car dataset (generation.robot = \"car\"); train a point model with model.conditioning = \"point\"",
                sample.ordinal
            ),
        }),
    }
}

/// The background loader: a thread walks the plan from a position and fills a bounded queue.
#[derive(Debug)]
pub struct Loader {
    rx: Option<Receiver<Result<Batch, LoaderError>>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Loader {
    pub fn start(dataset: Arc<Dataset>, split: Arc<Split>, options: LoaderOptions, from: Position) -> Self {
        let (tx, rx) = sync_channel(options.prefetch.max(1));
        let handle = std::thread::Builder::new()
            .name("lodestar-loader".into())
            .spawn(move || {
                let pool = match rayon::ThreadPoolBuilder::new()
                    .num_threads(options.threads)
                    .thread_name(|i| format!("lodestar-loader-{i}"))
                    .build()
                {
                    Ok(p) => p,
                    Err(e) => {
                        let _ = tx
                            .send(Err(LoaderError::Io { location: "loader".into(), source: std::io::Error::other(e) }));
                        return;
                    }
                };
                if let Err(e) = pool.install(|| produce(&dataset, &split, &options, from, &tx)) {
                    let _ = tx.send(Err(e));
                }
            })
            .expect("spawn the loader thread");
        Self { rx: Some(rx), handle: Some(handle) }
    }

    /// The next batch (blocks while the loader works).
    pub fn next_batch(&mut self) -> Result<Batch, LoaderError> {
        match self.rx.as_ref().expect("loader running").recv() {
            Ok(b) => b,
            Err(_) => Err(LoaderError::Io {
                location: "loader".into(),
                source: std::io::Error::other("the loader thread stopped unexpectedly"),
            }),
        }
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        // Closing the queue makes the producer's next send fail, so it exits.
        self.rx.take();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// Walks epochs from `from`, sending batches; returns `Ok` when the receiver is gone.
fn produce(
    dataset: &Dataset,
    split: &Split,
    options: &LoaderOptions,
    from: Position,
    tx: &SyncSender<Result<Batch, LoaderError>>,
) -> Result<(), LoaderError> {
    let mut pos = from;
    let mut pending: Vec<Item> = Vec::with_capacity(options.batch_size);
    loop {
        let plan = epoch_plan(dataset, options.seed, pos.epoch, options.shuffle_window);
        let mut offset = 0u64;
        let mut trained_any = false;
        for window in plan {
            let len = window.items.len() as u64;
            if pos.cursor >= offset + len {
                offset += len;
                continue;
            }
            let mut kept = keep_window(dataset, split, options, &window.shards)?;
            for k in (pos.cursor - offset)..len {
                let (s, o) = window.items[k as usize];
                // Each item of a window comes once: take its sample out.
                let Some(sample) = kept.get_mut(&s).and_then(|v| v[o as usize].take()) else { continue };
                trained_any = true;
                let cursor = offset + k;
                pending.push(Item {
                    map_image: sample.map_image,
                    start: sample.start,
                    goal: sample.goal,
                    headings: sample.headings,
                    map_size: sample.map_size,
                    region: sample.region,
                    family: sample.family,
                    noise: training_noise(options.seed, pos.epoch, cursor),
                    symmetry: if options.augment { training_symmetry(options.seed, pos.epoch, cursor) } else { 0 },
                });
                if pending.len() == options.batch_size {
                    let next = Position { epoch: pos.epoch, cursor: cursor + 1 };
                    let batch = assemble(&pending, options.point_radius, next, pos.epoch);
                    pending.clear();
                    if tx.send(Ok(batch)).is_err() {
                        return Ok(());
                    }
                }
            }
            offset += len;
            pos.cursor = offset;
        }
        if !trained_any && pos.epoch == from.epoch && from.cursor == 0 {
            return Err(LoaderError::NoTrainingSamples { location: dataset.location() });
        }
        pos = Position { epoch: pos.epoch + 1, cursor: 0 };
    }
}

/// The held-out samples (in shard, then ordinal order, at most `limit`), with fixed noise.
pub fn validation_items(
    dataset: &Dataset,
    split: &Split,
    limit: usize,
    seed: u64,
    target: RegionKind,
    conditioning: Conditioning,
) -> Result<Vec<Item>, LoaderError> {
    let mut out = Vec::new();
    for (i, shard) in dataset.shards().iter().enumerate() {
        if out.len() >= limit {
            break;
        }
        let part = shard.part;
        if !(0..dataset.maps_per_shard(part)).any(|m| split.is_validation(part, shard.entry.index, m)) {
            continue;
        }
        let samples = dataset.read_samples(i)?;
        let held: Vec<&Sample> =
            samples.iter().filter(|s| split.is_validation(part, s.shard_index, s.map_index)).collect();
        let images = map_images(held.iter().map(|s| (part, *s)));
        for s in held {
            if out.len() >= limit {
                break;
            }
            out.push(Item {
                map_image: images[&key(part, s)].clone(),
                start: s.start,
                goal: s.goal,
                headings: headings_of(s, conditioning, || dataset.shard_location(i))?,
                map_size: (s.grid.width(), s.grid.height()),
                region: target_of(s, target, || dataset.shard_location(i))?,
                family: s.map_family.clone(),
                noise: lodestar_gan::noise_image(seed, &[0x0056_414c, out.len() as u64]),
                symmetry: 0,
            });
        }
    }
    Ok(out)
}

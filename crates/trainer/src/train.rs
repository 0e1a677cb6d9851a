//! The training loop: n_critic discriminator steps (each on its own batch) per generator step,
//! the dynamic weighting, Adam per network, validation IoU, checkpoints, metrics.

use crate::config::TrainingConfig;
use crate::loader::{Batch, Item, Loader, LoaderError, LoaderOptions, Position, Split, assemble, validation_items};
use crate::metrics::{MetricsLog, TrainRecord, ValRecord, predictions_sheet};
use crate::optim::Adam;
use crate::run_dir::{RunDir, RunDirError, fault_point, step_name};
use crate::tensorboard::wall_time;
use candle_core::{Device, Tensor};
use lodestar_gan::{Gan, ModelConfig, discriminator_loss, dynamic_weights, generator_loss, named_trainable};
use lodestar_shards::Dataset;
use lodestar_world::RegionMask;
use lodestar_world::raster::MODEL_SIZE;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Loader(#[from] LoaderError),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Checkpoint(#[from] lodestar_gan::CheckpointError),
    #[error("{path}: cannot write the checkpoint: {message}; the previous checkpoints are intact")]
    CheckpointWrite { path: PathBuf, message: String },
    #[error("{path}: {message}")]
    Meta { path: PathBuf, message: String },
    #[error(
        "{path}: `{field}` differs from this run's checkpoint (checkpoint {found}, now {expected}); resume with the same settings or start another --run"
    )]
    Mismatch { path: PathBuf, field: String, found: String, expected: String },
    #[error("{run}: already has checkpoints (latest {latest}); pass --resume to continue it, or choose another --run")]
    Exists { run: PathBuf, latest: String },
    #[error("step {step}: {what} is not finite ({value}); training stopped, the last good checkpoint is {last_good}")]
    NonFinite { step: u64, what: &'static str, value: f64, last_good: String },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

impl TrainError {
    /// The dataset fails verification.
    pub fn is_bad_data(&self) -> bool {
        matches!(self, Self::Loader(l) if l.is_bad_data())
    }

    /// Settings, names or checkpoints that no retry can fix.
    pub fn is_bad_input(&self) -> bool {
        match self {
            Self::Loader(l) => l.is_bad_input(),
            Self::Mismatch { .. } | Self::Exists { .. } | Self::Meta { .. } => true,
            Self::RunDir(r) => matches!(r, RunDirError::BadName(_) | RunDirError::BadPointer { .. }),
            _ => false,
        }
    }
}

/// `meta.json` of a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub format_version: u32,
    pub run: String,
    pub step: u64,
    /// The loader's position after the last batch this checkpoint has seen.
    pub position: Position,
    pub seed: u64,
    /// The trainer draws all randomness from counters (seed, epoch, cursor), so the position is
    /// the whole RNG state.
    pub rng: String,
    pub model: ModelConfig,
    pub training: TrainingConfig,
    /// The effective pipeline config and its hash.
    pub config: serde_json::Value,
    pub config_hash: String,
    pub dataset: DatasetRef,
    /// Adam steps of (generator, d_map, d_point).
    pub optimizer_steps: [u64; 3],
    pub metrics: serde_json::Value,
}

/// Which dataset a checkpoint was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetRef {
    pub id: String,
    pub manifest_digest: String,
    pub total_samples: u64,
}

pub const META_FORMAT: u32 = 1;

impl CheckpointMeta {
    pub fn load(dir: &Path) -> Result<Self, TrainError> {
        let path = dir.join("meta.json");
        let bytes = std::fs::read(&path).map_err(|source| TrainError::Io { path: path.clone(), source })?;
        let meta: Self = serde_json::from_slice(&bytes)
            .map_err(|e| TrainError::Meta { path: path.clone(), message: e.to_string() })?;
        // Inference uses these as given (a point radius of 3·10⁶ once looped for minutes): the
        // config's bounds hold for a checkpoint's copy too.
        meta.model.check().map_err(|(key, value, expected)| TrainError::Meta {
            path,
            message: format!("`{key}` = {value}: expected {expected}"),
        })?;
        Ok(meta)
    }
}

/// What a run is and where it goes.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    pub run: String,
    pub checkpoints: PathBuf,
    pub model: ModelConfig,
    pub training: TrainingConfig,
    pub resume: bool,
    pub device: Device,
    pub config: serde_json::Value,
    pub config_hash: String,
    /// Draw a progress bar (on a terminal).
    pub progress: bool,
    /// Warm start: continue from this checkpoint (weights, optimiser, step) on this dataset,
    /// from the start of its first epoch. For a dataset that grew (the retrain cycle); the
    /// model config must match. Later checkpoints of the run are replaced as training reaches them.
    pub init_from: Option<PathBuf>,
}

/// The outcome of a run.
#[derive(Debug, Clone, Serialize)]
pub struct TrainSummary {
    pub run_dir: PathBuf,
    pub latest: PathBuf,
    pub start_step: u64,
    pub final_step: u64,
    pub samples_per_s: f64,
    pub data_wait_share: f64,
    pub initial_val_iou: Option<f64>,
    pub final_val_iou: Option<f64>,
}

/// Parses `cpu`, `cuda` or `cuda:N`.
pub fn parse_device(name: &str) -> Result<Device, String> {
    match name {
        "cpu" => Ok(Device::Cpu),
        _ => {
            let ordinal = match name.strip_prefix("cuda") {
                Some("") => 0,
                Some(rest) => rest
                    .strip_prefix(':')
                    .and_then(|n| n.parse().ok())
                    .ok_or_else(|| format!("--device {name:?}: expected cpu, cuda or cuda:N"))?,
                None => return Err(format!("--device {name:?}: expected cpu, cuda or cuda:N")),
            };
            // cudarc panics, rather than failing, when the driver library is missing: catch it
            // quietly (no panic message) and say so.
            let hook = std::panic::take_hook();
            std::panic::set_hook(Box::new(|_| {}));
            let device = std::panic::catch_unwind(|| Device::new_cuda(ordinal));
            std::panic::set_hook(hook);
            match device {
                Ok(Ok(device)) => Ok(device),
                Ok(Err(e)) => {
                    Err(format!("--device {name}: {e} (CUDA needs a build with `--features cuda` and a GPU)"))
                }
                Err(_) => Err(format!("--device {name}: no CUDA device (the CUDA driver library could not be loaded)")),
            }
        }
    }
}

struct Optimisers {
    g: Adam,
    m: Adam,
    p: Adam,
}

impl Optimisers {
    fn new(gan: &Gan, t: &TrainingConfig) -> candle_core::Result<Self> {
        let adam = |vars| Adam::new(named_trainable(vars), t.beta1, t.beta2, t.eps);
        Ok(Self { g: adam(&gan.generator.vars)?, m: adam(&gan.d_map.vars)?, p: adam(&gan.d_point.vars)? })
    }

    fn save(&self, path: &Path) -> Result<(), String> {
        let mut named = self.g.state("generator");
        named.extend(self.m.state("d_map"));
        named.extend(self.p.state("d_point"));
        named.sort_by(|a, b| a.0.cmp(&b.0));
        let meta = HashMap::from([
            ("generator_step".to_owned(), self.g.step_count().to_string()),
            ("d_map_step".to_owned(), self.m.step_count().to_string()),
            ("d_point_step".to_owned(), self.p.step_count().to_string()),
        ]);
        let bytes = safetensors::serialize(named.iter().map(|(n, t)| (n.as_str(), t)), Some(meta))
            .map_err(|e| e.to_string())?;
        let bytes = lodestar_gan::checkpoint::canonical_header(bytes);
        lodestar_world::atomic_write(path, &bytes).map_err(|e| format!("{}: {e}", path.display()))
    }

    fn load(&mut self, path: &Path, steps: [u64; 3], device: &Device) -> Result<(), TrainError> {
        let meta_err = |message: String| TrainError::Meta { path: path.to_owned(), message };
        let tensors = candle_core::safetensors::load(path, device).map_err(|e| meta_err(e.to_string()))?;
        self.g.restore("generator", &tensors, steps[0]).map_err(meta_err)?;
        self.m.restore("d_map", &tensors, steps[1]).map_err(meta_err)?;
        self.p.restore("d_point", &tensors, steps[2]).map_err(meta_err)?;
        Ok(())
    }
}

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

fn scalar(t: &Tensor) -> candle_core::Result<f64> {
    t.to_dtype(candle_core::DType::F64)?.to_scalar::<f64>()
}

/// Share of logits on the right side of 0.
fn accuracy(logits: &Tensor, real: bool) -> candle_core::Result<f64> {
    let v = logits.to_device(&Device::Cpu)?.to_vec1::<f32>()?;
    let right = v.iter().filter(|&&x| if real { x > 0.0 } else { x < 0.0 }).count();
    Ok(right as f64 / v.len().max(1) as f64)
}

#[derive(Default)]
struct Interval {
    steps: u64,
    sums: [f64; 10],
    samples: u64,
    wait: f64,
    started: Option<Instant>,
}

/// Trains (or resumes) a run on a dataset.
pub fn train(dataset: Arc<Dataset>, opts: &TrainOptions) -> Result<TrainSummary, TrainError> {
    let run = RunDir::open(&opts.checkpoints, &opts.run)?;
    let latest = run.latest()?;
    let t = &opts.training;
    let device = &opts.device;
    let gan = Gan::new(opts.model.preset, t.seed, device)?;
    let mut optim = Optimisers::new(&gan, t)?;
    let mut position = Position::default();
    let mut step = 0u64;
    let same_model = |dir: &Path, meta: &CheckpointMeta| {
        let (was, now) =
            (serde_json::to_value(&meta.model).expect("ser"), serde_json::to_value(&opts.model).expect("ser"));
        match diff("model", &was, &now) {
            Some((field, found, expected)) => {
                Err(TrainError::Mismatch { path: dir.join("meta.json"), field, found, expected })
            }
            None => Ok(()),
        }
    };
    if let Some(dir) = &opts.init_from {
        let meta = CheckpointMeta::load(dir)?;
        same_model(dir, &meta)?;
        gan.load(dir)?;
        optim.load(&dir.join("optimizer.safetensors"), meta.optimizer_steps, device)?;
        step = meta.step;
        tracing::info!(checkpoint = %dir.display(), step, "warm start on {}", dataset.location());
    } else if let (Some(dir), None) = (&t.init_from, &latest) {
        // Fine-tuning a new run: the weights only (a shipped model has no optimiser moments),
        // and the run counts its own steps from 0.
        let meta = CheckpointMeta::load(dir)?;
        same_model(dir, &meta)?;
        gan.load(dir)?;
        tracing::info!(checkpoint = %dir.display(), from_step = meta.step, "fine-tuning on {}", dataset.location());
    }
    match (&latest, opts.resume && opts.init_from.is_none()) {
        (Some(_), false) if opts.init_from.is_some() => {}
        (Some(dir), false) => {
            return Err(TrainError::Exists {
                run: run.root().to_owned(),
                latest: dir.file_name().unwrap_or_default().to_string_lossy().into_owned(),
            });
        }
        (Some(dir), true) => {
            let meta = CheckpointMeta::load(dir)?;
            check_resumable(&meta, dir, opts, &dataset)?;
            gan.load(dir)?;
            optim.load(&dir.join("optimizer.safetensors"), meta.optimizer_steps, device)?;
            position = meta.position;
            step = meta.step;
            tracing::info!(checkpoint = %dir.display(), step, epoch = position.epoch, "resuming");
        }
        (None, _) => {}
    }
    let start_step = step;
    let mut log = MetricsLog::open(run.metrics_path(), step)?;
    let split = Arc::new(Split::new(&dataset, t.validation_fraction, t.seed));
    let val = validation_items(&dataset, &split, t.validation_samples, t.seed, t.target)?;
    let mut initial_val = None;
    let validation_record = |step: u64, v: &Validation| {
        let record = ValRecord { step, wall_time: wall_time(), iou: v.iou, dice: v.dice, samples: val.len() };
        (record, predictions_sheet(&val, &v.examples))
    };
    if step == 0 {
        let v = validate(&gan, &val, &opts.model, device)?;
        initial_val = Some(v.iou);
        let (record, sheet) = validation_record(0, &v);
        log.val(record, &sheet)?;
    }
    let mut loader = Loader::start(
        dataset.clone(),
        split,
        LoaderOptions {
            batch_size: t.batch_size,
            seed: t.seed,
            shuffle_window: t.shuffle_window,
            prefetch: t.prefetch,
            point_radius: opts.model.point_radius,
            threads: t.loader_threads,
            target: t.target,
            augment: t.augment,
        },
        position,
    );
    let bar = progress_bar(opts.progress, start_step, t.steps);
    let (mut total_wait, total_started) = (0.0, Instant::now());
    let mut total_samples = 0u64;
    let mut interval = Interval { started: Some(Instant::now()), ..Default::default() };
    let mut last_metrics = serde_json::Value::Null;
    let mut last_good = latest.map(|p| p.file_name().unwrap_or_default().to_string_lossy().into_owned());
    let mut final_val = None;
    let next_batch = |loader: &mut Loader, wait: &mut f64| -> Result<Batch, TrainError> {
        let w = Instant::now();
        let b = loader.next_batch()?;
        *wait += w.elapsed().as_secs_f64();
        Ok(b)
    };
    while step < t.steps {
        let factor = t.lr_factor(step);
        let (lr_g, lr_d) = (t.lr_generator * factor, t.lr_discriminator * factor);
        let mut wait = 0.0;
        let (mut lm, mut lp, mut acc_r, mut acc_f) = (0.0, 0.0, 0.0, 0.0);
        let mut last = None;
        for _ in 0..t.n_critic {
            let batch = next_batch(&mut loader, &mut wait)?;
            let [map, point, noise, real] = batch.tensors(device)?;
            let fake = gan.generator.model.forward_t(&map, &point, &noise, true)?.detach();
            let (rm, fm) =
                (gan.d_map.model.forward_t(&map, &real, true)?, gan.d_map.model.forward_t(&map, &fake, true)?);
            let loss_m = discriminator_loss(&rm, &fm)?;
            lm = scalar(&loss_m)?;
            optim.m.backward_step(&loss_m, lr_d)?;
            let (rp, fp) =
                (gan.d_point.model.forward_t(&point, &real, true)?, gan.d_point.model.forward_t(&point, &fake, true)?);
            let loss_p = discriminator_loss(&rp, &fp)?;
            lp = scalar(&loss_p)?;
            optim.p.backward_step(&loss_p, lr_d)?;
            acc_r += (accuracy(&rm, true)? + accuracy(&rp, true)?) / 2.0;
            acc_f += (accuracy(&fm, false)? + accuracy(&fp, false)?) / 2.0;
            for (what, v) in [("the map discriminator's loss", lm), ("the point discriminator's loss", lp)] {
                if !v.is_finite() {
                    return Err(non_finite(step + 1, what, v, &last_good));
                }
            }
            interval.samples += batch.size as u64;
            last = Some((map, point, noise, real, batch.next, batch.epoch));
        }
        let (map, point, noise, real, next, batch_epoch) = last.expect("n_critic ≥ 1");
        let weights = dynamic_weights(lm, lp, t.dynamic_k);
        let fake = gan.generator.model.forward_t(&map, &point, &noise, true)?;
        let gl = generator_loss(
            &gan.d_map.model.forward_t(&map, &fake, true)?,
            &gan.d_point.model.forward_t(&point, &fake, true)?,
            weights,
            t.pixel_loss.map(|k| (k, t.pixel_weight, &fake, &real)),
        )?;
        let loss_g = scalar(&gl.total)?;
        if !loss_g.is_finite() {
            return Err(non_finite(step + 1, "the generator's loss", loss_g, &last_good));
        }
        optim.g.backward_step(&gl.total, lr_g)?;
        step += 1;
        position = next;
        let epoch = batch_epoch;
        let n = t.n_critic as f64;
        let values = [
            lm,
            lp,
            loss_g,
            gl.adversarial_map,
            gl.adversarial_point,
            gl.pixel,
            gl.alpha1,
            gl.alpha2,
            acc_r / n,
            acc_f / n,
        ];
        for (s, v) in interval.sums.iter_mut().zip(values) {
            *s += v;
        }
        interval.steps += 1;
        interval.wait += wait;
        total_wait += wait;
        bar.set_position(step);
        bar.set_message(format!("D_map {lm:.3} D_point {lp:.3} G {loss_g:.3}"));
        if step.is_multiple_of(t.log_every) || step == t.steps {
            let elapsed = interval.started.map(|s| s.elapsed().as_secs_f64()).unwrap_or(0.0).max(1e-9);
            let k = interval.steps as f64;
            let m = |i: usize| interval.sums[i] / k;
            let record = TrainRecord {
                step,
                wall_time: wall_time(),
                epoch,
                loss_d_map: m(0),
                loss_d_point: m(1),
                loss_g: m(2),
                adv_map: m(3),
                adv_point: m(4),
                pixel: m(5),
                alpha1: m(6),
                alpha2: m(7),
                acc_real: m(8),
                acc_fake: m(9),
                samples_per_s: interval.samples as f64 / elapsed,
                data_wait_s: interval.wait,
                data_wait_share: interval.wait / elapsed,
                lr_g,
                lr_d,
            };
            if !bar.is_hidden() {
                bar.println(record.summary());
            } else {
                tracing::info!(
                    target: "lodestar::train",
                    step = record.step,
                    epoch = record.epoch,
                    loss_d_map = record.loss_d_map,
                    loss_d_point = record.loss_d_point,
                    loss_g = record.loss_g,
                    alpha1 = record.alpha1,
                    alpha2 = record.alpha2,
                    acc_real = record.acc_real,
                    acc_fake = record.acc_fake,
                    samples_per_s = record.samples_per_s,
                    data_wait_share = record.data_wait_share,
                    "{}",
                    record.summary()
                );
            }
            total_samples += interval.samples;
            last_metrics = serde_json::to_value(&record).expect("record serialises");
            log.train(record)?;
            interval = Interval { started: Some(Instant::now()), ..Default::default() };
        }
        if step.is_multiple_of(t.validate_every) || step == t.steps {
            let v = validate(&gan, &val, &opts.model, device)?;
            final_val = Some(v.iou);
            let (record, sheet) = validation_record(step, &v);
            log.val(record, &sheet)?;
            if let Some(obj) = last_metrics.as_object_mut() {
                obj.insert("val_iou".into(), v.iou.into());
                obj.insert("val_dice".into(), v.dice.into());
            }
        }
        if step.is_multiple_of(t.checkpoint_every) || step == t.steps {
            let meta = CheckpointMeta {
                format_version: META_FORMAT,
                run: opts.run.clone(),
                step,
                position,
                seed: t.seed,
                rng: "counter-based: noise and shuffles are ChaCha8 streams of (seed, epoch, cursor)".into(),
                model: opts.model.clone(),
                training: t.clone(),
                config: opts.config.clone(),
                config_hash: opts.config_hash.clone(),
                dataset: dataset_ref(&dataset),
                optimizer_steps: [optim.g.step_count(), optim.m.step_count(), optim.p.step_count()],
                metrics: last_metrics.clone(),
            };
            let written = run.commit(step, t.keep_checkpoints, |dir| {
                gan.save(dir, step, &opts.config_hash).map_err(|e| e.to_string())?;
                fault_point("checkpoint", step);
                optim.save(&dir.join("optimizer.safetensors"))?;
                let json = serde_json::to_vec_pretty(&meta).expect("meta serialises");
                lodestar_world::atomic_write(&dir.join("meta.json"), &json).map_err(|e| e.to_string())
            })?;
            match written {
                Ok(path) => {
                    last_good = Some(step_name(step));
                    tracing::debug!(checkpoint = %path.display(), "checkpoint written");
                }
                Err(message) => {
                    return Err(TrainError::CheckpointWrite { path: run.root().join(step_name(step)), message });
                }
            }
            log.plot(run.root())?;
        }
    }
    bar.finish_and_clear();
    let elapsed = total_started.elapsed().as_secs_f64().max(1e-9);
    let latest = run.latest()?.unwrap_or_else(|| run.root().to_owned());
    Ok(TrainSummary {
        run_dir: run.root().to_owned(),
        latest,
        start_step,
        final_step: step,
        samples_per_s: total_samples as f64 / elapsed,
        data_wait_share: total_wait / elapsed,
        initial_val_iou: initial_val,
        final_val_iou: final_val,
    })
}

fn dataset_ref(dataset: &Dataset) -> DatasetRef {
    DatasetRef {
        id: dataset.dataset_id(),
        manifest_digest: dataset.digest().to_owned(),
        total_samples: dataset.total_samples(),
    }
}

fn non_finite(step: u64, what: &'static str, value: f64, last_good: &Option<String>) -> TrainError {
    TrainError::NonFinite { step, what, value, last_good: last_good.clone().unwrap_or_else(|| "none yet".into()) }
}

/// Refuses to resume with settings that would change the trajectory, naming the first field.
fn check_resumable(
    meta: &CheckpointMeta,
    dir: &Path,
    opts: &TrainOptions,
    dataset: &Dataset,
) -> Result<(), TrainError> {
    let path = dir.join("meta.json");
    let mismatch = |field: String, found: String, expected: String| TrainError::Mismatch {
        path: path.clone(),
        field,
        found,
        expected,
    };
    if meta.format_version != META_FORMAT {
        return Err(mismatch("format_version".into(), meta.format_version.to_string(), META_FORMAT.to_string()));
    }
    let (was, now) = (serde_json::to_value(&meta.model).expect("ser"), serde_json::to_value(&opts.model).expect("ser"));
    diff("model", &was, &now).map_or(Ok(()), |(f, a, b)| Err(mismatch(f, a, b)))?;
    let (was, now) = (meta.training.trajectory_json(), opts.training.trajectory_json());
    diff("training", &was, &now).map_or(Ok(()), |(f, a, b)| Err(mismatch(f, a, b)))?;
    if meta.dataset.manifest_digest != dataset.digest() {
        return Err(mismatch(
            "dataset.manifest_digest".into(),
            meta.dataset.manifest_digest.clone(),
            format!("{} ({})", dataset.digest(), dataset.location()),
        ));
    }
    Ok(())
}

/// The first differing key of two JSON objects, as `section.key`.
fn diff(section: &str, a: &serde_json::Value, b: &serde_json::Value) -> Option<(String, String, String)> {
    let (a, b) = (a.as_object()?, b.as_object()?);
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter().find_map(|k| {
        let (x, y) = (a.get(k).cloned().unwrap_or_default(), b.get(k).cloned().unwrap_or_default());
        (x != y).then(|| (format!("{section}.{k}"), x.to_string(), y.to_string()))
    })
}

fn progress_bar(show: bool, start: u64, total: u64) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template("train {bar:30} {pos}/{len} steps  {msg}  eta {eta}")
            .expect("valid template"),
    );
    bar.set_position(start);
    bar
}

//! The training loop: n_critic discriminator steps (each on its own batch) per generator step,
//! the dynamic weighting, Adam per network, validation IoU, checkpoints, metrics.

use crate::config::{DeviceName, TrainingConfig};
use crate::loader::{Batch, Item, Loader, LoaderError, LoaderOptions, Position, Split, validation_items};
use crate::metrics::{MetricsLog, TrainRecord};
use crate::optim::Optimisers;
use crate::remote::{RemoteError, RemoteRun};
use crate::run_dir::{RunDir, RunDirError, fault_point, step_name};
use crate::start::{StartMode, check_resumable, same_model, start_mode};
use crate::tensorboard::wall_time;
use crate::validate::{validate, validation_record};
use candle_core::{Device, Tensor};
use lodestar_checkpoint::{DatasetRef, META, META_FORMAT, OPTIMIZER};
use lodestar_gan::{Gan, ModelConfig, discriminator_loss, dynamic_weights, generator_loss};
use lodestar_shards::Dataset;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Loader(#[from] LoaderError),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Remote(#[from] RemoteError),
    #[error(transparent)]
    Checkpoint(#[from] lodestar_gan::CheckpointError),
    #[error("{path}: cannot write the checkpoint: {message}; the previous checkpoints are intact")]
    CheckpointWrite { path: PathBuf, message: String },
    #[error("{path}: {message}")]
    Meta { path: PathBuf, message: String },
    #[error(transparent)]
    MetaFile(#[from] lodestar_checkpoint::MetaError),
    #[error(
        "{path}: `{field}` differs from this run's checkpoint (checkpoint {found}, now {expected}); resume with the same settings or start another --run"
    )]
    Mismatch { path: PathBuf, field: String, found: String, expected: String },
    #[error(
        "{path}: `{field}` differs from the model `training.init_from` names (it has {found}, this run asks for {expected}); set `{field}` = {found} to fine-tune it, or remove `training.init_from` to train from scratch"
    )]
    FineTuneMismatch { path: PathBuf, field: String, found: String, expected: String },
    #[error("{run}: already has checkpoints (latest {latest}); pass --resume to continue it, or choose another --run")]
    Exists { run: String, latest: String },
    #[error("step {step}: {what} is not finite ({value}); training stopped, the last good checkpoint is {last_good}")]
    NonFinite { step: u64, what: &'static str, value: f64, last_good: String },
    #[error("{run}: stopped on request at step {step} with a checkpoint there; run again with --resume to continue")]
    Stopped { run: String, step: u64 },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

impl lodestar_world::Classify for TrainError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        use lodestar_world::ErrorKind;
        match self {
            // Stopped on request with a checkpoint: running again (with `--resume`) continues.
            Self::Stopped { .. } => ErrorKind::Temporary,
            Self::Loader(e) => e.kind(),
            Self::RunDir(e) => e.kind(),
            Self::Remote(e) => e.kind(),
            Self::MetaFile(e) => e.kind(),
            // Settings, names or checkpoints that no retry can fix.
            Self::Mismatch { .. } | Self::FineTuneMismatch { .. } | Self::Exists { .. } | Self::Meta { .. } => {
                ErrorKind::BadInput
            }
            // Loading and writing weights both end here; a write may succeed on a retry.
            Self::Checkpoint(_)
            | Self::CheckpointWrite { .. }
            | Self::NonFinite { .. }
            | Self::Io { .. }
            | Self::Candle(_) => ErrorKind::Failed,
        }
    }
}

/// `meta.json` of a checkpoint, with the trainer's parts typed (the schema is the checkpoint
/// crate's, one for every reader).
pub type CheckpointMeta = lodestar_checkpoint::Meta<ModelConfig, TrainingConfig, Position>;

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
    pub warm_start: Option<PathBuf>,
    /// When set (a signal handler's flag: Slurm's warning before a time limit or preemption),
    /// the run stops after the current step, writes a checkpoint and returns
    /// [`TrainError::Stopped`].
    pub stop: Option<Arc<AtomicBool>>,
    /// The run in a store (`--checkpoints s3://…`): `checkpoints` is then a local staging
    /// folder, the run is restored from the store on `resume`, and every checkpoint is published.
    pub remote: Option<RemoteRun>,
}

/// The outcome of a run.
#[derive(Debug, Clone, Serialize)]
pub struct TrainSummary {
    pub run_dir: PathBuf,
    pub latest: PathBuf,
    /// Where the run and its latest checkpoint are in the store, with [`TrainOptions::remote`].
    pub published: Option<(String, String)>,
    pub start_step: u64,
    pub final_step: u64,
    pub samples_per_s: f64,
    pub data_wait_share: f64,
    pub initial_val_iou: Option<f64>,
    pub final_val_iou: Option<f64>,
}

/// Opens a training device; CUDA where the build and the machine have it.
pub fn open_device(name: DeviceName) -> Result<Device, String> {
    match name {
        DeviceName::Cpu => Ok(Device::Cpu),
        DeviceName::Cuda(ordinal) => {
            // cudarc panics, rather than failing, when the driver library is missing: catch it
            // quietly (no panic message) and say so.
            let hook = std::panic::take_hook();
            std::panic::set_hook(Box::new(|_| {}));
            let device = std::panic::catch_unwind(|| Device::new_cuda(ordinal.unwrap_or(0)));
            std::panic::set_hook(hook);
            match device {
                Ok(Ok(device)) => Ok(device),
                Ok(Err(e)) => Err(format!("{name}: {e} (CUDA needs a build with `--features cuda` and a GPU)")),
                Err(_) => Err(format!("{name}: no CUDA device (the CUDA driver library could not be loaded)")),
            }
        }
    }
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

/// One generator step's values, by name; a logging interval sums them and reports their means.
#[derive(Debug, Default, Clone, Copy)]
struct StepValues {
    loss_d_map: f64,
    loss_d_point: f64,
    loss_g: f64,
    adv_map: f64,
    adv_point: f64,
    pixel: f64,
    alpha1: f64,
    alpha2: f64,
    acc_real: f64,
    acc_fake: f64,
}

impl StepValues {
    fn add(&mut self, o: &Self) {
        self.loss_d_map += o.loss_d_map;
        self.loss_d_point += o.loss_d_point;
        self.loss_g += o.loss_g;
        self.adv_map += o.adv_map;
        self.adv_point += o.adv_point;
        self.pixel += o.pixel;
        self.alpha1 += o.alpha1;
        self.alpha2 += o.alpha2;
        self.acc_real += o.acc_real;
        self.acc_fake += o.acc_fake;
    }
}

/// A logging interval: sums since the last metrics line.
struct Interval {
    steps: u64,
    sums: StepValues,
    samples: u64,
    wait: f64,
    started: Instant,
    /// The learning rates of the interval's last step, and the epoch of its last batch.
    lr: (f64, f64),
    epoch: u64,
}

impl Interval {
    fn new() -> Self {
        let started = Instant::now();
        Self { steps: 0, sums: StepValues::default(), samples: 0, wait: 0.0, started, lr: (0.0, 0.0), epoch: 0 }
    }
}

/// A run in progress: restored (fresh, fine-tuned or resumed), then stepped, logged, validated
/// and checkpointed by [`train`].
struct Trainer<'a> {
    opts: &'a TrainOptions,
    dataset: Arc<Dataset>,
    run: RunDir,
    gan: Gan,
    optim: Optimisers,
    loader: Loader,
    log: MetricsLog,
    val: Vec<Item>,
    step: u64,
    start_step: u64,
    position: Position,
    /// The newest checkpoint written (named in errors), if any, and its step.
    last_good: Option<String>,
    checkpointed: Option<u64>,
    /// The last metrics line and validation, copied into the next checkpoint's meta.
    last_metrics: serde_json::Value,
    interval: Interval,
    total_wait: f64,
    total_samples: u64,
    started: Instant,
    initial_val: Option<f64>,
    final_val: Option<f64>,
    bar: indicatif::ProgressBar,
}

impl<'a> Trainer<'a> {
    /// Opens the run and restores its state: a warm start (`opts.warm_start`), a fine-tune from
    /// `training.init_from`'s weights, a resume from `latest`, or a fresh start (which is
    /// validated once before the first step).
    fn restore(dataset: Arc<Dataset>, opts: &'a TrainOptions) -> Result<Self, TrainError> {
        let run = RunDir::open(&opts.checkpoints, &opts.run)?;
        match &opts.remote {
            Some(remote) if opts.resume => {
                remote.restore_into(&run)?;
            }
            Some(remote) => {
                if let Some(latest) = remote.latest()? {
                    return Err(TrainError::Exists { run: remote.locate(""), latest });
                }
            }
            None => {}
        }
        let latest = run.latest()?;
        let t = &opts.training;
        let device = &opts.device;
        let gan = Gan::new(opts.model.preset, t.seed, device)?;
        let mut optim = Optimisers::new(&gan, t)?;
        let mut position = Position::default();
        let mut step = 0u64;
        match start_mode(opts.warm_start.as_deref(), t.init_from.as_deref(), latest.as_deref(), opts.resume) {
            StartMode::WarmStart(dir) => {
                let meta = CheckpointMeta::load(dir)?;
                same_model(dir, &meta, &opts.model, false)?;
                gan.load(dir)?;
                optim.load(&dir.join(OPTIMIZER), meta.optimizer_steps, device)?;
                step = meta.step;
                tracing::info!(checkpoint = %dir.display(), step, "warm start on {}", dataset.location());
            }
            StartMode::FineTune(dir) => {
                // The weights only (a shipped model has no optimiser moments), and the run counts
                // its own steps from 0.
                let meta = CheckpointMeta::load(dir)?;
                same_model(dir, &meta, &opts.model, true)?;
                gan.load(dir)?;
                tracing::info!(checkpoint = %dir.display(), from_step = meta.step, "fine-tuning on {}", dataset.location());
            }
            StartMode::Resume(dir) => {
                let meta = CheckpointMeta::load(dir)?;
                check_resumable(&meta, dir, opts, &dataset)?;
                gan.load(dir)?;
                optim.load(&dir.join(OPTIMIZER), meta.optimizer_steps, device)?;
                position = meta.position;
                step = meta.step;
                tracing::info!(checkpoint = %dir.display(), step, epoch = position.epoch, "resuming");
            }
            StartMode::Exists(dir) => {
                return Err(TrainError::Exists {
                    run: run.root().display().to_string(),
                    latest: dir.file_name().unwrap_or_default().to_string_lossy().into_owned(),
                });
            }
            StartMode::Fresh => {}
        }
        let window_bytes = crate::loader::check_window_memory(&dataset, t.shuffle_window, t.loader_memory)?;
        tracing::info!(window_bytes, bound = t.loader_memory, "loader window of {} shards", t.shuffle_window);
        let mut log = MetricsLog::open(run.metrics_path(), step)?;
        let split = Arc::new(Split::new(&dataset, t.validation_fraction, t.seed));
        let val = validation_items(&dataset, &split, t.validation_samples, t.seed, t.target, opts.model.conditioning)?;
        let mut initial_val = None;
        if step == 0 {
            let v = validate(&gan, &val, &opts.model, device)?;
            initial_val = Some(v.iou);
            let (record, sheet) = validation_record(0, &v, &val);
            log.val(record, &sheet)?;
        }
        let loader = Loader::start(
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
                conditioning: opts.model.conditioning,
                augment: t.augment,
            },
            position,
        );
        let checkpointed = latest.is_some().then_some(step);
        let last_good = latest.map(|p| p.file_name().unwrap_or_default().to_string_lossy().into_owned());
        Ok(Self {
            opts,
            dataset,
            run,
            gan,
            optim,
            loader,
            log,
            val,
            step,
            start_step: step,
            position,
            last_good,
            checkpointed,
            last_metrics: serde_json::Value::Null,
            interval: Interval::new(),
            total_wait: 0.0,
            total_samples: 0,
            started: Instant::now(),
            initial_val,
            final_val: None,
            bar: progress_bar(opts.progress, step, t.steps),
        })
    }

    fn next_batch(&mut self, wait: &mut f64) -> Result<Batch, TrainError> {
        let w = Instant::now();
        let b = self.loader.next_batch()?;
        *wait += w.elapsed().as_secs_f64();
        Ok(b)
    }

    /// One generator step after `n_critic` steps of both discriminators, each on its own batch.
    fn step(&mut self) -> Result<(), TrainError> {
        let (t, device) = (&self.opts.training, &self.opts.device);
        let factor = t.lr_factor(self.step);
        let (lr_g, lr_d) = (t.lr_generator * factor, t.lr_discriminator * factor);
        let mut wait = 0.0;
        let (mut lm, mut lp, mut acc_r, mut acc_f) = (0.0, 0.0, 0.0, 0.0);
        let mut last = None;
        for _ in 0..t.n_critic {
            let batch = self.next_batch(&mut wait)?;
            let [map, point, noise, real] = batch.tensors(device)?;
            let gan = &self.gan;
            let fake = gan.generator.model.forward_t(&map, &point, &noise, true)?.detach();
            let (rm, fm) =
                (gan.d_map.model.forward_t(&map, &real, true)?, gan.d_map.model.forward_t(&map, &fake, true)?);
            let loss_m = discriminator_loss(&rm, &fm)?;
            lm = scalar(&loss_m)?;
            self.optim.m.backward_step(&loss_m, lr_d)?;
            let (rp, fp) =
                (gan.d_point.model.forward_t(&point, &real, true)?, gan.d_point.model.forward_t(&point, &fake, true)?);
            let loss_p = discriminator_loss(&rp, &fp)?;
            lp = scalar(&loss_p)?;
            self.optim.p.backward_step(&loss_p, lr_d)?;
            acc_r += (accuracy(&rm, true)? + accuracy(&rp, true)?) / 2.0;
            acc_f += (accuracy(&fm, false)? + accuracy(&fp, false)?) / 2.0;
            for (what, v) in [("the map discriminator's loss", lm), ("the point discriminator's loss", lp)] {
                if !v.is_finite() {
                    return Err(non_finite(self.step + 1, what, v, &self.last_good));
                }
            }
            self.interval.samples += batch.size as u64;
            last = Some((map, point, noise, real, batch.next, batch.epoch));
        }
        let (map, point, noise, real, next, epoch) = last.expect("n_critic ≥ 1");
        let weights = dynamic_weights(lm, lp, t.dynamic_k);
        let gan = &self.gan;
        let fake = gan.generator.model.forward_t(&map, &point, &noise, true)?;
        let gl = generator_loss(
            &gan.d_map.model.forward_t(&map, &fake, true)?,
            &gan.d_point.model.forward_t(&point, &fake, true)?,
            weights,
            t.pixel_loss.map(|k| (k, t.pixel_weight, &fake, &real)),
        )?;
        let loss_g = scalar(&gl.total)?;
        if !loss_g.is_finite() {
            return Err(non_finite(self.step + 1, "the generator's loss", loss_g, &self.last_good));
        }
        self.optim.g.backward_step(&gl.total, lr_g)?;
        self.step += 1;
        self.position = next;
        let n = t.n_critic as f64;
        self.interval.sums.add(&StepValues {
            loss_d_map: lm,
            loss_d_point: lp,
            loss_g,
            adv_map: gl.adversarial_map,
            adv_point: gl.adversarial_point,
            pixel: gl.pixel,
            alpha1: gl.alpha1,
            alpha2: gl.alpha2,
            acc_real: acc_r / n,
            acc_fake: acc_f / n,
        });
        self.interval.steps += 1;
        self.interval.wait += wait;
        self.interval.lr = (lr_g, lr_d);
        self.interval.epoch = epoch;
        self.total_wait += wait;
        self.bar.set_position(self.step);
        self.bar.set_message(format!("D_map {lm:.3} D_point {lp:.3} G {loss_g:.3}"));
        Ok(())
    }

    /// The interval's metrics line (means of its steps), then a fresh interval.
    fn log(&mut self) -> Result<(), TrainError> {
        let i = &self.interval;
        let elapsed = i.started.elapsed().as_secs_f64().max(1e-9);
        let (k, s) = (i.steps.max(1) as f64, &i.sums);
        let record = TrainRecord {
            step: self.step,
            wall_time: wall_time(),
            epoch: i.epoch,
            loss_d_map: s.loss_d_map / k,
            loss_d_point: s.loss_d_point / k,
            loss_g: s.loss_g / k,
            adv_map: s.adv_map / k,
            adv_point: s.adv_point / k,
            pixel: s.pixel / k,
            alpha1: s.alpha1 / k,
            alpha2: s.alpha2 / k,
            acc_real: s.acc_real / k,
            acc_fake: s.acc_fake / k,
            samples_per_s: i.samples as f64 / elapsed,
            data_wait_s: i.wait,
            data_wait_share: i.wait / elapsed,
            lr_g: i.lr.0,
            lr_d: i.lr.1,
        };
        if !self.bar.is_hidden() {
            self.bar.println(record.summary());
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
        self.total_samples += i.samples;
        self.last_metrics = serde_json::to_value(&record).expect("record serialises");
        self.log.train(record)?;
        self.interval = Interval::new();
        Ok(())
    }

    /// A validation pass: its line, its predictions sheet, and its figures in the next meta.
    fn validate(&mut self) -> Result<(), TrainError> {
        let v = validate(&self.gan, &self.val, &self.opts.model, &self.opts.device)?;
        self.final_val = Some(v.iou);
        let (record, sheet) = validation_record(self.step, &v, &self.val);
        self.log.val(record, &sheet)?;
        if let Some(obj) = self.last_metrics.as_object_mut() {
            obj.insert("val_iou".into(), v.iou.into());
            obj.insert("val_dice".into(), v.dice.into());
        }
        Ok(())
    }

    /// Commits a checkpoint of the current step (and redraws the curves).
    fn checkpoint(&mut self) -> Result<(), TrainError> {
        let (opts, t, step) = (self.opts, &self.opts.training, self.step);
        let meta = CheckpointMeta {
            format_version: META_FORMAT,
            run: opts.run.clone(),
            step,
            position: self.position,
            seed: t.seed,
            rng: "counter-based: noise and shuffles are ChaCha8 streams of (seed, epoch, cursor)".into(),
            model: opts.model.clone(),
            training: t.clone(),
            config: opts.config.clone(),
            config_hash: opts.config_hash.clone(),
            dataset: dataset_ref(&self.dataset),
            optimizer_steps: [self.optim.g.step_count(), self.optim.m.step_count(), self.optim.p.step_count()],
            metrics: self.last_metrics.clone(),
        };
        let (gan, optim) = (&self.gan, &self.optim);
        let written = self.run.commit(step, t.keep_checkpoints, |dir| {
            gan.save(dir, step, &opts.config_hash).map_err(|e| e.to_string())?;
            fault_point("checkpoint", step);
            optim.save(&dir.join(OPTIMIZER))?;
            let json = serde_json::to_vec_pretty(&meta).expect("meta serialises");
            lodestar_world::atomic_write(&dir.join(META), &json).map_err(|e| e.to_string())
        })?;
        match written {
            Ok(path) => tracing::debug!(checkpoint = %path.display(), "checkpoint written"),
            Err(message) => {
                return Err(TrainError::CheckpointWrite { path: self.run.root().join(step_name(step)), message });
            }
        }
        self.log.plot(self.run.root())?;
        if let Some(remote) = &opts.remote {
            remote.publish(&self.run, step, t.keep_checkpoints)?;
        }
        // Only now is it a checkpoint to resume from (in the store too, with a remote).
        self.last_good = Some(step_name(step));
        self.checkpointed = Some(step);
        Ok(())
    }

    fn stop_requested(&self) -> bool {
        self.opts.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst))
    }

    /// Stops on request: the interval so far gets its line, the step its checkpoint.
    fn stop(mut self) -> Result<TrainSummary, TrainError> {
        tracing::warn!(step = self.step, "stop requested: writing a checkpoint and stopping");
        if self.interval.steps > 0 {
            self.log()?;
        }
        if self.checkpointed != Some(self.step) && self.step > 0 {
            self.checkpoint()?;
        }
        self.bar.finish_and_clear();
        let run = self.opts.remote.as_ref().map_or_else(|| self.run.root().display().to_string(), |r| r.locate(""));
        Err(TrainError::Stopped { run, step: self.step })
    }

    fn finish(self) -> Result<TrainSummary, TrainError> {
        self.bar.finish_and_clear();
        let elapsed = self.started.elapsed().as_secs_f64().max(1e-9);
        let latest = self.run.latest()?.unwrap_or_else(|| self.run.root().to_owned());
        let published = match &self.opts.remote {
            Some(r) => r.latest()?.map(|l| (r.locate(""), r.locate(&l))),
            None => None,
        };
        Ok(TrainSummary {
            run_dir: self.run.root().to_owned(),
            latest,
            published,
            start_step: self.start_step,
            final_step: self.step,
            samples_per_s: self.total_samples as f64 / elapsed,
            data_wait_share: self.total_wait / elapsed,
            initial_val_iou: self.initial_val,
            final_val_iou: self.final_val,
        })
    }
}

/// Trains (or resumes) a run on a dataset.
pub fn train(dataset: Arc<Dataset>, opts: &TrainOptions) -> Result<TrainSummary, TrainError> {
    let t = &opts.training;
    let mut trainer = Trainer::restore(dataset, opts)?;
    while trainer.step < t.steps {
        if trainer.stop_requested() {
            return trainer.stop();
        }
        trainer.step()?;
        let (step, last) = (trainer.step, trainer.step == t.steps);
        if step.is_multiple_of(t.log_every) || last {
            trainer.log()?;
        }
        if step.is_multiple_of(t.validate_every) || last {
            trainer.validate()?;
        }
        if step.is_multiple_of(t.checkpoint_every) || last {
            trainer.checkpoint()?;
        }
    }
    trainer.finish()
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

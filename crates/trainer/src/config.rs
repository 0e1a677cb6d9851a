//! `[training]` of the pipeline config.

use lodestar_gan::PixelLoss;
use lodestar_shards::RegionKind;
use serde::{Deserialize, Serialize};

/// How the learning rates change over the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LrSchedule {
    Constant,
    /// Linear warm-up over `warmup_steps`, then cosine decay to 0 at `steps`.
    Cosine,
}

/// `[training]`: the optimisation and the trainer's bookkeeping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainingConfig {
    /// Seeds the initial weights, the shuffle, the noise and the train/validation split.
    pub seed: u64,
    /// Generator steps in the run.
    pub steps: u64,
    pub batch_size: usize,
    /// Discriminator steps per generator step (the paper: 2), each on its own batch.
    pub n_critic: u32,
    pub lr_generator: f64,
    pub lr_discriminator: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub lr_schedule: LrSchedule,
    pub warmup_steps: u64,
    /// k of the dynamic weighting (the paper: 3).
    pub dynamic_k: f64,
    /// An extra pixel loss against the ground truth (not in the paper; PathGAN adds 20·MSE).
    pub pixel_loss: Option<PixelLoss>,
    pub pixel_weight: f64,
    /// Shards mixed together by the shuffle (more mixes better, costs memory).
    pub shuffle_window: u32,
    /// The most bytes the loader may hold for a shuffle window (its kept samples and one
    /// shard's bytes; see `loader::check_window_memory`). A window that needs more is refused at the
    /// start. Never changes the batches.
    pub loader_memory: u64,
    /// Batches prepared ahead of the trainer.
    pub prefetch: usize,
    /// Threads decoding and rasterising (0: one per core). Never changes the batches.
    pub loader_threads: usize,
    /// Share of the dataset's maps held out for validation (every task of a map goes one way).
    pub validation_fraction: f64,
    /// At most this many validation samples are scored.
    pub validation_samples: usize,
    pub log_every: u64,
    pub validate_every: u64,
    pub checkpoint_every: u64,
    /// Checkpoints kept besides the one marked best.
    pub keep_checkpoints: usize,
    /// The region the generator learns: the paper's `rrt-union` or the `near-optimal` band
    /// (the dataset must carry it: `generation.near_optimal`).
    #[serde(default)]
    pub target: RegionKind,
    /// Turn every training sample by one of the 8 symmetries of the square (map, points and
    /// region together), drawn from (seed, epoch, sample).
    #[serde(default)]
    pub augment: bool,
    /// Fine-tune: a new run starts from this checkpoint's weights (Adam afresh; the run counts
    /// its own steps from 0). The model config must match the checkpoint's. The binary resolves
    /// a relative path against the current directory, then against its source tree.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<std::path::PathBuf>,
    /// Where training runs: `cpu`, `cuda` or `cuda:N` (CUDA needs a build with `--features
    /// cuda`). Not part of the trajectory: a run may resume on another device.
    pub device: DeviceName,
}

/// A training device as a config names it, parsed once where the config is read: `cpu`, `cuda`
/// (GPU 0) or `cuda:N`. Opening it is [`crate::open_device`]'s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DeviceName {
    #[default]
    Cpu,
    /// `cuda` is `Cuda(None)`, written back as it was.
    Cuda(Option<usize>),
}

impl std::str::FromStr for DeviceName {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cpu" => Ok(Self::Cpu),
            "cuda" => Ok(Self::Cuda(None)),
            _ => s
                .strip_prefix("cuda:")
                .and_then(|n| n.parse().ok())
                .map(|n| Self::Cuda(Some(n)))
                .ok_or_else(|| format!("{s:?}: expected cpu, cuda or cuda:N")),
        }
    }
}

impl std::fmt::Display for DeviceName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Cpu => f.write_str("cpu"),
            Self::Cuda(None) => f.write_str("cuda"),
            Self::Cuda(Some(n)) => write!(f, "cuda:{n}"),
        }
    }
}

impl Serialize for DeviceName {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for DeviceName {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let text = String::deserialize(deserializer)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

impl Default for TrainingConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            steps: 200,
            batch_size: 8,
            n_critic: 2,
            lr_generator: 1e-4,
            lr_discriminator: 1e-5,
            beta1: 0.5,
            beta2: 0.99,
            eps: 1e-8,
            lr_schedule: LrSchedule::Constant,
            warmup_steps: 0,
            dynamic_k: 3.0,
            pixel_loss: None,
            pixel_weight: 0.0,
            shuffle_window: 4,
            // 2 GiB: a 24 GiB, 2-core machine keeps most of its memory for the model, and a
            // default shard's window of 4 needs about 40 MB.
            loader_memory: 2 << 30,
            prefetch: 4,
            loader_threads: 0,
            validation_fraction: 0.1,
            validation_samples: 256,
            log_every: 10,
            validate_every: 100,
            checkpoint_every: 100,
            keep_checkpoints: 3,
            target: RegionKind::RrtUnion,
            augment: false,
            init_from: None,
            device: DeviceName::Cpu,
        }
    }
}

impl TrainingConfig {
    /// The first key out of range: (key, value, what was expected).
    pub fn check(&self) -> Result<(), (&'static str, String, &'static str)> {
        let positive = |v: f64| v > 0.0 && v.is_finite();
        if self.steps == 0 {
            return Err(("training.steps", "0".into(), "at least 1"));
        }
        if !(1..=4096).contains(&self.batch_size) {
            return Err(("training.batch_size", self.batch_size.to_string(), "1..=4096"));
        }
        if !(1..=16).contains(&self.n_critic) {
            return Err(("training.n_critic", self.n_critic.to_string(), "1..=16"));
        }
        for (key, v) in [
            ("training.lr_generator", self.lr_generator),
            ("training.lr_discriminator", self.lr_discriminator),
            ("training.eps", self.eps),
            ("training.dynamic_k", self.dynamic_k),
        ] {
            if !positive(v) {
                return Err((key, v.to_string(), "a positive number"));
            }
        }
        for (key, v) in [("training.beta1", self.beta1), ("training.beta2", self.beta2)] {
            if !(0.0..1.0).contains(&v) {
                return Err((key, v.to_string(), "a value in [0, 1)"));
            }
        }
        if !(self.pixel_weight >= 0.0 && self.pixel_weight.is_finite()) {
            return Err(("training.pixel_weight", self.pixel_weight.to_string(), "a number ≥ 0"));
        }
        if !(1..=1024).contains(&self.shuffle_window) {
            return Err(("training.shuffle_window", self.shuffle_window.to_string(), "1..=1024 shards"));
        }
        if self.loader_memory < 1 << 20 {
            return Err(("training.loader_memory", self.loader_memory.to_string(), "at least 1048576 bytes (1 MiB)"));
        }
        if !(1..=256).contains(&self.prefetch) {
            return Err(("training.prefetch", self.prefetch.to_string(), "1..=256 batches"));
        }
        if self.loader_threads > 1024 {
            return Err(("training.loader_threads", self.loader_threads.to_string(), "0..=1024 (0: one per core)"));
        }
        if !(self.validation_fraction > 0.0 && self.validation_fraction < 1.0) {
            return Err(("training.validation_fraction", self.validation_fraction.to_string(), "a share in (0, 1)"));
        }
        for (key, v) in [
            ("training.log_every", self.log_every),
            ("training.validate_every", self.validate_every),
            ("training.checkpoint_every", self.checkpoint_every),
        ] {
            if v == 0 {
                return Err((key, "0".into(), "at least 1 step"));
            }
        }
        if self.keep_checkpoints == 0 {
            return Err(("training.keep_checkpoints", "0".into(), "at least 1"));
        }
        Ok(())
    }

    /// The learning-rate factor at `step` (0-based).
    pub fn lr_factor(&self, step: u64) -> f64 {
        match self.lr_schedule {
            LrSchedule::Constant => 1.0,
            LrSchedule::Cosine => {
                if step < self.warmup_steps {
                    return (step + 1) as f64 / self.warmup_steps as f64;
                }
                let span = self.steps.saturating_sub(self.warmup_steps).max(1) as f64;
                let t = ((step - self.warmup_steps) as f64 / span).min(1.0);
                0.5 * (1.0 + (std::f64::consts::PI * t).cos())
            }
        }
    }

    /// What must match for `--resume`: this config with the fields that do not shape the
    /// trajectory (the run's length and its bookkeeping) at their defaults. Every field is named
    /// here, so a new one is classed as one or the other before the crate compiles. Under a
    /// cosine schedule the length sets the learning rate at every step, so it must match too.
    pub fn trajectory(&self) -> TrainingConfig {
        let Self {
            // Shape the trajectory.
            seed: _,
            batch_size: _,
            n_critic: _,
            lr_generator: _,
            lr_discriminator: _,
            beta1: _,
            beta2: _,
            eps: _,
            lr_schedule,
            warmup_steps: _,
            dynamic_k: _,
            pixel_loss: _,
            pixel_weight: _,
            shuffle_window: _,
            validation_fraction: _,
            target: _,
            augment: _,
            init_from: _,
            // Free: the length, and how the run is watched, kept and fed.
            steps,
            log_every: _,
            validate_every: _,
            checkpoint_every: _,
            keep_checkpoints: _,
            prefetch: _,
            loader_memory: _,
            loader_threads: _,
            validation_samples: _,
            device: _,
        } = self;
        let free = Self::default();
        Self {
            steps: if *lr_schedule == LrSchedule::Cosine { *steps } else { free.steps },
            log_every: free.log_every,
            validate_every: free.validate_every,
            checkpoint_every: free.checkpoint_every,
            keep_checkpoints: free.keep_checkpoints,
            prefetch: free.prefetch,
            loader_memory: free.loader_memory,
            loader_threads: free.loader_threads,
            validation_samples: free.validation_samples,
            device: free.device,
            ..self.clone()
        }
    }
}

impl lodestar_checkpoint::Checked for TrainingConfig {
    fn check(&self) -> Result<(), String> {
        TrainingConfig::check(self).map_err(|(key, value, expected)| format!("`{key}` = {value}: expected {expected}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resume_may_change_the_length_and_bookkeeping_but_not_the_trajectory() {
        let base = TrainingConfig::default();
        let longer = TrainingConfig { steps: base.steps * 2, log_every: 7, prefetch: 9, ..base.clone() };
        assert_eq!(base.trajectory(), longer.trajectory());
        let faster = TrainingConfig { lr_generator: base.lr_generator * 2.0, ..base.clone() };
        assert_ne!(base.trajectory(), faster.trajectory());
        // Under a cosine schedule the length sets every step's learning rate.
        let cosine = TrainingConfig { lr_schedule: LrSchedule::Cosine, ..base.clone() };
        let cosine_longer = TrainingConfig { steps: cosine.steps * 2, ..cosine.clone() };
        assert_ne!(cosine.trajectory(), cosine_longer.trajectory());
    }

    #[test]
    fn a_device_name_is_parsed_once_and_written_back_as_it_was() {
        for (text, name) in
            [("cpu", DeviceName::Cpu), ("cuda", DeviceName::Cuda(None)), ("cuda:3", DeviceName::Cuda(Some(3)))]
        {
            assert_eq!(text.parse::<DeviceName>(), Ok(name));
            assert_eq!(name.to_string(), text);
            let json = serde_json::to_string(&name).unwrap();
            assert_eq!(serde_json::from_str::<DeviceName>(&json).unwrap(), name);
        }
        for bad in ["gpu", "cuda:", "cuda:x", "CPU", ""] {
            let e = bad.parse::<DeviceName>().unwrap_err();
            assert!(e.contains("expected cpu, cuda or cuda:N"), "{bad}: {e}");
        }
        // In a config, the error names the value at its key.
        let e = serde_json::from_value::<TrainingConfig>(serde_json::json!({"device": "tpu"})).unwrap_err();
        assert!(e.to_string().contains("\"tpu\": expected cpu, cuda or cuda:N"), "{e}");
    }
}

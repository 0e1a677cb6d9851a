//! The pipeline config: one TOML file; unknown keys and out-of-range values are errors naming
//! the key. Every key has a built-in default (the paper's setting where it has one), so a file
//! holds only what it changes. `pipeline/default.toml` is embedded, so lodestar runs with no
//! file at all.

use lodestar_evaluator::EvaluationConfig;
use lodestar_gan::ModelConfig;
use lodestar_trainer::TrainingConfig;
use lodestar_world::MapFamily;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::Path;

/// The embedded default pipeline (`pipeline/default.toml`).
pub const DEFAULT_TOML: &str = include_str!("../../../pipeline/default.toml");

/// `[dataset]`: what to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DatasetConfig {
    /// The dataset's id, recorded in every shard.
    pub name: String,
    pub seed: u64,
    pub num_shards: u32,
    pub maps_per_shard: u32,
    /// Families to draw maps from, uniformly.
    pub families: Vec<MapFamily>,
    /// Map side in cells (the paper: 201).
    pub map_size: u32,
}

/// `[generation]`: how tasks and ground truth are made and stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GenerationConfig {
    pub min_tasks: u32,
    pub max_tasks: u32,
    /// Least start–goal distance, in cells.
    pub min_distance: f64,
    pub max_attempts_per_task: u32,
    /// RRT runs per task (the paper: 50).
    pub runs: u32,
    pub step: f64,
    pub goal_bias: f64,
    pub goal_radius: f64,
    pub max_iterations: u32,
    /// Side of the region image (the model's 64).
    pub region_size: u32,
    /// Width in region pixels of each path when rasterised.
    pub line_width: u32,
    /// Uncompressed bytes per MCAP chunk.
    pub chunk_size: u64,
    /// Write Foxglove preview channels.
    pub preview: bool,
    /// Also store each task's near-optimal band ([`RegionKind::NearOptimal`]) beside the paper's
    /// RRT union, so one dataset trains either target.
    ///
    /// [`RegionKind::NearOptimal`]: lodestar_shards::RegionKind::NearOptimal
    pub near_optimal: bool,
    /// δ of the band: the cells some start–goal path of cost ≤ (1 + δ)·c* crosses.
    pub near_optimal_delta: f64,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            name: "default".into(),
            seed: 1,
            num_shards: 4,
            maps_per_shard: 4,
            families: MapFamily::ALL.to_vec(),
            map_size: lodestar_world::DEFAULT_SIZE,
        }
    }
}

/// The paper's generation: 20–50 tasks a map, the union of 50 RRT runs of step 5.
impl Default for GenerationConfig {
    fn default() -> Self {
        Self {
            min_tasks: 20,
            max_tasks: 50,
            min_distance: 50.0,
            max_attempts_per_task: 1000,
            runs: 50,
            step: 5.0,
            goal_bias: 0.05,
            goal_radius: 5.0,
            max_iterations: 20_000,
            region_size: lodestar_world::MODEL_SIZE,
            line_width: 1,
            chunk_size: 256 * 1024,
            preview: true,
            near_optimal: false,
            // TransPath's path-probability cut: paths within 5% of the optimum.
            near_optimal_delta: 0.05,
        }
    }
}

/// The whole pipeline config. Sections and keys left out take the built-in defaults (each
/// section's `Default`), so a file holds only what it changes.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub dataset: DatasetConfig,
    pub generation: GenerationConfig,
    pub model: ModelConfig,
    pub training: TrainingConfig,
    pub evaluation: EvaluationConfig,
    pub retrain: crate::retrain::RetrainConfig,
}

/// A config that cannot work; the message names the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: `{key}` = {value}: expected {expected}")]
    Range { path: String, key: &'static str, value: String, expected: &'static str },
}

impl Config {
    /// The embedded default.
    pub fn default_pipeline() -> Self {
        Self::from_toml(DEFAULT_TOML, "pipeline/default.toml (embedded)").expect("the embedded default config is valid")
    }

    /// Reads a config file, or the embedded default for `None`.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            None => Ok(Self::default_pipeline()),
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .map_err(|source| ConfigError::Io { path: p.display().to_string(), source })?;
                Self::from_toml(&text, &p.display().to_string())
            }
        }
    }

    /// Parses and validates TOML; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let config: Config =
            toml::from_str(text).map_err(|e| ConfigError::Parse { path: origin.to_owned(), message: e.to_string() })?;
        config.validate(origin)?;
        Ok(config)
    }

    fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let range = |key: &'static str, value: String, expected: &'static str| ConfigError::Range {
            path: origin.to_owned(),
            key,
            value,
            expected,
        };
        let (d, g) = (&self.dataset, &self.generation);
        // The name is a folder under shards/: "." and ".." would land elsewhere.
        if d.name.is_empty()
            || d.name.starts_with('.')
            || !d.name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        {
            return Err(range(
                "dataset.name",
                format!("{:?}", d.name),
                "a non-empty name of letters, digits, - _ . not starting with .",
            ));
        }
        if !(1..=lodestar_shards::manifest::MAX_SHARDS).contains(&d.num_shards) {
            return Err(range("dataset.num_shards", d.num_shards.to_string(), "1..=1000000"));
        }
        if !(1..=100_000).contains(&d.maps_per_shard) {
            return Err(range("dataset.maps_per_shard", d.maps_per_shard.to_string(), "1..=100000"));
        }
        if d.families.is_empty() {
            return Err(range("dataset.families", "[]".into(), "at least one family"));
        }
        if !(32..=4096).contains(&d.map_size) {
            return Err(range("dataset.map_size", d.map_size.to_string(), "32..=4096"));
        }
        if g.min_tasks == 0 || g.min_tasks > g.max_tasks || g.max_tasks > 10_000 {
            return Err(range(
                "generation.min_tasks",
                format!("{}..{}", g.min_tasks, g.max_tasks),
                "1 ≤ min_tasks ≤ max_tasks ≤ 10000",
            ));
        }
        if !(g.min_distance >= 0.0 && g.min_distance < d.map_size as f64) {
            return Err(range("generation.min_distance", g.min_distance.to_string(), "0 ≤ min_distance < map_size"));
        }
        if !(1..=1_000_000).contains(&g.max_attempts_per_task) {
            return Err(range("generation.max_attempts_per_task", g.max_attempts_per_task.to_string(), "1..=1000000"));
        }
        if !(1..=10_000).contains(&g.runs) {
            return Err(range("generation.runs", g.runs.to_string(), "1..=10000"));
        }
        if !(g.step >= 0.01 && g.step <= d.map_size as f64) {
            return Err(range("generation.step", g.step.to_string(), "0.01 ≤ step ≤ map_size cells"));
        }
        if !(0.0..=1.0).contains(&g.goal_bias) {
            return Err(range("generation.goal_bias", g.goal_bias.to_string(), "a probability in [0, 1]"));
        }
        if !(g.goal_radius > 0.0 && g.goal_radius.is_finite()) {
            return Err(range("generation.goal_radius", g.goal_radius.to_string(), "a positive number of cells"));
        }
        // With the step, this bounds a run's time (a step of 1e-9 once ran for ever).
        if !(1..=10_000_000).contains(&g.max_iterations) {
            return Err(range("generation.max_iterations", g.max_iterations.to_string(), "1..=10000000"));
        }
        if !(8..=lodestar_shards::sample::MAX_REGION_SIDE).contains(&g.region_size) {
            return Err(range("generation.region_size", g.region_size.to_string(), "8..=1024"));
        }
        if !(1..=16).contains(&g.line_width) {
            return Err(range("generation.line_width", g.line_width.to_string(), "1..=16"));
        }
        if !(4096..=lodestar_shards::reader::MAX_CHUNK_BYTES / 2).contains(&g.chunk_size) {
            return Err(range("generation.chunk_size", g.chunk_size.to_string(), "4096..=33554432 bytes"));
        }
        if !(g.near_optimal_delta > 0.0 && g.near_optimal_delta <= 1.0) {
            return Err(range("generation.near_optimal_delta", g.near_optimal_delta.to_string(), "a share in (0, 1]"));
        }
        let checks = [self.model.check(), self.training.check(), self.evaluation.check(), self.retrain.check()];
        if let Some(Err((key, value, expected))) = checks.into_iter().find(|c| c.is_err()) {
            return Err(range(key, value, expected));
        }
        Ok(())
    }

    /// The sections that decide a dataset's bytes, as canonical JSON.
    pub fn generation_json(&self) -> String {
        let mut generation = serde_json::to_value(&self.generation).expect("config serialises");
        if !self.generation.near_optimal {
            // Datasets without the band keep the hash they had before the band existed.
            let keys = generation.as_object_mut().expect("a struct serialises to an object");
            keys.remove("near_optimal");
            keys.remove("near_optimal_delta");
        }
        serde_json::to_string(&serde_json::json!({ "dataset": self.dataset, "generation": generation }))
            .expect("config serialises")
    }

    /// SHA-256 (hex) of [`Config::generation_json`]: shards record it, so a shard made by another
    /// config is recognised.
    pub fn generation_hash(&self) -> String {
        lodestar_shards::sha256_hex(self.generation_json().as_bytes())
    }

    /// SHA-256 (hex) of the whole effective config.
    pub fn hash(&self) -> String {
        Sha256::digest(serde_json::to_vec(self).expect("config serialises"))
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every key, as TOML: the text the tests below edit.
    fn full(config: &Config) -> String {
        toml::to_string(config).unwrap()
    }

    #[test]
    fn default_is_valid_and_tiny_too() {
        let d = Config::default_pipeline();
        assert_eq!(d.dataset.map_size, 201);
        Config::from_toml(include_str!("../../../pipeline/tiny.toml"), "tiny.toml").unwrap();
    }

    #[test]
    fn a_file_holds_only_what_it_changes() {
        assert_eq!(Config::from_toml("", "empty.toml").unwrap(), Config::default());
        let c = Config::from_toml("[training]\nsteps = 7\n", "part.toml").unwrap();
        assert_eq!(c.training.steps, 7);
        assert_eq!(c.training.batch_size, Config::default().training.batch_size);
        assert_eq!(c.generation, Config::default().generation);
        // The full rendering of any config reads back as the same config.
        for text in [DEFAULT_TOML, include_str!("../../../pipeline/tiny.toml")] {
            let c = Config::from_toml(text, "x").unwrap();
            assert_eq!(Config::from_toml(&full(&c), "full").unwrap(), c);
        }
        let e = Config::from_toml("[training]\nstepz = 7\n", "part.toml").unwrap_err().to_string();
        assert!(e.contains("part.toml") && e.contains("stepz"), "{e}");
    }

    #[test]
    fn the_band_changes_the_dataset_hash_only_when_it_is_made() {
        let tiny = include_str!("../../../pipeline/tiny.toml");
        let plain = Config::from_toml(tiny, "tiny.toml").unwrap();
        let with = |keys: &str| tiny.replace("[generation]\n", &format!("[generation]\n{keys}\n"));
        // Without the band, the canonical JSON is what it was before the band existed.
        assert!(!plain.generation_json().contains("near_optimal"));
        let banded = Config::from_toml(&with("near_optimal = true"), "b").unwrap();
        assert!(banded.generation_json().contains("\"near_optimal_delta\":0.05"));
        assert_ne!(plain.generation_hash(), banded.generation_hash());
        // A δ alone (without the band) decides nothing.
        let delta_only = with("near_optimal_delta = 0.2");
        assert_eq!(Config::from_toml(&delta_only, "d").unwrap().generation_hash(), plain.generation_hash());
        let bad = with("near_optimal_delta = 0");
        let e = Config::from_toml(&bad, "x.toml").unwrap_err().to_string();
        assert!(e.contains("x.toml") && e.contains("generation.near_optimal_delta"), "{e}");
    }

    #[test]
    fn unknown_and_out_of_range_keys_are_named() {
        let default = full(&Config::default_pipeline());
        let bad = default.replace("runs = 50", "runs = 50\nrunz = 3");
        let e = Config::from_toml(&bad, "x.toml").unwrap_err().to_string();
        assert!(e.contains("x.toml") && e.contains("runz"), "{e}");
        let bad = default.replace("goal_bias = 0.05", "goal_bias = 1.5");
        let e = Config::from_toml(&bad, "x.toml").unwrap_err().to_string();
        assert!(e.contains("generation.goal_bias") && e.contains("[0, 1]"), "{e}");
        let bad = default.replace("\"rooms\", ", "\"caves\", ");
        let e = Config::from_toml(&bad, "x.toml").unwrap_err().to_string();
        assert!(e.contains("caves") && e.contains("families"), "{e}");
        // Keys that once let a config run for ever, allocate without bound, or name a folder
        // outside checkpoints/.
        for (from, to, key) in [
            ("max_iterations = 20000", "max_iterations = 4294967295", "generation.max_iterations"),
            ("step = 5.0", "step = 1e-9", "generation.step"),
            ("examples = 6", "examples = 1000000", "evaluation.examples"),
            ("run = \"retrain\"", "run = \"..\"", "retrain.run"),
            ("name = \"default\"", "name = \"..\"", "dataset.name"),
        ] {
            let bad = default.replacen(from, to, 1);
            assert_ne!(bad, default, "{from}");
            let e = Config::from_toml(&bad, "x.toml").unwrap_err().to_string();
            assert!(e.contains("x.toml") && e.contains(key), "{key}: {e}");
        }
    }
}

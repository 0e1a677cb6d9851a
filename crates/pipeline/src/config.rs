//! The pipeline config: one TOML file; unknown keys and out-of-range values are errors naming
//! the key. Every key has a built-in default (the paper's setting where it has one), so a file
//! holds only what it changes. `pipeline/default.toml` is embedded, so lodestar runs with no
//! file at all.

use lodestar_evaluator::EvaluationConfig;
use lodestar_gan::ModelConfig;
pub use lodestar_generate::{DatasetConfig, GenerationConfig, GenerationSpec};
use lodestar_trainer::TrainingConfig;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::Path;

/// The embedded default pipeline (`pipeline/default.toml`).
pub const DEFAULT_TOML: &str = include_str!("../../../pipeline/default.toml");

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
    #[error("{path}: {source}")]
    Crops { path: String, source: lodestar_generate::CropError },
}

impl Config {
    /// The embedded default.
    pub fn default_pipeline() -> Self {
        Self::from_toml(DEFAULT_TOML, "pipeline/default.toml (embedded)").expect("the embedded default config is valid")
    }

    /// Reads a config file, or the embedded default for `None`. A file's `dataset.crops` maps
    /// are taken from its folder.
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            None => Ok(Self::default_pipeline()),
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .map_err(|source| ConfigError::Io { path: p.display().to_string(), source })?;
                let base = p.parent().unwrap_or(Path::new("."));
                Self::from_toml_in(&text, &p.display().to_string(), base)
            }
        }
    }

    /// Parses and validates TOML; `origin` names it in errors, and `dataset.crops` maps are taken
    /// from the working directory.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Self::from_toml_in(text, origin, Path::new("."))
    }

    /// [`Config::from_toml`] with `dataset.crops` maps taken from `base`: they are read, and the
    /// config sealed with their digest ([`lodestar_generate::crops::seal`]).
    pub fn from_toml_in(text: &str, origin: &str, base: &Path) -> Result<Self, ConfigError> {
        let mut config: Config =
            toml::from_str(text).map_err(|e| ConfigError::Parse { path: origin.to_owned(), message: e.to_string() })?;
        config.validate(origin)?;
        lodestar_generate::crops::seal(&mut config.dataset, base)
            .map_err(|source| ConfigError::Crops { path: origin.to_owned(), source })?;
        Ok(config)
    }

    fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let range = |key: &'static str, value: String, expected: &'static str| ConfigError::Range {
            path: origin.to_owned(),
            key,
            value,
            expected,
        };
        let spec_check = GenerationSpec::check_sections(&self.dataset, &self.generation);
        let checks =
            [spec_check, self.model.check(), self.training.check(), self.evaluation.check(), self.retrain.check()];
        if let Some(Err((key, value, expected))) = checks.into_iter().find(|c| c.is_err()) {
            return Err(range(key, value, expected));
        }
        // Only a car's tasks have headings (a car's dataset with a point model is refused where
        // training starts, so that `generate` needs no [model]).
        if self.generation.robot != lodestar_generate::Robot::Car
            && self.model.conditioning == lodestar_gan::Conditioning::Pose
        {
            return Err(range(
                "model.conditioning",
                "\"pose\"".into(),
                "\"point\" unless generation.robot = \"car\" (a point's tasks have no heading)",
            ));
        }
        Ok(())
    }

    /// What a generation worker needs of this config.
    pub fn spec(&self) -> GenerationSpec {
        GenerationSpec { dataset: self.dataset.clone(), generation: self.generation.clone() }
    }

    /// The sections that decide a dataset's bytes, as canonical JSON.
    pub fn generation_json(&self) -> String {
        GenerationSpec::json_of(&self.dataset, &self.generation)
    }

    /// SHA-256 (hex) of [`Config::generation_json`]: shards record it.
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

impl lodestar_world::Classify for ConfigError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        lodestar_world::ErrorKind::BadInput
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

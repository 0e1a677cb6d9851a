//! `meta.json`, one schema for every reader and the trainer that writes it. The parts that other
//! crates own stay theirs: the model config (the gan crate), the training config and the loader's
//! position (the trainer) are type parameters, each checked by its owner through [`Checked`] when
//! the file is read, so a reader that does not need a part leaves it as raw JSON.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The version of [`Meta`]'s schema.
pub const META_FORMAT: u32 = 1;

/// A part of [`Meta`] that its owner checks once, when the file is read: inference uses the
/// values as given (a point radius of 3·10⁶ once looped for minutes).
pub trait Checked {
    /// `Err` says which key is wrong and what was expected.
    fn check(&self) -> Result<(), String>;
}

/// A part read as raw JSON is not checked here (its owner reads it).
impl Checked for serde_json::Value {
    fn check(&self) -> Result<(), String> {
        Ok(())
    }
}

/// A checkpoint's `meta.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Meta<Model, Training = serde_json::Value, Position = serde_json::Value> {
    pub format_version: u32,
    pub run: String,
    pub step: u64,
    /// The loader's position after the last batch this checkpoint has seen.
    pub position: Position,
    pub seed: u64,
    /// The trainer draws all randomness from counters (seed, epoch, cursor), so the position is
    /// the whole RNG state.
    pub rng: String,
    pub model: Model,
    pub training: Training,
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

#[derive(Debug, thiserror::Error)]
pub enum MetaError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
}

impl lodestar_world::Classify for MetaError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        match self {
            Self::Io { .. } => lodestar_world::ErrorKind::Failed,
            Self::Invalid { .. } => lodestar_world::ErrorKind::BadInput,
        }
    }
}

impl<Model, Training, Position> Meta<Model, Training, Position>
where
    Model: DeserializeOwned + Checked,
    Training: DeserializeOwned + Checked,
    Position: DeserializeOwned,
{
    /// `dir/meta.json`, read, parsed and checked: its format version, then the model and
    /// training parts by their owners' rules.
    pub fn load(dir: &Path) -> Result<Self, MetaError> {
        let path = dir.join(crate::META);
        let bytes = std::fs::read(&path).map_err(|source| MetaError::Io { path: path.clone(), source })?;
        Self::parse(&bytes, &path)
    }

    /// [`Meta::load`], or `None` for a folder without `meta.json` (a bare generator).
    pub fn load_if_present(dir: &Path) -> Result<Option<Self>, MetaError> {
        match Self::load(dir) {
            Err(MetaError::Io { source, .. }) if source.kind() == std::io::ErrorKind::NotFound => Ok(None),
            other => other.map(Some),
        }
    }

    fn parse(bytes: &[u8], path: &Path) -> Result<Self, MetaError> {
        let invalid = |message: String| MetaError::Invalid { path: path.to_owned(), message };
        let meta: Self = serde_json::from_slice(bytes).map_err(|e| invalid(e.to_string()))?;
        if meta.format_version != META_FORMAT {
            return Err(invalid(format!(
                "`format_version` = {}: expected {META_FORMAT} (written by another version of lodestar)",
                meta.format_version
            )));
        }
        meta.model.check().map_err(&invalid)?;
        meta.training.check().map_err(&invalid)?;
        Ok(meta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A model part with one bounded key, as the gan crate's config is.
    #[derive(Debug, Deserialize)]
    struct Radius {
        point_radius: u32,
    }

    impl Checked for Radius {
        fn check(&self) -> Result<(), String> {
            match self.point_radius {
                0..=8 => Ok(()),
                r => Err(format!("`model.point_radius` = {r}: expected 0..=8")),
            }
        }
    }

    fn meta_json(format_version: u32, point_radius: u32) -> String {
        format!(
            r#"{{"format_version": {format_version}, "run": "r", "step": 3, "position": {{"epoch": 0}}, "seed": 1,
               "rng": "counter", "model": {{"point_radius": {point_radius}}}, "training": {{}}, "config": {{}},
               "config_hash": "h", "dataset": {{"id": "d", "manifest_digest": "m", "total_samples": 9}},
               "optimizer_steps": [3, 6, 6], "metrics": {{}}}}"#
        )
    }

    #[test]
    fn a_meta_is_read_checked_by_its_parts_owners_and_refused_naming_the_key() {
        let dir = tempfile::tempdir().unwrap();
        assert!(Meta::<Radius>::load_if_present(dir.path()).unwrap().is_none(), "no meta.json: a bare generator");
        assert!(matches!(Meta::<Radius>::load(dir.path()), Err(MetaError::Io { .. })));

        std::fs::write(dir.path().join(crate::META), meta_json(1, 2)).unwrap();
        let meta = Meta::<Radius>::load(dir.path()).unwrap();
        assert_eq!((meta.step, meta.model.point_radius, meta.dataset.total_samples), (3, 2, 9));
        assert_eq!(meta.position["epoch"], 0);

        std::fs::write(dir.path().join(crate::META), meta_json(1, 3_000_000)).unwrap();
        let e = Meta::<Radius>::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("meta.json") && e.contains("model.point_radius") && e.contains("0..=8"), "{e}");

        std::fs::write(dir.path().join(crate::META), meta_json(2, 2)).unwrap();
        let e = Meta::<Radius>::load_if_present(dir.path()).unwrap_err().to_string();
        assert!(e.contains("`format_version` = 2: expected 1"), "{e}");

        std::fs::write(dir.path().join(crate::META), "{\"run\": 1}").unwrap();
        assert!(matches!(Meta::<Radius>::load(dir.path()), Err(MetaError::Invalid { .. })));
    }
}

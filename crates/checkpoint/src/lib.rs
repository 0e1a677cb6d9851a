//! The checkpoint layout (DESIGN: Checkpoint), named once: the files of a checkpoint folder, a
//! run folder's `step-NNNNNN/` checkpoints and its `latest` and `best` pointers, and how a path a
//! user gives (a checkpoint, or a run that stands for its latest) resolves to a checkpoint.
//!
//! This crate owns those names, the rules for reading the pointers, and `meta.json`'s one schema
//! ([`Meta`], read and checked once). It must not know what the networks' files hold, nor what
//! the parts of `meta.json` that other crates own mean: the gan crate reads and writes the
//! networks and checks the model config, and the trainer writes checkpoints, their pointers and
//! its own state (the training config, the loader's position).

mod meta;

pub use meta::{Checked, DatasetRef, META_FORMAT, Meta, MetaError};
use std::path::{Path, PathBuf};

/// A checkpoint's metadata: the run, the step, the model and training configs.
pub const META: &str = "meta.json";
/// The generator's weights, all inference needs beside [`META`].
pub const GENERATOR: &str = "generator.safetensors";
/// The map discriminator's weights.
pub const MAP_DISCRIMINATOR: &str = "d_map.safetensors";
/// The point discriminator's weights.
pub const POINT_DISCRIMINATOR: &str = "d_point.safetensors";
/// The optimisers' moments (left out of shipped models, so a fine-tune starts Adam afresh).
pub const OPTIMIZER: &str = "optimizer.safetensors";
/// The run folder's file naming its newest complete checkpoint.
pub const LATEST: &str = "latest";
/// The run folder's file naming the checkpoint the retrain cycle promoted.
pub const BEST: &str = "best";

/// A run folder's pointer files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pointer {
    Latest,
    Best,
}

impl Pointer {
    pub fn file_name(self) -> &'static str {
        match self {
            Self::Latest => LATEST,
            Self::Best => BEST,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LayoutError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(
        "{path}: names {name:?}, which is not a complete checkpoint of this run (expected step-NNNNNN, with {META})"
    )]
    BadPointer { path: PathBuf, name: String },
}

/// A step's checkpoint folder name, `step-NNNNNN`.
pub fn step_name(step: u64) -> String {
    format!("step-{step:06}")
}

/// The step of a `step-NNNNNN` name (six digits or more).
pub fn parse_step_name(name: &str) -> Option<u64> {
    let digits = name.strip_prefix("step-")?;
    (digits.len() >= 6 && digits.bytes().all(|b| b.is_ascii_digit())).then(|| digits.parse().ok())?
}

/// Whether `dir` is a checkpoint folder (it holds [`META`]); one being written is not, since a
/// checkpoint's folder gets its final name only when complete.
pub fn is_checkpoint(dir: &Path) -> bool {
    dir.join(META).is_file()
}

/// The checkpoint a run folder's pointer names, `None` when the pointer does not exist. The name
/// must be a step's and its folder a checkpoint: a pointer is never followed out of the run.
pub fn read_pointer(run: &Path, pointer: Pointer) -> Result<Option<PathBuf>, LayoutError> {
    let path = run.join(pointer.file_name());
    let name = match std::fs::read_to_string(&path) {
        Ok(s) => s.trim().to_owned(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(LayoutError::Io { path, source }),
    };
    let dir = run.join(&name);
    if parse_step_name(&name).is_none() || !is_checkpoint(&dir) {
        return Err(LayoutError::BadPointer { path, name });
    }
    Ok(Some(dir))
}

/// The checkpoint `dir` stands for: `dir` itself when it is a checkpoint or has no `latest`
/// pointer (a bare generator, or a path the caller will report), else the checkpoint a run
/// folder's `latest` names. Read without the run's lock, so it works beside a trainer.
pub fn resolve(dir: &Path) -> Result<PathBuf, LayoutError> {
    if is_checkpoint(dir) {
        return Ok(dir.to_owned());
    }
    Ok(read_pointer(dir, Pointer::Latest)?.unwrap_or_else(|| dir.to_owned()))
}

impl lodestar_world::Classify for LayoutError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        match self {
            Self::BadPointer { .. } => lodestar_world::ErrorKind::BadInput,
            Self::Io { .. } => lodestar_world::ErrorKind::Failed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_names_round_trip_and_others_are_not_steps() {
        assert_eq!(step_name(42), "step-000042");
        assert_eq!(parse_step_name(&step_name(1_234_567)), Some(1_234_567));
        for bad in ["step-12", "step-00001a", "latest", "step-", "../step-000001"] {
            assert_eq!(parse_step_name(bad), None, "{bad}");
        }
    }

    #[test]
    fn a_run_resolves_to_its_latest_checkpoint_and_a_bad_pointer_is_named() {
        let run = tempfile::tempdir().unwrap();
        let step = run.path().join(step_name(3));
        std::fs::create_dir(&step).unwrap();
        std::fs::write(step.join(META), b"{}").unwrap();
        assert_eq!(resolve(&step).unwrap(), step, "a checkpoint is itself");
        assert_eq!(resolve(run.path()).unwrap(), run.path(), "no pointer: the folder as given");
        std::fs::write(run.path().join(LATEST), "step-000003\n").unwrap();
        assert_eq!(resolve(run.path()).unwrap(), step);
        assert_eq!(read_pointer(run.path(), Pointer::Best).unwrap(), None);
        // A pointer out of the run, or to an incomplete step, is refused with its file named.
        for name in ["../elsewhere", "step-000004"] {
            std::fs::write(run.path().join(BEST), name).unwrap();
            let e = read_pointer(run.path(), Pointer::Best).unwrap_err();
            assert!(matches!(&e, LayoutError::BadPointer { name: n, .. } if n == name), "{e}");
            assert!(e.to_string().contains("best"), "{e}");
        }
    }
}

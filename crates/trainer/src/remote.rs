//! A run kept in a store (`--checkpoints s3://bucket/runs`): the trainer works in a local staging
//! folder as always ([`RunDir`]), restores from the store before the first step and publishes
//! every checkpoint it commits.
//!
//! The store holds the same layout as a local run, `RUN/step-NNNNNN/…`, `RUN/latest`, the metrics
//! log and the TensorBoard file. Publishing a checkpoint is atomic in the store's own terms:
//! 1. every file but `meta.json`, create-only (a file a killed attempt left is compared; the
//!    trainer is deterministic, so equal bytes are that attempt's, and different bytes under a
//!    checkpoint without `meta.json` are an unfinished one's and are replaced);
//! 2. `meta.json`, create-only: from here the checkpoint is complete;
//! 3. the logs and plots (plain puts);
//! 4. `latest`, which therefore only ever names a complete checkpoint;
//! 5. old checkpoints beyond `keep_checkpoints`, `meta.json` first, so none is ever half there.
//!
//! One trainer per run: object stores have no lock, so two trainers on the same URL (which the
//! local lock file stops on one disk) must be kept apart by the scheduler.

use crate::run_dir::{RunDir, fault_point};
use lodestar_checkpoint::{BEST, LATEST, META, parse_step_name, step_name};
use lodestar_shards::{Created, DatasetStore, LocalDir, SharedStore};
use std::path::Path;

/// The run-level files published after each checkpoint and restored before a resume.
const RUN_FILES: [&str; 3] = ["metrics.jsonl", "losses.png", "val_iou.png"];
const TENSORBOARD: &str = "tensorboard";

#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    #[error("{location}: {source}")]
    Io { location: String, source: std::io::Error },
    #[error(
        "{location}: already holds a complete checkpoint with other bytes ({file}); another run wrote it, or this one changed: start another --run"
    )]
    Conflict { location: String, file: String },
    #[error("{location}: names {name:?}, which is not a complete checkpoint (no meta.json)")]
    BadPointer { location: String, name: String },
    #[error("{location}: neither a checkpoint (meta.json) nor a run (latest)")]
    NotACheckpoint { location: String },
}

impl lodestar_world::Classify for RemoteError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        match self {
            Self::Io { .. } => lodestar_world::ErrorKind::Failed,
            _ => lodestar_world::ErrorKind::BadInput,
        }
    }
}

/// A run folder in a store.
#[derive(Clone)]
pub struct RemoteRun {
    store: SharedStore,
}

impl std::fmt::Debug for RemoteRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RemoteRun").field("location", &self.store.locate("")).finish()
    }
}

impl RemoteRun {
    /// `store` is rooted at the run (`…/runs/RUN`).
    pub fn new(store: SharedStore) -> Self {
        Self { store }
    }

    pub fn locate(&self, name: &str) -> String {
        self.store.locate(name)
    }

    fn io(&self, name: &str) -> impl FnOnce(std::io::Error) -> RemoteError + use<> {
        store_io(self.store.as_ref(), name)
    }

    fn read(&self, name: &str) -> Result<Option<Vec<u8>>, RemoteError> {
        self.store.read(name).map_err(self.io(name))
    }

    /// The checkpoint `latest` names, if any; it must be complete.
    pub fn latest(&self) -> Result<Option<String>, RemoteError> {
        pointer(self.store.as_ref(), LATEST)
    }

    /// Copies the run's `latest` checkpoint (and `best`), its logs and TensorBoard file into the
    /// staging folder, so that the trainer resumes as from a local run. Returns the checkpoint.
    pub fn restore_into(&self, run: &RunDir) -> Result<Option<String>, RemoteError> {
        let Some(latest) = self.latest()? else { return Ok(None) };
        let root = run.root();
        let mut names = self.store.list(&latest).map_err(self.io(&latest))?;
        names.extend(self.store.list(TENSORBOARD).map_err(self.io(TENSORBOARD))?);
        names.extend(RUN_FILES.iter().map(|s| (*s).to_owned()));
        let best = pointer(self.store.as_ref(), BEST).ok().flatten();
        if let Some(best) = &best {
            if *best != latest {
                names.extend(self.store.list(best).map_err(self.io(best))?);
            }
            names.push(BEST.to_owned());
        }
        // The pointer last: the staging folder's `latest` too names only a complete checkpoint.
        names.push(LATEST.to_owned());
        let staging = LocalDir::new(root);
        for name in &names {
            if let Some(bytes) = self.read(name)? {
                staging.write(name, &bytes).map_err(store_io(&staging, name))?;
            }
        }
        tracing::info!(checkpoint = %self.locate(&latest), "restored from the store");
        Ok(Some(latest))
    }

    /// Publishes the committed local checkpoint `step` (see the module's order), then keeps the
    /// newest `keep` in the store (and whatever `latest` and `best` name).
    pub fn publish(&self, run: &RunDir, step: u64, keep: usize) -> Result<(), RemoteError> {
        let name = step_name(step);
        let local = run.root().join(&name);
        let mut files: Vec<String> = Vec::new();
        for entry in std::fs::read_dir(&local).map_err(|source| local_io(&local, source))? {
            let entry = entry.map_err(|source| local_io(&local, source))?;
            let file = entry.file_name().to_string_lossy().into_owned();
            if entry.file_type().map_err(|source| local_io(&local, source))?.is_file() && file != META {
                files.push(file);
            }
        }
        files.sort();
        let complete = self.read(&format!("{name}/{META}"))?.is_some();
        for file in &files {
            let bytes = read_local(&local.join(file))?;
            self.put_checkpoint_file(&name, file, &bytes, complete)?;
        }
        fault_point("publish-before-meta", step);
        let meta = read_local(&local.join(META))?;
        let key = format!("{name}/{META}");
        // A complete checkpoint of this step (a run killed before `latest` moved) keeps its own
        // meta.json: its weights equal these (checked above); only the metrics' wall times differ.
        self.store.put_create(&key, &meta).map_err(self.io(&key))?;
        for file in RUN_FILES {
            if let Ok(bytes) = std::fs::read(run.root().join(file)) {
                self.store.write(file, &bytes).map_err(self.io(file))?;
            }
        }
        let tb = run.root().join(TENSORBOARD);
        if let Ok(entries) = std::fs::read_dir(&tb) {
            for entry in entries.flatten() {
                let key = format!("{TENSORBOARD}/{}", entry.file_name().to_string_lossy());
                let bytes = read_local(&entry.path())?;
                self.store.write(&key, &bytes).map_err(self.io(&key))?;
            }
        }
        fault_point("publish-before-latest", step);
        self.store.write(LATEST, format!("{name}\n").as_bytes()).map_err(self.io(LATEST))?;
        if let Ok(best) = std::fs::read(run.root().join(BEST)) {
            self.store.write(BEST, &best).map_err(self.io(BEST))?;
        }
        tracing::debug!(checkpoint = %self.locate(&name), "checkpoint published");
        self.prune(keep)
    }

    fn put_checkpoint_file(&self, step: &str, file: &str, bytes: &[u8], complete: bool) -> Result<(), RemoteError> {
        let key = format!("{step}/{file}");
        if self.store.put_create(&key, bytes).map_err(self.io(&key))? == Created::Created {
            return Ok(());
        }
        if self.read(&key)?.as_deref() == Some(bytes) {
            return Ok(());
        }
        if complete {
            return Err(RemoteError::Conflict { location: self.locate(step), file: file.to_owned() });
        }
        // Left by an attempt that never wrote meta.json: nothing names it, so it is replaced.
        self.store.write(&key, bytes).map_err(self.io(&key))
    }

    /// Removes checkpoints beyond the newest `keep`, never the ones `latest` or `best` name.
    fn prune(&self, keep: usize) -> Result<(), RemoteError> {
        let protected: Vec<String> = [self.latest().ok().flatten(), pointer(self.store.as_ref(), BEST).ok().flatten()]
            .into_iter()
            .flatten()
            .collect();
        let all = self.store.list("").map_err(self.io(""))?;
        let mut steps: Vec<(u64, &str)> = all
            .iter()
            .filter_map(|n| {
                let (dir, file) = n.split_once('/')?;
                (file == META).then_some(())?;
                Some((parse_step_name(dir)?, dir))
            })
            .collect();
        steps.sort();
        let cut = steps.len().saturating_sub(keep);
        for (_, dir) in &steps[..cut] {
            if protected.iter().any(|p| p == dir) {
                continue;
            }
            let meta = format!("{dir}/{META}");
            self.store.delete(&meta).map_err(self.io(&meta))?;
            for n in all.iter().filter(|n| n.strip_prefix(dir).is_some_and(|r| r.starts_with('/'))) {
                self.store.delete(n).map_err(self.io(n))?;
            }
        }
        Ok(())
    }
}

/// An I/O error on `name` in `store`, named by its location.
fn store_io(store: &dyn DatasetStore, name: &str) -> impl FnOnce(std::io::Error) -> RemoteError + use<> {
    let location = store.locate(name);
    move |source| RemoteError::Io { location, source }
}

/// The checkpoint a pointer file names, checked complete.
fn pointer(store: &dyn DatasetStore, file: &str) -> Result<Option<String>, RemoteError> {
    let Some(bytes) = store.read(file).map_err(store_io(store, file))? else {
        return Ok(None);
    };
    let name = String::from_utf8_lossy(&bytes).trim().to_owned();
    let meta = format!("{name}/{META}");
    let complete = parse_step_name(&name).is_some() && store.read(&meta).map_err(store_io(store, &meta))?.is_some();
    if !complete {
        return Err(RemoteError::BadPointer { location: store.locate(file), name });
    }
    Ok(Some(name))
}

fn local_io(path: &Path, source: std::io::Error) -> RemoteError {
    RemoteError::Io { location: path.display().to_string(), source }
}

fn read_local(path: &Path) -> Result<Vec<u8>, RemoteError> {
    std::fs::read(path).map_err(|source| local_io(path, source))
}

/// Copies one checkpoint out of a store into `into`, for the commands that read one (`eval`,
/// `plan`): the store is rooted at a checkpoint (it has `meta.json`) or at a run (its `latest`).
/// Returns the checkpoint's step folder name, or "" when the store is the checkpoint itself.
pub fn fetch_checkpoint(store: &dyn DatasetStore, into: &Path) -> Result<String, RemoteError> {
    let io = |name: &str| store_io(store, name);
    let prefix = if store.read(META).map_err(io(META))?.is_some() {
        String::new()
    } else {
        match pointer(store, LATEST)? {
            Some(name) => name,
            None => return Err(RemoteError::NotACheckpoint { location: store.locate("") }),
        }
    };
    for name in store.list(&prefix).map_err(io(&prefix))? {
        let rel = if prefix.is_empty() { name.as_str() } else { &name[prefix.len() + 1..] };
        // A checkpoint's own evaluation output is not part of it.
        if rel.starts_with("eval/") {
            continue;
        }
        let bytes = store.read(&name).map_err(io(&name))?.unwrap_or_default();
        let local = LocalDir::new(into);
        local.write(rel, &bytes).map_err(store_io(&local, rel))?;
    }
    Ok(prefix)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn fake(dir: &Path, weights: &[u8]) -> Result<(), String> {
        std::fs::write(dir.join("weights.safetensors"), weights).map_err(|e| e.to_string())?;
        std::fs::write(dir.join(META), b"{}").map_err(|e| e.to_string())
    }

    #[test]
    fn publish_restore_prune_and_conflicts() {
        let (stage, store) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let remote = RemoteRun::new(Arc::new(LocalDir::new(store.path())));
        let run = RunDir::open(stage.path(), "r").unwrap();
        for step in 1..=3 {
            run.commit(step, 2, |d| fake(d, format!("w{step}").as_bytes())).unwrap().unwrap();
            std::fs::write(run.metrics_path(), format!("{step}\n")).unwrap();
            remote.publish(&run, step, 2).unwrap();
        }
        assert_eq!(remote.latest().unwrap().as_deref(), Some("step-000003"));
        let names = LocalDir::new(store.path()).list("").unwrap();
        assert!(!names.iter().any(|n| n.starts_with("step-000001")), "{names:?}");
        assert!(names.contains(&"step-000002/meta.json".to_owned()), "{names:?}");

        // A killed attempt left step 4's weights (other bytes) but no meta.json: replaced.
        std::fs::create_dir_all(store.path().join("step-000004")).unwrap();
        std::fs::write(store.path().join("step-000004/weights.safetensors"), b"partial").unwrap();
        run.commit(4, 2, |d| fake(d, b"w4")).unwrap().unwrap();
        std::fs::write(run.metrics_path(), "4\n").unwrap();
        remote.publish(&run, 4, 2).unwrap();
        assert_eq!(std::fs::read(store.path().join("step-000004/weights.safetensors")).unwrap(), b"w4");

        // A complete step 4 with other weights is another run's: refused, latest stays.
        run.commit(4, 2, |d| fake(d, b"other")).unwrap().unwrap();
        let e = remote.publish(&run, 4, 2).unwrap_err();
        assert!(matches!(e, RemoteError::Conflict { .. }), "{e}");

        // A fresh staging folder resumes from the store.
        drop(run);
        let stage2 = tempfile::tempdir().unwrap();
        let run2 = RunDir::open(stage2.path(), "r").unwrap();
        assert_eq!(remote.restore_into(&run2).unwrap().as_deref(), Some("step-000004"));
        assert_eq!(run2.latest().unwrap().unwrap(), stage2.path().join("r/step-000004"));
        assert_eq!(std::fs::read_to_string(run2.metrics_path()).unwrap(), "4\n");

        let out = tempfile::tempdir().unwrap();
        let got = fetch_checkpoint(&LocalDir::new(store.path()), out.path()).unwrap();
        assert_eq!(got, "step-000004");
        assert_eq!(std::fs::read(out.path().join("weights.safetensors")).unwrap(), b"w4");
        let e = fetch_checkpoint(&LocalDir::new(out.path().join("nothing").as_path()), out.path()).unwrap_err();
        assert!(matches!(e, RemoteError::NotACheckpoint { .. }), "{e}");
    }
}

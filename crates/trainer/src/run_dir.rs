//! A run's folder, `checkpoints/<run>/` (DESIGN: Checkpoint): `step-NNNNNN/` checkpoints written
//! under a temporary name and renamed, a `latest` file naming the newest complete one, an
//! optional `best`, the metrics log and the loss-curve PNG. A lock file keeps a second trainer
//! out of the same run.

use std::fs::File;
use std::path::{Path, PathBuf};

pub use lodestar_checkpoint::{BEST, LATEST, parse_step_name, step_name};
use lodestar_checkpoint::{LayoutError, Pointer, is_checkpoint, read_pointer};

const INCOMPLETE: &str = ".incomplete-";

#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("run name {0:?}: expected letters, digits, - _ . (a plain folder name)")]
    BadName(String),
    #[error("{path}: another lodestar process holds this run (lock {lock}); wait for it or choose another --run")]
    Locked { path: PathBuf, lock: PathBuf },
    /// A pointer that cannot be read, or names no complete checkpoint of the run.
    #[error(transparent)]
    Layout(#[from] LayoutError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError + '_ {
    move |source| RunDirError::Io { path: path.to_owned(), source }
}

/// A run folder, locked for this process while the value lives.
#[derive(Debug)]
pub struct RunDir {
    root: PathBuf,
    _lock: File,
}

impl RunDir {
    /// Creates (if needed) and locks `checkpoints/<run>`, and clears checkpoints a killed
    /// process left half-written.
    pub fn open(checkpoints: &Path, run: &str) -> Result<Self, RunDirError> {
        if run.is_empty()
            || run.starts_with('.')
            || !run.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        {
            return Err(RunDirError::BadName(run.to_owned()));
        }
        let root = checkpoints.join(run);
        std::fs::create_dir_all(&root).map_err(io(&root))?;
        let lock_path = root.join(".lock");
        let lock = File::options().create(true).truncate(false).write(true).open(&lock_path).map_err(io(&lock_path))?;
        match lock.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                return Err(RunDirError::Locked { path: root, lock: lock_path });
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(RunDirError::Io { path: lock_path, source: e }),
        }
        let dir = Self { root, _lock: lock };
        for entry in std::fs::read_dir(&dir.root).map_err(io(&dir.root))? {
            let entry = entry.map_err(io(&dir.root))?;
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if name.starts_with(INCOMPLETE) {
                let p = entry.path();
                std::fs::remove_dir_all(&p).map_err(io(&p))?;
            } else if name.starts_with(".tmp-") && stale(&entry) {
                // An atomic_write a kill interrupted (`latest`, `best`, plots). Such a file lives
                // for milliseconds; one ten minutes old belongs to no live writer.
                let p = entry.path();
                std::fs::remove_file(&p).map_err(io(&p))?;
            }
        }
        Ok(dir)
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn metrics_path(&self) -> PathBuf {
        self.root.join("metrics.jsonl")
    }

    /// The checkpoint `latest` names, if any; it must exist and hold `meta.json`.
    pub fn latest(&self) -> Result<Option<PathBuf>, RunDirError> {
        Ok(read_pointer(&self.root, Pointer::Latest)?)
    }

    /// The checkpoint `best` names, if any.
    pub fn best(&self) -> Result<Option<PathBuf>, RunDirError> {
        Ok(read_pointer(&self.root, Pointer::Best)?)
    }

    /// Points `best` at a checkpoint of this run.
    pub fn set_best(&self, checkpoint: &Path) -> Result<(), RunDirError> {
        let name = checkpoint.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let path = self.root.join(BEST);
        lodestar_world::atomic_write(&path, format!("{name}\n").as_bytes()).map_err(io(&path))
    }

    /// Complete checkpoints, by step.
    pub fn checkpoints(&self) -> Result<Vec<(u64, PathBuf)>, RunDirError> {
        let mut out = Vec::new();
        for entry in std::fs::read_dir(&self.root).map_err(io(&self.root))? {
            let entry = entry.map_err(io(&self.root))?;
            if let Some(step) = parse_step_name(&entry.file_name().to_string_lossy())
                && is_checkpoint(&entry.path())
            {
                out.push((step, entry.path()));
            }
        }
        out.sort();
        Ok(out)
    }

    /// Writes checkpoint `step`: `write` fills a temporary folder, which is synced and renamed
    /// to `step-NNNNNN`; then `latest` is pointed at it and old checkpoints beyond `keep` (never
    /// `best`) are removed. A failure leaves `latest` and every earlier checkpoint as they were.
    pub fn commit(
        &self,
        step: u64,
        keep: usize,
        write: impl FnOnce(&Path) -> Result<(), String>,
    ) -> Result<Result<PathBuf, String>, RunDirError> {
        let name = step_name(step);
        let tmp = self.root.join(format!("{INCOMPLETE}{name}"));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
        }
        std::fs::create_dir(&tmp).map_err(io(&tmp))?;
        if let Err(message) = write(&tmp) {
            let _ = std::fs::remove_dir_all(&tmp);
            return Ok(Err(message));
        }
        for entry in std::fs::read_dir(&tmp).map_err(io(&tmp))? {
            let p = entry.map_err(io(&tmp))?.path();
            File::open(&p).and_then(|f| f.sync_all()).map_err(io(&p))?;
        }
        // The folder's own entries too, before it is renamed into place.
        File::open(&tmp).and_then(|d| d.sync_all()).map_err(io(&tmp))?;
        let fin = self.root.join(&name);
        if fin.exists() {
            // A checkpoint of this step exists: from a run killed before `latest` moved, or the
            // very one `latest` names (a warm start reaching its own step). Deleting it first
            // would leave `latest` naming nothing if the process died before the rename, so the
            // two folders are swapped in one step and the old one is deleted afterwards.
            fault_point("commit-before-swap", step);
            swap_dirs(&tmp, &fin).map_err(io(&fin))?;
            File::open(&self.root).and_then(|d| d.sync_all()).map_err(io(&self.root))?;
            fault_point("commit-after-swap", step);
            std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
        } else {
            std::fs::rename(&tmp, &fin).map_err(io(&fin))?;
        }
        File::open(&self.root).and_then(|d| d.sync_all()).map_err(io(&self.root))?;
        let latest = self.root.join(LATEST);
        lodestar_world::atomic_write(&latest, format!("{name}\n").as_bytes()).map_err(io(&latest))?;
        self.prune(keep)?;
        Ok(Ok(fin))
    }

    /// Keeps the newest `keep` checkpoints, `latest` and `best`.
    pub fn prune(&self, keep: usize) -> Result<(), RunDirError> {
        let protected: Vec<PathBuf> =
            [self.latest().ok().flatten(), self.best().ok().flatten()].into_iter().flatten().collect();
        let all = self.checkpoints()?;
        let cut = all.len().saturating_sub(keep);
        for (_, path) in &all[..cut] {
            if !protected.contains(path) {
                std::fs::remove_dir_all(path).map_err(io(path))?;
            }
        }
        Ok(())
    }
}

/// Untouched for ten minutes.
fn stale(entry: &std::fs::DirEntry) -> bool {
    entry
        .metadata()
        .and_then(|m| m.modified())
        .is_ok_and(|t| t.elapsed().is_ok_and(|age| age > std::time::Duration::from_secs(600)))
}

/// Exchanges two folders atomically (`renameat2(RENAME_EXCHANGE)`): at every instant each name
/// holds one whole folder. Elsewhere than Linux/glibc, the old folder is moved aside first, so a
/// crash can leave `b` missing with its old contents at `a`.
fn swap_dirs(a: &Path, b: &Path) -> std::io::Result<()> {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        use nix::fcntl::{AT_FDCWD, RenameFlags, renameat2};
        match renameat2(AT_FDCWD, a, AT_FDCWD, b, RenameFlags::RENAME_EXCHANGE) {
            Ok(()) => return Ok(()),
            // A filesystem without the flag: fall through to the two renames.
            Err(nix::errno::Errno::EINVAL | nix::errno::Errno::ENOSYS) => {}
            Err(e) => return Err(e.into()),
        }
    }
    let aside = a.with_extension("old");
    std::fs::rename(b, &aside)?;
    std::fs::rename(a, b)?;
    std::fs::rename(&aside, a)
}

/// Test hook: `LODESTAR_FAULT=abort-in-<point>@<step>` aborts the process there, as a SIGKILL
/// would (the trainer's checkpoint and this folder's swap share it). Only in this crate's unit
/// tests and builds with the `fault-injection` feature: a release binary has no such switch.
#[cfg(any(test, feature = "fault-injection"))]
pub(crate) fn fault_point(point: &str, step: u64) {
    if std::env::var("LODESTAR_FAULT").ok().as_deref() == Some(&format!("abort-in-{point}@{step}")) {
        std::process::abort();
    }
}

#[cfg(not(any(test, feature = "fault-injection")))]
#[inline(always)]
pub(crate) fn fault_point(_point: &str, _step: u64) {}

impl lodestar_world::Classify for RunDirError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        match self {
            Self::BadName(_) => lodestar_world::ErrorKind::BadInput,
            Self::Layout(e) => e.kind(),
            Self::Io { .. } | Self::Locked { .. } => lodestar_world::ErrorKind::Failed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fake(dir: &Path) -> Result<(), String> {
        std::fs::write(dir.join(lodestar_checkpoint::META), b"{}").map_err(|e| e.to_string())
    }

    #[test]
    fn commit_points_latest_prunes_and_keeps_best() {
        let t = tempfile::tempdir().unwrap();
        let run = RunDir::open(t.path(), "r").unwrap();
        assert!(run.latest().unwrap().is_none());
        let first = run.commit(1, 2, fake).unwrap().unwrap();
        run.set_best(&first).unwrap();
        for s in 2..=4 {
            run.commit(s, 2, fake).unwrap().unwrap();
        }
        let steps: Vec<u64> = run.checkpoints().unwrap().iter().map(|c| c.0).collect();
        assert_eq!(steps, vec![1, 3, 4]);
        assert_eq!(run.latest().unwrap().unwrap(), t.path().join("r/step-000004"));
        let failed = run.commit(5, 2, |_| Err("disk full".into())).unwrap();
        assert_eq!(failed.unwrap_err(), "disk full");
        assert_eq!(run.latest().unwrap().unwrap(), t.path().join("r/step-000004"));
        assert!(!t.path().join("r/.incomplete-step-000005").exists());
    }

    /// A checkpoint of two files with the same contents.
    fn two_files(dir: &Path, contents: &[u8]) -> Result<(), String> {
        [lodestar_checkpoint::META, "weights"]
            .iter()
            .try_for_each(|f| std::fs::write(dir.join(f), contents))
            .map_err(|e| e.to_string())
    }

    /// Run in a child process by the test below (with `LODESTAR_FAULT` set): commits step 1
    /// again over the one `latest` names.
    #[test]
    #[ignore = "a helper process of a_kill_while_replacing_the_latest_checkpoint_keeps_it_whole"]
    fn replace_step_one() {
        let root = PathBuf::from(std::env::var("LODESTAR_TEST_ROOT").unwrap());
        let run = RunDir::open(&root, "r").unwrap();
        run.commit(1, 3, |d| two_files(d, b"new")).unwrap().unwrap();
    }

    #[test]
    fn a_kill_while_replacing_the_latest_checkpoint_keeps_it_whole() {
        for (fault, want) in
            [("abort-in-commit-before-swap@1", "old"), ("abort-in-commit-after-swap@1", "new"), ("none", "new")]
        {
            let t = tempfile::tempdir().unwrap();
            {
                let run = RunDir::open(t.path(), "r").unwrap();
                run.commit(1, 3, |d| two_files(d, b"old")).unwrap().unwrap();
            }
            let child = std::process::Command::new(std::env::current_exe().unwrap())
                .args(["--exact", "run_dir::tests::replace_step_one", "--ignored", "--test-threads", "1"])
                .env("LODESTAR_FAULT", fault)
                .env("LODESTAR_TEST_ROOT", t.path())
                .output()
                .unwrap();
            assert_eq!(child.status.success(), fault == "none", "{fault}: {}", String::from_utf8_lossy(&child.stderr));
            // Whatever the moment of the kill, `latest` names a whole checkpoint, and reopening
            // clears the leftover folder.
            let run = RunDir::open(t.path(), "r").unwrap();
            let latest = run.latest().unwrap().expect("latest still names a checkpoint");
            for f in [lodestar_checkpoint::META, "weights"] {
                assert_eq!(std::fs::read(latest.join(f)).unwrap(), want.as_bytes(), "{fault}: {f}");
            }
            let left: Vec<_> = std::fs::read_dir(run.root())
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(INCOMPLETE))
                .collect();
            assert!(left.is_empty(), "{fault}: {left:?}");
        }
    }

    #[test]
    fn stale_temporary_files_go_when_the_run_opens_fresh_ones_stay() {
        let t = tempfile::tempdir().unwrap();
        let root = t.path().join("r");
        std::fs::create_dir_all(&root).unwrap();
        let (old, fresh) = (root.join(".tmp-old"), root.join(".tmp-fresh"));
        std::fs::write(&old, b"x").unwrap();
        std::fs::write(&fresh, b"x").unwrap();
        let hour_ago = std::time::SystemTime::now() - std::time::Duration::from_secs(3600);
        File::options().write(true).open(&old).unwrap().set_modified(hour_ago).unwrap();
        let _run = RunDir::open(t.path(), "r").unwrap();
        assert!(!old.exists() && fresh.exists());
    }

    #[test]
    fn a_second_process_is_refused_and_names_are_checked() {
        let t = tempfile::tempdir().unwrap();
        let _run = RunDir::open(t.path(), "r").unwrap();
        let e = RunDir::open(t.path(), "r").unwrap_err().to_string();
        assert!(e.contains("another lodestar process"), "{e}");
        assert!(RunDir::open(t.path(), "../x").is_err());
        assert_eq!(parse_step_name("step-000120"), Some(120));
        assert_eq!(parse_step_name("step-12"), None);
    }
}

//! Where a dataset's files live. The manifest and verification work on this trait, so the same
//! code checks a local folder or an object store (the object-store implementation lives in the
//! pipeline crate, which owns network I/O).

use std::path::{Path, PathBuf};

/// A flat folder of dataset files (shards and `manifest.json`).
pub trait DatasetStore {
    /// Where `name` lives, for messages: a path or a URL (never with credentials).
    fn locate(&self, name: &str) -> String;
    /// Names of the files in the dataset folder.
    fn names(&self) -> std::io::Result<Vec<String>>;
    /// A file's bytes, `Ok(None)` when it does not exist.
    fn read(&self, name: &str) -> std::io::Result<Option<Vec<u8>>>;
    /// Writes a file whole, replacing any old one atomically.
    fn write(&self, name: &str, bytes: &[u8]) -> std::io::Result<()>;
}

/// A dataset in a local folder.
#[derive(Debug, Clone)]
pub struct LocalDir(pub PathBuf);

impl LocalDir {
    pub fn new(dir: &Path) -> Self {
        Self(dir.to_owned())
    }
}

impl DatasetStore for LocalDir {
    fn locate(&self, name: &str) -> String {
        self.0.join(name).display().to_string()
    }

    fn names(&self) -> std::io::Result<Vec<String>> {
        let mut out = Vec::new();
        for e in std::fs::read_dir(&self.0)? {
            if let Some(n) = e?.file_name().to_str() {
                out.push(n.to_owned());
            }
        }
        out.sort();
        Ok(out)
    }

    fn read(&self, name: &str) -> std::io::Result<Option<Vec<u8>>> {
        match std::fs::read(self.0.join(name)) {
            Ok(b) => Ok(Some(b)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e),
        }
    }

    fn write(&self, name: &str, bytes: &[u8]) -> std::io::Result<()> {
        lodestar_world::atomic_write(&self.0.join(name), bytes)
    }
}

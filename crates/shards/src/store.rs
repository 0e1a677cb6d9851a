//! Where a dataset's (or a run's) files live. The manifest, verification and the trainer's
//! checkpoint mirror work on this trait, so the same code serves a local folder or an object
//! store (the object-store implementation lives in `lodestar-store`, which owns network I/O).
//!
//! Names are relative to the store's root and may hold `/` (`step-000010/meta.json`).

use std::path::{Path, PathBuf};

/// The result of a create-only write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Created {
    Created,
    /// Something already exists under the name; nothing was written.
    AlreadyExists,
}

/// A folder of files: a dataset's shards and `manifest.json`, or a run's checkpoints. Shared by
/// the threads that fetch and check shards, so `Send + Sync`.
pub trait DatasetStore: Send + Sync {
    /// Where `name` lives, for messages: a path or a URL (never with credentials).
    fn locate(&self, name: &str) -> String;
    /// Names of the files directly in the root folder.
    fn names(&self) -> std::io::Result<Vec<String>>;
    /// A file's bytes, `Ok(None)` when it does not exist.
    fn read(&self, name: &str) -> std::io::Result<Option<Vec<u8>>>;
    /// Several files' bytes, in order. An object store overlaps the requests (a manifest job
    /// reading every shard would otherwise wait for each round trip in turn); a folder reads
    /// them one by one.
    fn read_many(&self, names: &[String]) -> Vec<std::io::Result<Option<Vec<u8>>>> {
        names.iter().map(|n| self.read(n)).collect()
    }
    /// Writes a file whole, replacing any old one atomically.
    fn write(&self, name: &str, bytes: &[u8]) -> std::io::Result<()>;
    /// Writes a file whole only if nothing exists under `name`: of two writers, exactly one wins.
    fn put_create(&self, name: &str, bytes: &[u8]) -> std::io::Result<Created>;
    /// Every file under `folder` (all depths), as names from the root, sorted.
    fn list(&self, folder: &str) -> std::io::Result<Vec<String>>;
    /// Removes a file; one that does not exist is not an error.
    fn delete(&self, name: &str) -> std::io::Result<()>;
}

/// A dataset in a local folder.
#[derive(Debug, Clone)]
pub struct LocalDir(pub PathBuf);

impl LocalDir {
    pub fn new(dir: &Path) -> Self {
        Self(dir.to_owned())
    }

    fn dir_of(&self, path: &Path) -> std::io::Result<()> {
        match path.parent() {
            Some(d) if d != self.0 => std::fs::create_dir_all(d),
            _ => Ok(()),
        }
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
        let path = self.0.join(name);
        self.dir_of(&path)?;
        lodestar_world::atomic_write(&path, bytes)
    }

    fn put_create(&self, name: &str, bytes: &[u8]) -> std::io::Result<Created> {
        use std::io::Write;
        let path = self.0.join(name);
        self.dir_of(&path)?;
        let dir = path.parent().unwrap_or(&self.0);
        let mut tmp = tempfile::Builder::new()
            .prefix(".tmp-")
            .permissions(lodestar_world::io::umask_default())
            .tempfile_in(dir)?;
        tmp.write_all(bytes)?;
        tmp.as_file().sync_all()?;
        match tmp.persist_noclobber(&path) {
            Ok(_) => {
                std::fs::File::open(dir)?.sync_all()?;
                Ok(Created::Created)
            }
            Err(e) if e.error.kind() == std::io::ErrorKind::AlreadyExists => Ok(Created::AlreadyExists),
            Err(e) => Err(e.error),
        }
    }

    fn list(&self, folder: &str) -> std::io::Result<Vec<String>> {
        fn walk(root: &Path, dir: &Path, out: &mut Vec<String>) -> std::io::Result<()> {
            let entries = match std::fs::read_dir(dir) {
                Ok(e) => e,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
                Err(e) => return Err(e),
            };
            for e in entries {
                let e = e?;
                let name = e.file_name();
                // Temporary files of an unfinished write are not files of the store.
                if name.to_string_lossy().starts_with(".tmp-") {
                    continue;
                }
                if e.file_type()?.is_dir() {
                    walk(root, &e.path(), out)?;
                } else if let Ok(rel) = e.path().strip_prefix(root) {
                    out.push(rel.to_string_lossy().into_owned());
                }
            }
            Ok(())
        }
        let mut out = Vec::new();
        walk(&self.0, &self.0.join(folder), &mut out)?;
        out.sort();
        Ok(out)
    }

    fn delete(&self, name: &str) -> std::io::Result<()> {
        match std::fs::remove_file(self.0.join(name)) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nested_names_create_only_list_and_delete() {
        let t = tempfile::tempdir().unwrap();
        let s = LocalDir::new(t.path());
        assert_eq!(s.put_create("a/b.bin", b"one").unwrap(), Created::Created);
        assert_eq!(s.put_create("a/b.bin", b"two").unwrap(), Created::AlreadyExists);
        assert_eq!(s.read("a/b.bin").unwrap().unwrap(), b"one");
        s.write("top", b"x").unwrap();
        assert_eq!(s.list("").unwrap(), vec!["a/b.bin".to_owned(), "top".to_owned()]);
        assert_eq!(s.list("a").unwrap(), vec!["a/b.bin".to_owned()]);
        assert!(s.list("missing").unwrap().is_empty());
        s.delete("a/b.bin").unwrap();
        s.delete("a/b.bin").unwrap();
        assert!(s.read("a/b.bin").unwrap().is_none());
    }
}

//! The dataset manifest (`manifest.json`) and whole-dataset verification.

use crate::error::ShardError;
use crate::reader::{ShardReader, ShardStats};
use crate::store::{DatasetStore, LocalDir};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const MANIFEST_FILE: &str = "manifest.json";
/// Bounds on untrusted manifests, checked before anything is allocated from them.
pub const MAX_MANIFEST_BYTES: u64 = 64 * 1024 * 1024;
pub const MAX_SHARDS: u32 = 1_000_000;
/// Most samples one shard may declare (a default shard holds about 150; a million is gigabytes).
/// Readers size per-shard buffers by the declared count, so it is bounded before they allocate.
pub const MAX_SHARD_SAMPLES: u64 = 1_000_000;

/// One shard's entry.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifestShard {
    pub file: String,
    pub index: u32,
    pub samples: u64,
    pub bytes: u64,
    pub sha256: String,
}

/// What a dataset holds: its config and every shard with its size and hash.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format_version: u32,
    pub dataset_id: String,
    pub dataset_seed: u64,
    pub num_shards: u32,
    pub config_hash: String,
    /// The generation config, as the shards recorded it.
    pub config: serde_json::Value,
    pub total_samples: u64,
    pub shards: Vec<ManifestShard>,
}

#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    #[error("{location}: {source}")]
    Io { location: String, source: std::io::Error },
    #[error("{location}: {message}")]
    Invalid { location: String, message: String },
    #[error("{dir}: dataset incomplete: shards {missing:?} of {num_shards} are missing or not committed")]
    Incomplete { dir: String, num_shards: u32, missing: Vec<u32> },
    #[error("{dir}: no committed shard (shard-NNNNN.mcap) found")]
    Empty { dir: String },
    #[error("{shard}: `{field}` is {found}, but other shards of the dataset have {expected}")]
    Inconsistent { shard: String, field: &'static str, found: String, expected: String },
    #[error(transparent)]
    Shard(#[from] ShardError),
}

/// `shard-NNNNN.mcap` for an index.
pub fn shard_file_name(index: u32) -> String {
    format!("shard-{index:05}.mcap")
}

/// The index of a plain shard file name, or `None` for anything else (separators, `..`, other
/// names): manifest entries are untrusted.
pub fn parse_shard_file_name(name: &str) -> Option<u32> {
    let digits = name.strip_prefix("shard-")?.strip_suffix(".mcap")?;
    (digits.len() >= 5 && digits.bytes().all(|b| b.is_ascii_digit())).then(|| digits.parse().ok()).flatten()
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Committed shard files in a folder, by index (temporary files and other names are ignored).
pub fn list_shards(dir: &Path) -> Result<BTreeMap<u32, PathBuf>, ManifestError> {
    Ok(shard_names(&LocalDir::new(dir))?.into_iter().map(|(i, n)| (i, dir.join(n))).collect())
}

/// Committed shard names in a store, by index.
pub fn shard_names(store: &dyn DatasetStore) -> Result<BTreeMap<u32, String>, ManifestError> {
    let names = store.names().map_err(|source| ManifestError::Io { location: store.locate(""), source })?;
    Ok(names.into_iter().filter_map(|n| parse_shard_file_name(&n).map(|i| (i, n))).collect())
}

/// Shards fetched per batch: at least as many as an object store keeps in flight, and two per
/// thread so every core has work; at most 32, so the two batches held at once stay small.
fn batch_size() -> usize {
    (2 * rayon::current_num_threads()).clamp(8, 32)
}

/// Opens a fetched shard (its footer and metadata).
fn open_fetched(
    store: &dyn DatasetStore,
    name: &str,
    got: std::io::Result<Option<Vec<u8>>>,
) -> Result<Option<ShardReader>, ManifestError> {
    let location = store.locate(name);
    match got {
        Ok(Some(bytes)) => Ok(Some(ShardReader::from_bytes(location, bytes)?)),
        Ok(None) => Ok(None),
        Err(source) => Err(ManifestError::Io { location, source }),
    }
}

/// Runs `work` on every shard of `names` and hands the results to `consume` in list order.
///
/// The shards are fetched a batch at a time ([`DatasetStore::read_many`]: an object store keeps
/// several requests in flight), the next batch's requests overlap this batch's work, and the
/// work (hashing, decoding) runs on the rayon pool: a manifest job is bound by neither one
/// request at a time nor one core. `consume` stops the walk with its first error.
fn for_each_shard<T: Send, E>(
    store: &dyn DatasetStore,
    names: &[String],
    work: impl Fn(&str, Result<Option<ShardReader>, ManifestError>) -> T + Sync,
    mut consume: impl FnMut(&str, T) -> Result<(), E>,
) -> Result<(), E> {
    use rayon::prelude::*;
    let batches: Vec<&[String]> = names.chunks(batch_size()).collect();
    let mut fetched = batches.first().map(|b| store.read_many(b));
    for (i, batch) in batches.iter().enumerate() {
        let got = fetched.take().expect("each batch is fetched before its turn");
        let (next, results) = rayon::join(
            || batches.get(i + 1).map(|b| store.read_many(b)),
            || {
                batch
                    .par_iter()
                    .zip(got)
                    .map(|(name, got)| work(name, open_fetched(store, name, got)))
                    .collect::<Vec<T>>()
            },
        );
        fetched = next;
        for (name, result) in batch.iter().zip(results) {
            consume(name, result)?;
        }
    }
    Ok(())
}

/// What the manifest records of one shard, computed on the pool.
struct Summary {
    meta: crate::reader::ShardMeta,
    bytes: u64,
    sha256: String,
}

impl Manifest {
    /// Builds the manifest from the committed shards in `dir`: every shard of the dataset must
    /// be there and agree on the dataset's identity and config. Building twice gives the same
    /// manifest.
    pub fn build(dir: &Path) -> Result<Self, ManifestError> {
        Self::build_in(&LocalDir::new(dir))
    }

    /// [`Manifest::build`] over any store.
    pub fn build_in(store: &dyn DatasetStore) -> Result<Self, ManifestError> {
        let files = shard_names(store)?;
        let mut shards = Vec::with_capacity(files.len());
        let mut first: Option<crate::reader::ShardMeta> = None;
        let index_of: BTreeMap<&str, u32> = files.iter().map(|(&i, f)| (f.as_str(), i)).collect();
        let names: Vec<String> = files.values().cloned().collect();
        let summarise = |_: &str, opened: Result<Option<ShardReader>, ManifestError>| {
            opened.map(|reader| {
                reader.map(|r| Summary {
                    meta: r.meta().clone(),
                    bytes: r.bytes().len() as u64,
                    sha256: sha256_hex(r.bytes()),
                })
            })
        };
        for_each_shard(store, &names, summarise, |file, summary| {
            let index = index_of[file];
            let name = store.locate(file);
            let Some(summary) = summary? else { return Ok(()) };
            let meta = summary.meta;
            if meta.shard_index != index {
                return Err(ManifestError::Inconsistent {
                    shard: name,
                    field: "shard_index",
                    found: meta.shard_index.to_string(),
                    expected: index.to_string(),
                });
            }
            if let Some(f) = &first {
                let check = |field: &'static str, found: String, expected: String| {
                    if found == expected {
                        Ok(())
                    } else {
                        Err(ManifestError::Inconsistent { shard: name.clone(), field, found, expected })
                    }
                };
                check("dataset_id", meta.dataset_id.clone(), f.dataset_id.clone())?;
                check("config_hash", meta.config_hash.clone(), f.config_hash.clone())?;
                check("num_shards", meta.num_shards.to_string(), f.num_shards.to_string())?;
                check("dataset_seed", meta.dataset_seed.to_string(), f.dataset_seed.to_string())?;
            }
            shards.push(ManifestShard {
                file: shard_file_name(index),
                index,
                samples: meta.sample_count,
                bytes: summary.bytes,
                sha256: summary.sha256,
            });
            first.get_or_insert(meta);
            Ok(())
        })?;
        let first = first.ok_or_else(|| ManifestError::Empty { dir: store.locate("") })?;
        let missing: Vec<u32> = (0..first.num_shards).filter(|i| !files.contains_key(i)).collect();
        let extra: Vec<u32> = files.keys().copied().filter(|&i| i >= first.num_shards).collect();
        if let Some(&i) = extra.first() {
            return Err(ManifestError::Inconsistent {
                shard: store.locate(&files[&i]),
                field: "shard_index",
                found: i.to_string(),
                expected: format!("below num_shards {}", first.num_shards),
            });
        }
        if !missing.is_empty() {
            return Err(ManifestError::Incomplete { dir: store.locate(""), num_shards: first.num_shards, missing });
        }
        let config = serde_json::from_str(&first.config_json).map_err(|e| ManifestError::Invalid {
            location: store.locate(&files[&0]),
            message: format!("metadata `config` is not JSON: {e}"),
        })?;
        Ok(Self {
            format_version: crate::FORMAT_VERSION,
            dataset_id: first.dataset_id,
            dataset_seed: first.dataset_seed,
            num_shards: first.num_shards,
            config_hash: first.config_hash,
            config,
            total_samples: shards.iter().map(|s| s.samples).sum(),
            shards,
        })
    }

    /// Writes `dir/manifest.json` atomically.
    pub fn write(&self, dir: &Path) -> Result<PathBuf, ManifestError> {
        self.write_to(&LocalDir::new(dir))?;
        Ok(dir.join(MANIFEST_FILE))
    }

    /// Writes `manifest.json` into a store (whole or not at all).
    pub fn write_to(&self, store: &dyn DatasetStore) -> Result<String, ManifestError> {
        let mut json = serde_json::to_string_pretty(self).expect("manifest serialises");
        json.push('\n');
        let location = store.locate(MANIFEST_FILE);
        let io = |source| ManifestError::Io { location: location.clone(), source };
        // An identical manifest stays as it is: a rerun of the manifest job changes nothing.
        if store.read(MANIFEST_FILE).map_err(io)?.as_deref() != Some(json.as_bytes()) {
            store.write(MANIFEST_FILE, json.as_bytes()).map_err(io)?;
        }
        Ok(location)
    }

    /// Reads and validates `dir/manifest.json` (untrusted: names, counts and sizes are checked).
    pub fn load(dir: &Path) -> Result<Self, ManifestError> {
        let path = dir.join(MANIFEST_FILE);
        let location = path.display().to_string();
        let len =
            std::fs::metadata(&path).map_err(|source| ManifestError::Io { location: location.clone(), source })?.len();
        if len > MAX_MANIFEST_BYTES {
            return Err(ManifestError::Invalid { location, message: format!("{len} bytes is over the limit") });
        }
        Self::load_from(&LocalDir::new(dir))
    }

    /// [`Manifest::load`] from any store.
    pub fn load_from(store: &dyn DatasetStore) -> Result<Self, ManifestError> {
        let location = store.locate(MANIFEST_FILE);
        let bytes = store
            .read(MANIFEST_FILE)
            .map_err(|source| ManifestError::Io { location: location.clone(), source })?
            .ok_or_else(|| ManifestError::Invalid { location: location.clone(), message: "no manifest.json".into() })?;
        if bytes.len() as u64 > MAX_MANIFEST_BYTES {
            return Err(ManifestError::Invalid {
                location,
                message: format!("{} bytes is over the limit", bytes.len()),
            });
        }
        Self::from_json(&bytes, Path::new(&location))
    }

    /// Parses and validates manifest JSON; `path` is used in errors.
    pub fn from_json(bytes: &[u8], path: &Path) -> Result<Self, ManifestError> {
        let invalid = |message: String| ManifestError::Invalid { location: path.display().to_string(), message };
        let m: Manifest = serde_json::from_slice(bytes).map_err(|e| invalid(e.to_string()))?;
        if m.format_version != crate::FORMAT_VERSION {
            return Err(invalid(format!(
                "format_version {} (this reader knows {})",
                m.format_version,
                crate::FORMAT_VERSION
            )));
        }
        if m.num_shards > MAX_SHARDS || m.shards.len() != m.num_shards as usize {
            return Err(invalid(format!("num_shards {} but {} shard entries", m.num_shards, m.shards.len())));
        }
        for (i, s) in m.shards.iter().enumerate() {
            if parse_shard_file_name(&s.file) != Some(s.index) || s.index != i as u32 {
                return Err(invalid(format!("shards[{i}].file {:?}: expected shard-{i:05}.mcap", s.file)));
            }
            if s.sha256.len() != 64 || !s.sha256.bytes().all(|b| b.is_ascii_hexdigit()) {
                return Err(invalid(format!("shards[{i}].sha256 is not a SHA-256 hex digest")));
            }
            if s.samples > MAX_SHARD_SAMPLES {
                return Err(invalid(format!(
                    "shards[{i}].samples {}: expected at most {MAX_SHARD_SAMPLES}",
                    s.samples
                )));
            }
        }
        // Bounded by the two checks above, so the sum cannot wrap.
        if m.shards.iter().map(|s| s.samples).sum::<u64>() != m.total_samples {
            return Err(invalid("total_samples is not the sum of the shards' samples".into()));
        }
        Ok(m)
    }
}

/// One shard's verification.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShardReport {
    pub file: String,
    pub problems: Vec<String>,
    pub stats: Option<ShardStats>,
}

/// A dataset's verification: every shard, and problems of the dataset as a whole.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct DatasetReport {
    pub shards: Vec<ShardReport>,
    pub problems: Vec<String>,
}

impl DatasetReport {
    pub fn ok(&self) -> bool {
        self.problems.is_empty() && self.shards.iter().all(|s| s.problems.is_empty())
    }

    pub fn bad_shards(&self) -> impl Iterator<Item = &ShardReport> {
        self.shards.iter().filter(|s| !s.problems.is_empty())
    }
}

/// Verifies a dataset folder against its manifest: each shard's footer, chunk CRCs, sample count,
/// size, hash and config; shards listed but absent; shard files present but not listed. Every
/// problem of every shard is reported, not just the first.
pub fn verify_dataset(dir: &Path) -> DatasetReport {
    verify_store(&LocalDir::new(dir))
}

/// [`verify_dataset`] over any store.
pub fn verify_store(store: &dyn DatasetStore) -> DatasetReport {
    let mut report = DatasetReport::default();
    let manifest = match Manifest::load_from(store) {
        Ok(m) => Some(m),
        Err(e) => {
            report.problems.push(e.to_string());
            None
        }
    };
    let files = match shard_names(store) {
        Ok(f) => f,
        Err(e) => {
            report.problems.push(e.to_string());
            return report;
        }
    };
    let listed: BTreeMap<u32, &ManifestShard> =
        manifest.iter().flat_map(|m| m.shards.iter().map(|s| (s.index, s))).collect();
    let indices: std::collections::BTreeSet<u32> = files.keys().chain(listed.keys()).copied().collect();
    // Shards listed in the manifest but missing from the store need no fetch.
    for &index in indices.iter().filter(|i| !files.contains_key(i)) {
        let file = shard_file_name(index);
        let problems = vec![format!("{file}: listed in the manifest but missing")];
        report.shards.push(ShardReport { file, problems, stats: None });
    }
    let index_of: BTreeMap<&str, u32> = files.iter().map(|(&i, f)| (f.as_str(), i)).collect();
    let names: Vec<String> = files.values().cloned().collect();
    let check = |name: &str, opened: Result<Option<ShardReader>, ManifestError>| {
        let index = index_of[name];
        let file = shard_file_name(index);
        let entry = listed.get(&index);
        let mut problems = Vec::new();
        let mut stats = None;
        if entry.is_none() && manifest.is_some() {
            problems.push(format!("{file}: present but not listed in the manifest"));
        }
        match opened {
            Err(e) => problems.push(e.to_string()),
            Ok(None) => problems.push(format!("{file}: listed by the store but not readable")),
            Ok(Some(reader)) => {
                if let Some(entry) = entry {
                    let bytes = reader.bytes().len() as u64;
                    if bytes != entry.bytes {
                        problems.push(format!("{file}: {bytes} bytes, manifest says {}", entry.bytes));
                    }
                    let hash = sha256_hex(reader.bytes());
                    if hash != entry.sha256 {
                        problems.push(format!("{file}: SHA-256 {hash} does not match the manifest's {}", entry.sha256));
                    }
                    if reader.meta().sample_count != entry.samples {
                        problems.push(format!(
                            "{file}: {} samples, manifest says {}",
                            reader.meta().sample_count,
                            entry.samples
                        ));
                    }
                }
                if let Some(m) = &manifest
                    && reader.meta().config_hash != m.config_hash
                {
                    problems.push(format!(
                        "{file}: made by another config (hash {}, the dataset's is {})",
                        reader.meta().config_hash,
                        m.config_hash
                    ));
                }
                match reader.verify() {
                    Ok(s) => stats = Some(s),
                    Err(e) => problems.push(e.to_string()),
                }
            }
        }
        ShardReport { file, problems, stats }
    };
    let _ = for_each_shard(store, &names, check, |_, shard| {
        report.shards.push(shard);
        Ok::<(), std::convert::Infallible>(())
    });
    report.shards.sort_by_key(|s| parse_shard_file_name(&s.file));
    report
}

impl lodestar_world::Classify for ManifestError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        use lodestar_world::ErrorKind;
        match self {
            // A dataset still being written is complete once its shards are.
            Self::Io { .. } | Self::Incomplete { .. } | Self::Empty { .. } => ErrorKind::Failed,
            Self::Invalid { .. } | Self::Inconsistent { .. } => ErrorKind::BadData,
            Self::Shard(e) => lodestar_world::Classify::kind(e),
        }
    }
}

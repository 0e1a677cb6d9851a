//! A dataset as readers see it: one or more parts (each a folder or prefix with its manifest),
//! and verified reads of their shards: size and SHA-256 against the manifest, chunk CRCs in the
//! reader, sample counts and ordinals, and bounds on what decoding may cost. The trainer's loader
//! and the evaluator read datasets through it.

use crate::{DatasetStore, Manifest, ManifestError, ManifestShard, Sample, ShardError, ShardReader};
use lodestar_world::raster::MODEL_SIZE;
use rayon::prelude::*;
use std::sync::Arc;

/// A dataset store shared between threads.
pub type SharedStore = Arc<dyn DatasetStore + Send + Sync>;

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    #[error(transparent)]
    Shard(#[from] ShardError),
    #[error("{location}: {source}")]
    Io { location: String, source: std::io::Error },
    #[error("{location}: fails verification: {message}")]
    Corrupt { location: String, message: String },
    #[error("{location}: `{field}`: {message}")]
    Invalid { location: String, field: &'static str, message: String },
}

impl lodestar_world::Classify for DatasetError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        use lodestar_world::ErrorKind;
        match self {
            // The data fails verification: reading it again will not help.
            Self::Corrupt { .. } | Self::Shard(_) => ErrorKind::BadData,
            // The dataset can never be read as asked (a bad manifest or field): do not retry.
            Self::Invalid { .. } | Self::Manifest(_) => ErrorKind::BadInput,
            Self::Io { .. } => ErrorKind::Failed,
        }
    }
}

/// One part of a dataset: a folder (or prefix) with its own manifest.
struct Part {
    store: SharedStore,
    manifest: Manifest,
    maps_per_shard: u32,
}

/// One shard of a dataset: its part and its manifest entry.
#[derive(Debug, Clone)]
pub struct ShardRef {
    pub part: usize,
    pub entry: ManifestShard,
}

/// An opened dataset: one or more parts (each a complete dataset with its manifest; a dataset
/// that grows by cycles of generation is a list of parts), and verified reads of their shards.
pub struct Dataset {
    parts: Vec<Part>,
    shards: Vec<ShardRef>,
    digest: String,
}

impl std::fmt::Debug for Dataset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dataset").field("location", &self.location()).field("digest", &self.digest).finish()
    }
}

fn open_part(store: SharedStore) -> Result<Part, DatasetError> {
    let manifest = Manifest::load_from(store.as_ref())?;
    let location = store.locate("manifest.json");
    let field = |pointer: &str| manifest.config.pointer(pointer).and_then(|v| v.as_u64());
    let maps_per_shard =
        field("/dataset/maps_per_shard").filter(|n| (1..=MAX_MAPS_PER_SHARD).contains(n)).ok_or_else(|| {
            DatasetError::Invalid {
                location: location.clone(),
                field: "config.dataset.maps_per_shard",
                message: format!(
                    "missing or out of range; expected a count of maps per shard in 1..={MAX_MAPS_PER_SHARD}"
                ),
            }
        })?;
    let maps = maps_per_shard * manifest.shards.len() as u64;
    if maps > MAX_DATASET_MAPS {
        return Err(DatasetError::Invalid {
            location,
            field: "config.dataset.maps_per_shard",
            message: format!("{maps} maps in all; a dataset part may hold at most {MAX_DATASET_MAPS}"),
        });
    }
    let region = field("/generation/region_size");
    if region != Some(MODEL_SIZE as u64) {
        return Err(DatasetError::Invalid {
            location,
            field: "config.generation.region_size",
            message: format!("is {region:?}; the model needs {MODEL_SIZE}"),
        });
    }
    Ok(Part { store, manifest, maps_per_shard: maps_per_shard as u32 })
}

/// The config's own bound on `dataset.maps_per_shard`, enforced on what a manifest says too.
pub const MAX_MAPS_PER_SHARD: u64 = 100_000;
/// Most maps of one dataset part: the split visits every map once when a run starts.
pub const MAX_DATASET_MAPS: u64 = 100_000_000;
/// Most map cells one shard may decode to (1 byte each): 2 GiB. A default shard is about 6M.
pub const MAX_SHARD_DECODED_CELLS: u64 = 1 << 31;

impl Dataset {
    /// Loads and checks the manifest (it must describe model-sized regions).
    pub fn open(store: SharedStore) -> Result<Self, DatasetError> {
        Self::open_parts(vec![store])
    }

    /// A dataset made of several parts, in this order.
    pub fn open_parts(stores: Vec<SharedStore>) -> Result<Self, DatasetError> {
        let parts: Vec<Part> = stores.into_iter().map(open_part).collect::<Result<_, _>>()?;
        let digests: Vec<String> = parts
            .iter()
            .map(|p| crate::sha256_hex(&serde_json::to_vec(&p.manifest).expect("manifest serialises")))
            .collect();
        let digest = match digests.as_slice() {
            [one] => one.clone(),
            many => crate::sha256_hex(many.join(",").as_bytes()),
        };
        let shards = parts
            .iter()
            .enumerate()
            .flat_map(|(i, p)| p.manifest.shards.iter().map(move |e| ShardRef { part: i, entry: e.clone() }))
            .collect();
        Ok(Self { parts, shards, digest })
    }

    /// Every shard of every part, in order.
    pub fn shards(&self) -> &[ShardRef] {
        &self.shards
    }

    pub fn total_samples(&self) -> u64 {
        self.parts.iter().map(|p| p.manifest.total_samples).sum()
    }

    /// The parts' dataset ids, joined by `+`.
    pub fn dataset_id(&self) -> String {
        self.parts.iter().map(|p| p.manifest.dataset_id.as_str()).collect::<Vec<_>>().join("+")
    }

    /// The manifest of part `part`.
    pub fn manifest(&self, part: usize) -> &Manifest {
        &self.parts[part].manifest
    }

    /// SHA-256 of the manifest (of the parts' manifest digests for several): names exactly this
    /// dataset (shards, sizes, hashes, config).
    pub fn digest(&self) -> &str {
        &self.digest
    }

    pub fn location(&self) -> String {
        let first = self.parts[0].store.locate("manifest.json");
        if self.parts.len() == 1 { first } else { format!("{first} (+{} parts)", self.parts.len() - 1) }
    }

    /// Where shard `i` of the dataset is stored.
    pub fn shard_location(&self, i: usize) -> String {
        let s = &self.shards[i];
        self.parts[s.part].store.locate(&s.entry.file)
    }

    pub fn maps_per_shard(&self, part: usize) -> u32 {
        self.parts[part].maps_per_shard
    }

    /// Reads shard `i` and checks it against its manifest entry: size, SHA-256, sample count.
    pub fn read_shard(&self, i: usize) -> Result<ShardReader, DatasetError> {
        let ShardRef { part, entry } = &self.shards[i];
        let store = &self.parts[*part].store;
        let location = store.locate(&entry.file);
        let bytes = store
            .read(&entry.file)
            .map_err(|source| DatasetError::Io { location: location.clone(), source })?
            .ok_or_else(|| DatasetError::Corrupt { location: location.clone(), message: "missing".into() })?;
        if bytes.len() as u64 != entry.bytes {
            return Err(DatasetError::Corrupt {
                location,
                message: format!("{} bytes, the manifest says {}", bytes.len(), entry.bytes),
            });
        }
        let sha = crate::sha256_hex(&bytes);
        if sha != entry.sha256 {
            return Err(DatasetError::Corrupt {
                location,
                message: format!("SHA-256 {sha}, the manifest says {}", entry.sha256),
            });
        }
        let reader = ShardReader::from_bytes(location.clone(), bytes)?;
        if reader.len() != entry.samples {
            return Err(DatasetError::Corrupt {
                location,
                message: format!("{} samples, the manifest says {}", reader.len(), entry.samples),
            });
        }
        Ok(reader)
    }

    /// Every sample of a shard, in ordinal order, chunks decoded in parallel (CRC-checked).
    pub fn read_samples(&self, i: usize) -> Result<Vec<Sample>, DatasetError> {
        self.map_chunks(i, Ok::<_, DatasetError>)
    }

    /// What `keep` makes of each chunk's samples, in ordinal order: chunks are decoded in
    /// parallel (CRC-checked) and each is handed to `keep` whole, so only what `keep` returns
    /// outlives its chunk. A reader that needs a little of each sample (the trainer's loader)
    /// holds that, not the decoded maps and paths. The shard is checked as [`Self::read_samples`]
    /// checks it: its count, ordinals 0..n in order and model-sized regions.
    pub fn map_chunks<T: Send, E: From<DatasetError> + Send>(
        &self,
        i: usize,
        keep: impl Fn(Vec<Sample>) -> Result<Vec<T>, E> + Sync,
    ) -> Result<Vec<T>, E> {
        let reader = self.read_shard(i)?;
        // What decoding the whole shard can cost, before any of it: samples × the largest map
        // its metadata allows (a million tiny-on-disk copies of one map would be 40 GB).
        let side = reader.max_map_side() as u64;
        let cells = self.shards[i].entry.samples.saturating_mul(side * side);
        if cells > MAX_SHARD_DECODED_CELLS {
            return Err(DatasetError::Invalid {
                location: reader.name().to_owned(),
                field: "samples",
                message: format!(
                    "{} samples of maps up to {side}² decode to {cells} cells; a shard may hold at most {MAX_SHARD_DECODED_CELLS}",
                    self.shards[i].entry.samples
                ),
            }
            .into());
        }
        let corrupt = |message: String| DatasetError::Corrupt { location: reader.name().to_owned(), message };
        let chunks: Vec<(u64, usize, Vec<T>)> = (0..reader.chunk_count())
            .into_par_iter()
            .map(|c| {
                let samples = reader.chunk_samples(c).map_err(DatasetError::from)?;
                let (first, len) = (samples.first().map_or(0, |s| s.ordinal), samples.len());
                for (k, s) in samples.iter().enumerate() {
                    if s.ordinal != first + k as u64 || s.region.size() != MODEL_SIZE {
                        return Err(corrupt(format!(
                            "sample {}: ordinal {} / region side {}",
                            first + k as u64,
                            s.ordinal,
                            s.region.size()
                        ))
                        .into());
                    }
                }
                Ok((first, len, keep(samples)?))
            })
            .collect::<Result<_, E>>()?;
        // Callers index by the manifest's count: a shard holding fewer is corrupt, not a panic.
        let declared = self.shards[i].entry.samples;
        let total: usize = chunks.iter().map(|c| c.1).sum();
        if total as u64 != declared {
            return Err(corrupt(format!("holds {total} samples, the manifest says {declared}")).into());
        }
        let mut next = 0u64;
        let mut out = Vec::with_capacity(total);
        for (first, len, kept) in chunks {
            // A chunk may hold only preview messages.
            if len > 0 && first != next {
                return Err(corrupt(format!("sample {next}: ordinal {first} / region side {MODEL_SIZE}")).into());
            }
            next += len as u64;
            out.extend(kept);
        }
        Ok(out)
    }
}

//! Reading a shard: CRC-checked chunks, sequential and random access by sample ordinal.
//!
//! The reader is sans-I/O at its core: [`ShardReader::from_bytes`] takes the shard's bytes from
//! wherever they came (a file, an object store). It treats them as hostile: every offset and
//! size is checked before use, and nothing is allocated from a size it has not bounded.

use crate::error::ShardError;
use crate::sample::Sample;
use crate::{METADATA_NAME, SAMPLE_SCHEMA, SAMPLE_TOPIC};
use mcap::records::{ChunkIndex, Record, op};
use std::collections::BTreeMap;
use std::path::Path;

/// Largest uncompressed chunk accepted (the writer's chunks are far smaller).
pub const MAX_CHUNK_BYTES: u64 = 64 * 1024 * 1024;
/// Largest shard file accepted.
pub const MAX_SHARD_BYTES: u64 = 8 * 1024 * 1024 * 1024;

/// The shard's `lodestar.shard` metadata record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShardMeta {
    pub format_version: u32,
    pub dataset_id: String,
    pub dataset_seed: u64,
    pub shard_index: u32,
    pub num_shards: u32,
    /// The generation config (JSON) and its hash.
    pub config_json: String,
    pub config_hash: String,
    pub code_version: String,
    pub sample_count: u64,
    /// Every key of the record, including the ones above.
    pub all: BTreeMap<String, String>,
}

/// Counts a full pass over a shard found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ShardStats {
    pub samples: u64,
    pub chunks: usize,
    pub families: BTreeMap<String, u64>,
    pub maps: u64,
    pub paths: u64,
    pub runs_failed: u64,
}

/// An open shard.
pub struct ShardReader {
    name: String,
    bytes: Vec<u8>,
    chunks: Vec<ChunkIndex>,
    sample_channel: u16,
    meta: ShardMeta,
    /// Largest map side a sample may declare: the dataset's `map_size` from the metadata's
    /// config when it records one, else the format's own bound.
    max_map_side: u32,
}

impl std::fmt::Debug for ShardReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShardReader").field("name", &self.name).field("meta", &self.meta).finish()
    }
}

impl ShardReader {
    /// Reads and opens a shard file.
    pub fn open(path: &Path) -> Result<Self, ShardError> {
        let io = |source| ShardError::Io { path: path.to_owned(), source };
        let len = std::fs::metadata(path).map_err(io)?.len();
        if len > MAX_SHARD_BYTES {
            return Err(ShardError::Truncated {
                shard: path.display().to_string(),
                message: format!("{len} bytes is over the {MAX_SHARD_BYTES}-byte limit"),
            });
        }
        let bytes = std::fs::read(path).map_err(io)?;
        Self::from_bytes(path.display().to_string(), bytes)
    }

    /// Opens a shard from its bytes; `name` (a path or URL) is used in errors.
    pub fn from_bytes(name: String, bytes: Vec<u8>) -> Result<Self, ShardError> {
        let truncated = |message: String| ShardError::Truncated { shard: name.clone(), message };
        if bytes.len() < 8 + 8 || &bytes[..8] != mcap::MAGIC || &bytes[bytes.len() - 8..] != mcap::MAGIC {
            return Err(truncated("missing MCAP magic at the start or end".into()));
        }
        let summary = mcap::Summary::read(&bytes)
            .map_err(|e| truncated(e.to_string()))?
            .ok_or_else(|| truncated("no summary section".into()))?;
        let sample_channel = summary
            .channels
            .values()
            .find(|c| {
                c.topic == SAMPLE_TOPIC
                    && c.message_encoding == "protobuf"
                    && c.schema.as_ref().is_some_and(|s| s.name == SAMPLE_SCHEMA && s.encoding == "protobuf")
            })
            .map(|c| c.id)
            .ok_or_else(|| ShardError::NoSampleChannel { shard: name.clone() })?;
        let meta_err = |message: String| ShardError::Metadata { shard: name.clone(), message };
        let index = summary
            .metadata_indexes
            .iter()
            .find(|m| m.name == METADATA_NAME)
            .ok_or_else(|| meta_err("missing".into()))?;
        let in_bounds = index.offset.checked_add(index.length).is_some_and(|end| end <= bytes.len() as u64);
        if !in_bounds {
            return Err(meta_err("its index points outside the file".into()));
        }
        let record = mcap::read::metadata(&bytes, index).map_err(|e| meta_err(e.to_string()))?;
        let meta = parse_meta(record.metadata).map_err(meta_err)?;
        let max_map_side = match serde_json::from_str::<serde_json::Value>(&meta.config_json)
            .ok()
            .and_then(|c| c.pointer("/dataset/map_size").cloned())
        {
            None => crate::sample::MAX_MAP_SIDE,
            Some(v) => v
                .as_u64()
                .filter(|n| (1..=crate::sample::MAX_MAP_SIDE as u64).contains(n))
                .map(|n| n as u32)
                .ok_or_else(|| {
                    meta_err(format!("config dataset.map_size {v}: expected 1..={}", crate::sample::MAX_MAP_SIDE))
                })?,
        };
        let mut chunks = summary.chunk_indexes.clone();
        chunks.sort_by_key(|c| (c.message_start_time, c.chunk_start_offset));
        Ok(Self { name, bytes, chunks, sample_channel, meta, max_map_side })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// The largest map side a sample of this shard may declare (its dataset's `map_size`).
    pub fn max_map_side(&self) -> u32 {
        self.max_map_side
    }

    pub fn meta(&self) -> &ShardMeta {
        &self.meta
    }

    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// Samples the metadata declares.
    pub fn len(&self) -> u64 {
        self.meta.sample_count
    }

    pub fn is_empty(&self) -> bool {
        self.meta.sample_count == 0
    }

    pub fn chunk_count(&self) -> usize {
        self.chunks.len()
    }

    /// Decompresses chunk `i` and checks its CRC before anything in it is used.
    fn chunk_bytes(&self, i: usize) -> Result<Vec<u8>, ShardError> {
        let idx = &self.chunks[i];
        let bad = |message: String| ShardError::BadChunk {
            shard: self.name.clone(),
            chunk: i,
            offset: idx.chunk_start_offset,
            message,
        };
        let start = idx.chunk_start_offset;
        let end = start.checked_add(idx.chunk_length).filter(|&e| e <= self.bytes.len() as u64);
        let Some(end) = end else { return Err(bad("chunk index points outside the file".into())) };
        let (start, end) = (start as usize, end as usize);
        if end - start < 9 || self.bytes[start] != op::CHUNK {
            return Err(bad("no chunk record at the indexed offset".into()));
        }
        let record_len = u64::from_le_bytes(self.bytes[start + 1..start + 9].try_into().expect("8 bytes"));
        if record_len != (end - start - 9) as u64 {
            return Err(bad(format!("record length {record_len} disagrees with the chunk index")));
        }
        let (header, data) = match mcap::read::parse_record(op::CHUNK, &self.bytes[start + 9..end]) {
            Ok(Record::Chunk { header, data }) => (header, data),
            Ok(_) => return Err(bad("not a chunk record".into())),
            Err(e) => return Err(bad(e.to_string())),
        };
        if header.uncompressed_size > MAX_CHUNK_BYTES {
            return Err(bad(format!(
                "declares {} uncompressed bytes (limit {MAX_CHUNK_BYTES})",
                header.uncompressed_size
            )));
        }
        let raw = match header.compression.as_str() {
            "zstd" => zstd::bulk::decompress(&data, header.uncompressed_size as usize)
                .map_err(|e| bad(format!("zstd: {e}")))?,
            "" => data.into_owned(),
            other => return Err(bad(format!("unsupported compression {other:?}"))),
        };
        if raw.len() as u64 != header.uncompressed_size {
            return Err(bad(format!(
                "{} bytes after decompression, header says {}",
                raw.len(),
                header.uncompressed_size
            )));
        }
        if header.uncompressed_crc == 0 {
            return Err(bad("chunk has no CRC".into()));
        }
        let computed = crc32fast::hash(&raw);
        if computed != header.uncompressed_crc {
            return Err(ShardError::BadChunkCrc {
                shard: self.name.clone(),
                chunk: i,
                offset: idx.chunk_start_offset,
                stored: header.uncompressed_crc,
                computed,
            });
        }
        Ok(raw)
    }

    /// The samples of chunk `i`, in ordinal order.
    pub fn chunk_samples(&self, i: usize) -> Result<Vec<Sample>, ShardError> {
        self.chunk_samples_where(i, |_| true)
    }

    /// The samples of chunk `i` whose ordinal passes `keep` (others are not decoded).
    fn chunk_samples_where(&self, i: usize, keep: impl Fn(u64) -> bool) -> Result<Vec<Sample>, ShardError> {
        let raw = self.chunk_bytes(i)?;
        let mut out = Vec::new();
        for record in mcap::read::LinearReader::sans_magic(&raw) {
            let record = record.map_err(|e| ShardError::BadChunk {
                shard: self.name.clone(),
                chunk: i,
                offset: self.chunks[i].chunk_start_offset,
                message: e.to_string(),
            })?;
            if let Record::Message { header, data } = record
                && header.channel_id == self.sample_channel
                && keep(header.log_time)
            {
                let sample = Sample::decode_within(&data, self.max_map_side).map_err(|source| ShardError::Sample {
                    shard: self.name.clone(),
                    ordinal: header.log_time,
                    source,
                })?;
                out.push(sample);
            }
        }
        Ok(out)
    }

    /// Every sample in order, chunk by chunk.
    pub fn samples(&self) -> impl Iterator<Item = Result<Sample, ShardError>> + '_ {
        (0..self.chunks.len()).flat_map(move |i| match self.chunk_samples(i) {
            Ok(v) => v.into_iter().map(Ok).collect::<Vec<_>>(),
            Err(e) => vec![Err(e)],
        })
    }

    /// The sample at `ordinal`, through the chunk index (only its chunk is decompressed).
    pub fn get(&self, ordinal: u64) -> Result<Sample, ShardError> {
        let out_of_range =
            || ShardError::OutOfRange { shard: self.name.clone(), ordinal, count: self.meta.sample_count };
        if ordinal >= self.meta.sample_count {
            return Err(out_of_range());
        }
        let first = self.chunks.partition_point(|c| c.message_end_time < ordinal);
        for i in first..self.chunks.len() {
            if self.chunks[i].message_start_time > ordinal {
                break;
            }
            if let Some(s) = self.chunk_samples_where(i, |o| o == ordinal)?.into_iter().next() {
                return Ok(s);
            }
        }
        Err(out_of_range())
    }

    /// A full pass: every chunk's CRC, every sample decoded, ordinals 0..n in order, and n equal
    /// to the metadata's count.
    pub fn verify(&self) -> Result<ShardStats, ShardError> {
        let mut stats = ShardStats { chunks: self.chunks.len(), ..Default::default() };
        let mut last_map = None;
        for sample in self.samples() {
            let s = sample?;
            if s.ordinal != stats.samples {
                return Err(ShardError::OutOfOrder {
                    shard: self.name.clone(),
                    expected: stats.samples,
                    got: s.ordinal,
                });
            }
            stats.samples += 1;
            *stats.families.entry(s.map_family.clone()).or_default() += 1;
            if last_map != Some(s.map_index) {
                stats.maps += 1;
                last_map = Some(s.map_index);
            }
            stats.paths += s.paths.len() as u64;
            stats.runs_failed += s.runs_failed as u64;
        }
        if stats.samples != self.meta.sample_count {
            return Err(ShardError::CountMismatch {
                shard: self.name.clone(),
                found: stats.samples,
                declared: self.meta.sample_count,
            });
        }
        Ok(stats)
    }
}

fn parse_meta(all: BTreeMap<String, String>) -> Result<ShardMeta, String> {
    fn get<T: std::str::FromStr>(m: &BTreeMap<String, String>, key: &str) -> Result<T, String> {
        let v = m.get(key).ok_or_else(|| format!("key `{key}` missing"))?;
        v.parse().map_err(|_| format!("key `{key}`: cannot parse {v:?}"))
    }
    let format_version: u32 = get(&all, "format_version")?;
    if format_version != crate::FORMAT_VERSION {
        return Err(format!("format_version {format_version}, this reader knows {}", crate::FORMAT_VERSION));
    }
    Ok(ShardMeta {
        format_version,
        dataset_id: get(&all, "dataset_id")?,
        dataset_seed: get(&all, "dataset_seed")?,
        shard_index: get(&all, "shard_index")?,
        num_shards: get(&all, "num_shards")?,
        config_json: get(&all, "config")?,
        config_hash: get(&all, "config_hash")?,
        code_version: get(&all, "code_version")?,
        sample_count: get(&all, "sample_count")?,
        all,
    })
}

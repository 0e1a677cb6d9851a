//! Writing a shard: samples and previews into zstd chunks, committed atomically.

use crate::error::ShardError;
use crate::preview;
use crate::sample::Sample;
use crate::{FORMAT_VERSION, METADATA_NAME, SAMPLE_SCHEMA, SAMPLE_TOPIC, shard_file_name};
use foxglove::Encode;
use mcap::records::{MessageHeader, Metadata};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The identity of a shard, written into its metadata record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShardInfo {
    pub dataset_id: String,
    pub dataset_seed: u64,
    pub shard_index: u32,
    /// Shards in the whole dataset.
    pub num_shards: u32,
    /// The generation config that made the shard (JSON), and its hash.
    pub config_json: String,
    pub config_hash: String,
    pub code_version: String,
}

/// How shards are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShardOptions {
    /// Uncompressed bytes per chunk before a new one starts: the unit of random access.
    pub chunk_size: u64,
    /// zstd level.
    pub compression_level: u32,
    /// Write the Foxglove preview channels (image and annotations) beside the samples.
    pub preview: bool,
}

impl Default for ShardOptions {
    fn default() -> Self {
        Self { chunk_size: 256 * 1024, compression_level: 3, preview: true }
    }
}

impl ShardOptions {
    pub fn chunk_size(mut self, bytes: u64) -> Self {
        self.chunk_size = bytes;
        self
    }

    pub fn compression_level(mut self, level: u32) -> Self {
        self.compression_level = level;
        self
    }

    pub fn preview(mut self, on: bool) -> Self {
        self.preview = on;
        self
    }
}

/// What a finished shard holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FinishedShard {
    pub path: PathBuf,
    pub samples: u64,
    pub bytes: u64,
}

/// Writes one shard under a temporary name; [`ShardWriter::finish`] fsyncs and renames it to
/// `shard-NNNNN.mcap`. Dropping the writer unfinished deletes the temporary file, so a file
/// under the final name is always complete. The same samples give the same bytes.
pub struct ShardWriter {
    writer: mcap::Writer<BufWriter<File>>,
    temp: tempfile::TempPath,
    final_path: PathBuf,
    info: ShardInfo,
    sample_channel: u16,
    preview_channels: Option<(u16, u16)>,
    /// The last map seen and its preview-sized copy: consecutive samples share their map.
    preview_map: Option<(lodestar_world::Grid, lodestar_world::Grid)>,
    count: u64,
    buf: Vec<u8>,
}

impl std::fmt::Debug for ShardWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShardWriter").field("final_path", &self.final_path).field("count", &self.count).finish()
    }
}

/// Deletes the temporary files killed writers left in `dir` (of shard `index` only, or of every
/// shard), never a live writer's: each writer holds an exclusive lock on its file until the
/// rename, and a file is removed only when its lock can be taken. Returns how many went.
pub fn remove_stale_temps(dir: &Path, index: Option<u32>) -> std::io::Result<usize> {
    let prefix = index.map_or_else(|| ".shard-".to_owned(), |i| format!(".{}.", shard_file_name(i)));
    let mut removed = 0;
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if !(name.starts_with(&prefix) && name.ends_with(".tmp")) {
            continue;
        }
        let Ok(file) = File::options().read(true).write(true).open(entry.path()) else { continue };
        // Only a lock actually taken proves the writer gone; an error (no locks here) keeps it.
        if file.try_lock().is_ok() {
            std::fs::remove_file(entry.path())?;
            removed += 1;
        }
    }
    Ok(removed)
}

impl ShardWriter {
    /// Starts `dir/shard-{index:05}.mcap` (under a temporary name in `dir`).
    pub fn create(dir: &Path, info: ShardInfo, opts: ShardOptions) -> Result<Self, ShardError> {
        let final_path = dir.join(shard_file_name(info.shard_index));
        let io = |source| ShardError::Io { path: final_path.clone(), source };
        let temp = tempfile::Builder::new()
            .prefix(&format!(".{}.", shard_file_name(info.shard_index)))
            .suffix(".tmp")
            .permissions(lodestar_world::io::umask_default())
            .tempfile_in(dir)
            .map_err(io)?;
        let (file, temp) = temp.into_parts();
        // Held until the shard is renamed into place: a cleaner that can take this lock knows
        // the writer is dead (see `remove_stale_temps`). A filesystem without locks (some
        // network mounts) leaves the file unlocked, and cleaners then keep their hands off it.
        if let Err(std::fs::TryLockError::WouldBlock) = file.try_lock() {
            return Err(io(std::io::Error::other("a fresh temporary file is locked by another process")));
        }
        let name = final_path.display().to_string();
        let mcap_err = |e| ShardError::mcap(&name, e);
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(opts.compression_level)
            // One thread per writer: workers already run one per core, and output stays stable.
            .compression_threads(0)
            .calculate_chunk_crcs(true)
            .chunk_size(Some(opts.chunk_size))
            .profile("lodestar")
            .library(format!("lodestar {}", info.code_version))
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let schema = writer.add_schema(SAMPLE_SCHEMA, "protobuf", crate::sample_descriptor_set()).map_err(mcap_err)?;
        let sample_channel =
            writer.add_channel(schema, SAMPLE_TOPIC, "protobuf", &BTreeMap::new()).map_err(mcap_err)?;
        let preview_channels = if opts.preview {
            let mut channel = |topic: &str, schema: foxglove::Schema| -> Result<u16, ShardError> {
                let id = writer.add_schema(&schema.name, &schema.encoding, &schema.data).map_err(mcap_err)?;
                writer.add_channel(id, topic, "protobuf", &BTreeMap::new()).map_err(mcap_err)
            };
            let image = channel(preview::IMAGE_TOPIC, foxglove::messages::RawImage::get_schema().expect("schema"))?;
            let notes = channel(
                preview::ANNOTATIONS_TOPIC,
                foxglove::messages::ImageAnnotations::get_schema().expect("schema"),
            )?;
            Some((image, notes))
        } else {
            None
        };
        Ok(Self {
            writer,
            temp,
            final_path,
            info,
            sample_channel,
            preview_channels,
            preview_map: None,
            count: 0,
            buf: Vec::new(),
        })
    }

    fn name(&self) -> String {
        self.final_path.display().to_string()
    }

    /// Appends a sample; its `ordinal` must be the number of samples written so far.
    pub fn write(&mut self, sample: &Sample) -> Result<(), ShardError> {
        if sample.ordinal != self.count {
            return Err(ShardError::OutOfOrder { shard: self.name(), expected: self.count, got: sample.ordinal });
        }
        let name = self.name();
        let header = |channel_id| MessageHeader {
            channel_id,
            sequence: sample.ordinal as u32,
            log_time: sample.ordinal,
            publish_time: sample.ordinal,
        };
        self.writer
            .write_to_known_channel(&header(self.sample_channel), &sample.encode())
            .map_err(|e| ShardError::mcap(&name, e))?;
        if let Some((image, notes)) = self.preview_channels {
            self.buf.clear();
            let size = sample.region.size();
            let stale =
                !matches!(&self.preview_map, Some((full, small)) if *full == sample.grid && small.width() == size);
            if stale {
                let small = lodestar_world::resize(&sample.grid, size, size, lodestar_world::ResizeRule::AnyObstacle);
                self.preview_map = Some((sample.grid.clone(), small));
            }
            let (_, small) = self.preview_map.as_ref().expect("set above");
            preview::raw_image_with_map(sample, small).encode(&mut self.buf).expect("Vec grows");
            self.writer.write_to_known_channel(&header(image), &self.buf).map_err(|e| ShardError::mcap(&name, e))?;
            self.buf.clear();
            preview::annotations_message(sample).encode(&mut self.buf).expect("Vec grows");
            self.writer.write_to_known_channel(&header(notes), &self.buf).map_err(|e| ShardError::mcap(&name, e))?;
        }
        self.count += 1;
        Ok(())
    }

    /// Writes the metadata and summary, fsyncs, and renames the file to its final name.
    pub fn finish(mut self) -> Result<FinishedShard, ShardError> {
        let name = self.name();
        let metadata = Metadata {
            name: METADATA_NAME.into(),
            metadata: BTreeMap::from([
                ("format_version".into(), FORMAT_VERSION.to_string()),
                ("dataset_id".into(), self.info.dataset_id.clone()),
                ("dataset_seed".into(), self.info.dataset_seed.to_string()),
                ("shard_index".into(), self.info.shard_index.to_string()),
                ("num_shards".into(), self.info.num_shards.to_string()),
                ("config".into(), self.info.config_json.clone()),
                ("config_hash".into(), self.info.config_hash.clone()),
                ("code_version".into(), self.info.code_version.clone()),
                ("sample_count".into(), self.count.to_string()),
            ]),
        };
        self.writer.write_metadata(&metadata).map_err(|e| ShardError::mcap(&name, e))?;
        self.writer.finish().map_err(|e| ShardError::mcap(&name, e))?;
        let io = |source| ShardError::Io { path: self.final_path.clone(), source };
        let mut buffered = self.writer.into_inner();
        buffered.flush().map_err(io)?;
        let file = buffered.into_inner().map_err(|e| io(e.into_error()))?;
        file.sync_all().map_err(io)?;
        let bytes = file.metadata().map_err(io)?.len();
        drop(file);
        self.temp.persist(&self.final_path).map_err(|e| io(e.error))?;
        // Make the rename itself durable.
        if let Some(dir) = self.final_path.parent()
            && let Ok(d) = File::open(if dir.as_os_str().is_empty() { Path::new(".") } else { dir })
        {
            let _ = d.sync_all();
        }
        Ok(FinishedShard { path: self.final_path, samples: self.count, bytes })
    }
}

//! The dataset format: the sample schema (protobuf, stored as the MCAP schema so generic MCAP
//! tools decode it), the MCAP shard writer and reader (zstd chunks, CRCs, chunk indexes, atomic
//! commit), Foxglove preview channels, the `manifest.json` of a dataset, verification, and
//! [`Dataset`]: verified reads of a dataset of one or more parts, for every stage that reads one.
//!
//! This crate owns bytes on disk. It must not know about training or planning.

pub mod dataset;
pub mod error;
pub mod manifest;
pub mod preview;
pub mod reader;
pub mod sample;
pub mod store;
pub mod writer;

/// Generated from `proto/lodestar/sample.proto`.
#[allow(missing_debug_implementations, clippy::all)]
pub mod proto {
    include!(concat!(env!("OUT_DIR"), "/lodestar.rs"));
}

pub use dataset::{Dataset, DatasetError, ShardRef, SharedStore};
pub use error::{SampleError, ShardError};
pub use manifest::{
    DatasetReport, MANIFEST_FILE, Manifest, ManifestError, ManifestShard, ShardReport, list_shards,
    parse_shard_file_name, sha256_hex, shard_file_name, shard_names, verify_dataset, verify_store,
};
pub use reader::{ShardMeta, ShardReader, ShardStats};
pub use sample::{CarRecord, CarTask, GenerationParams, NearOptimalRegion, PATH_SCALE, RegionKind, Sample};
pub use store::{Created, DatasetStore, LocalDir};
pub use writer::{FinishedShard, ShardInfo, ShardOptions, ShardWriter, remove_stale_temps};

/// Version of the shard and manifest format.
pub const FORMAT_VERSION: u32 = 1;
/// The channel of samples and its schema name.
pub const SAMPLE_TOPIC: &str = "/lodestar/sample";
pub const SAMPLE_SCHEMA: &str = "lodestar.Sample";
/// Name of the shard's metadata record.
pub const METADATA_NAME: &str = "lodestar.shard";

/// The FileDescriptorSet of the sample schema (what shards store as the MCAP schema data).
pub fn sample_descriptor_set() -> &'static [u8] {
    include_bytes!(concat!(env!("OUT_DIR"), "/sample_fds.bin"))
}

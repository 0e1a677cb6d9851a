//! Errors, each naming the shard (file or URL) and what is wrong.

use std::path::PathBuf;

/// A sample's bytes are not a valid sample.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    #[error("not a lodestar.Sample protobuf: {0}")]
    Decode(#[from] prost::DecodeError),
    #[error("field `{field}`: {message}")]
    Field { field: &'static str, message: String },
}

/// What can go wrong reading or writing a shard.
#[derive(Debug, thiserror::Error)]
pub enum ShardError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{shard}: not a complete MCAP shard (truncated or not MCAP): {message}")]
    Truncated { shard: String, message: String },
    #[error("{shard}: MCAP error: {source}")]
    Mcap { shard: String, source: mcap::McapError },
    #[error("{shard}: chunk {chunk} at byte {offset}: CRC mismatch (stored {stored:#010x}, computed {computed:#010x})")]
    BadChunkCrc { shard: String, chunk: usize, offset: u64, stored: u32, computed: u32 },
    #[error("{shard}: chunk {chunk} at byte {offset}: {message}")]
    BadChunk { shard: String, chunk: usize, offset: u64, message: String },
    #[error("{shard}: no `/lodestar/sample` channel with a `lodestar.Sample` protobuf schema")]
    NoSampleChannel { shard: String },
    #[error("{shard}: metadata `lodestar.shard`: {message}")]
    Metadata { shard: String, message: String },
    #[error("{shard}: sample {ordinal}: {source}")]
    Sample { shard: String, ordinal: u64, source: SampleError },
    #[error("{shard}: sample {ordinal} out of range (the shard holds {count})")]
    OutOfRange { shard: String, ordinal: u64, count: u64 },
    #[error("{shard}: holds {found} samples, its metadata says {declared}")]
    CountMismatch { shard: String, found: u64, declared: u64 },
    #[error("{shard}: samples must be written in ordinal order: expected {expected}, got {got}")]
    OutOfOrder { shard: String, expected: u64, got: u64 },
}

impl ShardError {
    pub(crate) fn mcap(shard: &str, source: mcap::McapError) -> Self {
        Self::Mcap { shard: shard.to_owned(), source }
    }
}

impl lodestar_world::Classify for SampleError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        lodestar_world::ErrorKind::BadData
    }
}

impl lodestar_world::Classify for ShardError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        use lodestar_world::ErrorKind;
        match self {
            Self::Io { .. } => ErrorKind::Failed,
            // The writer's own misuse, not the data's.
            Self::OutOfOrder { .. } => ErrorKind::Failed,
            _ => ErrorKind::BadData,
        }
    }
}

//! Shard write and read throughput (samples/s on one core), random access by ordinal, and bytes
//! per sample on disk, at the default settings and at other chunk sizes.

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use lodestar_shards::*;
use std::hint::black_box;
use std::path::Path;

fn realistic_samples() -> Vec<Sample> {
    // 6 maps × 30 tasks of the five families; 10-run ground truth would understate the paths,
    // so rebuild with the paper's 50 runs.
    let mut all = common::samples_with_runs(0, 6, 30, 50);
    for (i, s) in all.iter_mut().enumerate() {
        s.ordinal = i as u64;
    }
    all
}

fn write(dir: &Path, samples: &[Sample], opts: ShardOptions) -> FinishedShard {
    let mut w = ShardWriter::create(dir, common::info(0, 1, "bench"), opts).unwrap();
    for s in samples {
        w.write(s).unwrap();
    }
    w.finish().unwrap()
}

fn shards(c: &mut Criterion) {
    let samples = realistic_samples();
    let dir = tempfile::tempdir().unwrap();
    let n = samples.len() as u64;
    for (label, opts) in [
        ("default (256 KiB chunks, previews)", ShardOptions::default()),
        ("512 KiB chunks", ShardOptions::default().chunk_size(512 * 1024)),
        ("128 KiB chunks", ShardOptions::default().chunk_size(128 * 1024)),
        ("2 MiB chunks", ShardOptions::default().chunk_size(2 * 1024 * 1024)),
        ("no previews", ShardOptions::default().preview(false)),
        ("zstd 9", ShardOptions::default().compression_level(9)),
        ("zstd 15", ShardOptions::default().compression_level(15)),
    ] {
        let done = write(dir.path(), &samples, opts);
        let r = ShardReader::open(&done.path).unwrap();
        let t = std::time::Instant::now();
        for i in (0..n).step_by(7) {
            black_box(r.get(i).unwrap());
        }
        let per_get = t.elapsed().as_secs_f64() / n.div_ceil(7) as f64;
        println!(
            "shards [{label}]: {:.0} bytes/sample on disk ({} samples, {} chunks); random access {:.3} ms/sample",
            done.bytes as f64 / n as f64,
            n,
            r.chunk_count(),
            per_get * 1e3
        );
    }
    let mut group = c.benchmark_group("shards");
    group.throughput(Throughput::Elements(n));
    group.sample_size(10);
    group.bench_function("write_default", |b| b.iter(|| write(dir.path(), &samples, ShardOptions::default())));
    let done = write(dir.path(), &samples, ShardOptions::default());
    group.bench_function("read_decode_default", |b| {
        b.iter(|| {
            let r = ShardReader::open(&done.path).unwrap();
            r.samples().map(|s| s.unwrap().paths.len()).sum::<usize>()
        })
    });
    group.finish();
}

criterion_group!(benches, shards);
criterion_main!(benches);

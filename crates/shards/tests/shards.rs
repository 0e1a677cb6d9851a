//! Shard round trips, determinism, and every corruption the format must catch.

mod common;
mod python_interop;

use lodestar_shards::*;
use std::path::Path;

fn write_shard(dir: &Path, index: u32, num: u32, hash: &str, samples: &[Sample]) -> FinishedShard {
    let mut w = ShardWriter::create(dir, common::info(index, num, hash), ShardOptions::default()).unwrap();
    for s in samples {
        w.write(s).unwrap();
    }
    w.finish().unwrap()
}

#[test]
fn round_trip_sequential_and_random_access() {
    let dir = tempfile::tempdir().unwrap();
    let samples = common::samples(0, 3, 4);
    let done = write_shard(dir.path(), 0, 1, "h", &samples);
    assert_eq!(done.path.file_name().unwrap(), "shard-00000.mcap");
    assert_eq!(done.samples, 12);
    let r = ShardReader::open(&done.path).unwrap();
    assert_eq!(r.len(), 12);
    assert_eq!(r.meta().config_hash, "h");
    let want: Vec<Sample> = samples.iter().cloned().map(Sample::quantized).collect();
    let got: Vec<Sample> = r.samples().collect::<Result<_, _>>().unwrap();
    assert_eq!(got, want);
    for i in [11u64, 0, 5] {
        assert_eq!(r.get(i).unwrap(), want[i as usize]);
    }
    assert!(matches!(r.get(12), Err(ShardError::OutOfRange { .. })));
    let stats = r.verify().unwrap();
    assert_eq!((stats.samples, stats.maps), (12, 3));
}

#[test]
fn rewrite_is_byte_identical_and_no_temp_files_remain() {
    let samples = common::samples(1, 2, 3);
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let fa = write_shard(a.path(), 1, 2, "h", &samples);
    let fb = write_shard(b.path(), 1, 2, "h", &samples);
    assert_eq!(std::fs::read(&fa.path).unwrap(), std::fs::read(&fb.path).unwrap());
    let names: Vec<_> = std::fs::read_dir(a.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, vec![std::ffi::OsString::from("shard-00001.mcap")]);
}

#[test]
fn unfinished_writer_leaves_nothing_under_the_final_name() {
    let dir = tempfile::tempdir().unwrap();
    let samples = common::samples(0, 1, 2);
    let mut w = ShardWriter::create(dir.path(), common::info(0, 1, "h"), ShardOptions::default()).unwrap();
    w.write(&samples[0]).unwrap();
    drop(w);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    let mut w = ShardWriter::create(dir.path(), common::info(0, 1, "h"), ShardOptions::default()).unwrap();
    assert!(matches!(w.write(&samples[1]), Err(ShardError::OutOfOrder { expected: 0, got: 1, .. })));
}

#[test]
fn truncated_and_flipped_shards_are_detected() {
    let dir = tempfile::tempdir().unwrap();
    let samples = common::samples(0, 2, 3);
    let done = write_shard(dir.path(), 0, 1, "h", &samples);
    let bytes = std::fs::read(&done.path).unwrap();
    for cut in [bytes.len() / 2, bytes.len() - 1, 10] {
        let e = ShardReader::from_bytes("cut.mcap".into(), bytes[..cut].to_vec()).unwrap_err();
        assert!(matches!(e, ShardError::Truncated { .. }), "cut at {cut}: {e}");
        assert!(e.to_string().contains("cut.mcap"));
    }
    // Flip one byte inside the first chunk's compressed data.
    let r = ShardReader::open(&done.path).unwrap();
    drop(r);
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let c = &summary.chunk_indexes[0];
    let at = (c.chunk_start_offset + c.chunk_length / 2) as usize;
    let mut flipped = bytes.clone();
    flipped[at] ^= 0x40;
    let r = ShardReader::from_bytes("flip.mcap".into(), flipped).unwrap();
    let e = r.verify().unwrap_err();
    assert!(matches!(e, ShardError::BadChunkCrc { chunk: 0, .. } | ShardError::BadChunk { chunk: 0, .. }), "{e}");
    assert!(e.to_string().contains("flip.mcap") && e.to_string().contains("chunk 0"), "{e}");
}

#[test]
fn hostile_bytes_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let done = write_shard(dir.path(), 0, 1, "h", &common::samples(0, 1, 2));
    let bytes = std::fs::read(&done.path).unwrap();
    let mut rng = 12345u64;
    for _ in 0..400 {
        let mut b = bytes.clone();
        for _ in 0..4 {
            rng = lodestar_world::rng::mix64(rng);
            let i = (rng as usize) % b.len();
            b[i] = (rng >> 32) as u8;
        }
        if let Ok(r) = ShardReader::from_bytes("x".into(), b) {
            let _ = r.verify();
            let _ = r.get(1);
        }
    }
}

/// Flips one bit in the middle of a shard's first chunk: its hash and the chunk's CRC break.
fn flip_a_chunk_byte(path: &Path) {
    let mut b = std::fs::read(path).unwrap();
    let c = mcap::Summary::read(&b).unwrap().unwrap().chunk_indexes[0].clone();
    b[(c.chunk_start_offset + c.chunk_length / 2) as usize] ^= 0x01;
    std::fs::write(path, b).unwrap();
}

#[test]
fn dataset_verification_reports_every_bad_shard() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for i in 0..4 {
        write_shard(d, i, 4, "good", &common::samples(i, 1, 2));
    }
    let manifest = Manifest::build(d).unwrap();
    assert_eq!(manifest.num_shards, 4);
    manifest.write(d).unwrap();
    let first = std::fs::read(d.join(MANIFEST_FILE)).unwrap();
    Manifest::build(d).unwrap().write(d).unwrap();
    assert_eq!(std::fs::read(d.join(MANIFEST_FILE)).unwrap(), first, "building is idempotent");
    assert!(verify_dataset(d).ok());

    // Shard 1: flipped byte (hash mismatch, CRC). Shard 2: rewritten by another config.
    // Shard 3: deleted. Shard 7: present but not listed.
    flip_a_chunk_byte(&d.join(shard_file_name(1)));
    std::fs::remove_file(d.join(shard_file_name(2))).unwrap();
    write_shard(d, 2, 4, "other-config", &common::samples(2, 1, 2));
    std::fs::remove_file(d.join(shard_file_name(3))).unwrap();
    write_shard(d, 7, 8, "good", &common::samples(7, 1, 1));

    let report = verify_dataset(d);
    assert!(!report.ok());
    let bad: Vec<&str> = report.bad_shards().map(|s| s.file.as_str()).collect();
    assert_eq!(bad, ["shard-00001.mcap", "shard-00002.mcap", "shard-00003.mcap", "shard-00007.mcap"]);
    let text = |f: &str| report.shards.iter().find(|s| s.file == f).unwrap().problems.join("; ");
    assert!(text("shard-00001.mcap").contains("SHA-256"), "{}", text("shard-00001.mcap"));
    assert!(text("shard-00001.mcap").contains("chunk 0"), "{}", text("shard-00001.mcap"));
    assert!(text("shard-00002.mcap").contains("another config"), "{}", text("shard-00002.mcap"));
    assert!(text("shard-00003.mcap").contains("missing"), "{}", text("shard-00003.mcap"));
    assert!(text("shard-00007.mcap").contains("not listed"), "{}", text("shard-00007.mcap"));
    assert!(report.shards.iter().find(|s| s.file == "shard-00000.mcap").unwrap().problems.is_empty());
}

#[test]
fn manifest_and_verification_are_the_same_on_any_thread_count_across_batches() {
    // 40 shards: more than one fetch batch (8 to 32 shards), so the overlapped fetch and the
    // parallel checks cross batch boundaries.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for i in 0..40 {
        write_shard(d, i, 40, "many", &common::samples(i, 1, 1));
    }
    let pool = |threads: usize| rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    let one = pool(1).install(|| Manifest::build(d).unwrap());
    let many = pool(8).install(|| Manifest::build(d).unwrap());
    assert_eq!(one, many, "the manifest depends on the thread count");
    assert_eq!(one.shards.iter().map(|s| s.index).collect::<Vec<_>>(), (0..40).collect::<Vec<_>>());
    one.write(d).unwrap();
    // A bad shard in a late batch and a missing one in an early batch, reported in index order.
    flip_a_chunk_byte(&d.join(shard_file_name(37)));
    std::fs::remove_file(d.join(shard_file_name(5))).unwrap();
    for threads in [1, 8] {
        let report = pool(threads).install(|| verify_dataset(d));
        let files: Vec<String> = report.shards.iter().map(|s| s.file.clone()).collect();
        assert_eq!(files, (0..40).map(shard_file_name).collect::<Vec<_>>(), "{threads} threads");
        let bad: Vec<&str> = report.bad_shards().map(|s| s.file.as_str()).collect();
        assert_eq!(bad, ["shard-00005.mcap", "shard-00037.mcap"], "{threads} threads");
    }
}

#[test]
fn manifest_builds_only_whole_datasets_and_rejects_hostile_names() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write_shard(d, 0, 3, "h", &common::samples(0, 1, 1));
    write_shard(d, 2, 3, "h", &common::samples(2, 1, 1));
    match Manifest::build(d) {
        Err(ManifestError::Incomplete { missing, .. }) => assert_eq!(missing, vec![1]),
        other => panic!("{other:?}"),
    }
    let bad = r#"{"format_version":1,"dataset_id":"x","dataset_seed":1,"num_shards":1,"config_hash":"h","config":{},
        "total_samples":1,"shards":[{"file":"../etc/passwd","index":0,"samples":1,"bytes":1,"sha256":"00"}]}"#;
    let e = Manifest::from_json(bad.as_bytes(), Path::new("m.json")).unwrap_err().to_string();
    assert!(e.contains("m.json") && e.contains("shards[0].file"), "{e}");
    assert_eq!(parse_shard_file_name("shard-00012.mcap"), Some(12));
    for name in ["shard-1.mcap", "../shard-00001.mcap", "shard-0000a.mcap", "/shard-00001.mcap", "shard-00001.mcap.tmp"]
    {
        assert_eq!(parse_shard_file_name(name), None, "{name}");
    }
}

#[test]
fn a_sample_larger_than_its_datasets_map_size_is_refused_before_it_is_unpacked() {
    // A few KB on disk: an all-free 4096² occupancy compresses to nothing but would decode to
    // 16 MB per sample. The shard's config says its maps are 201 a side.
    let dir = tempfile::tempdir().unwrap();
    let mut info = common::info(0, 1, "h");
    info.config_json = r#"{"dataset":{"map_size":201},"generation":{}}"#.into();
    let mut bomb = common::samples(0, 1, 1).remove(0);
    bomb.grid = lodestar_world::Grid::new(4096, 4096);
    let mut w = ShardWriter::create(dir.path(), info, ShardOptions::default()).unwrap();
    w.write(&bomb).unwrap();
    let done = w.finish().unwrap();
    assert!(done.bytes < 64 * 1024, "{} bytes", done.bytes);
    let reader = ShardReader::open(&dir.path().join("shard-00000.mcap")).unwrap();
    let e = reader.chunk_samples(0).unwrap_err().to_string();
    assert!(e.contains("map_width") && e.contains("4096×4096") && e.contains("1..=201"), "{e}");
}

#[test]
fn a_manifest_with_absurd_counts_is_refused_before_anything_is_allocated() {
    let dir = tempfile::tempdir().unwrap();
    let samples = common::samples(0, 1, 2);
    write_shard(dir.path(), 0, 1, "h", &samples);
    let manifest = Manifest::build(dir.path()).unwrap();
    let mut json: serde_json::Value = serde_json::to_value(&manifest).unwrap();
    json["shards"][0]["samples"] = serde_json::json!(100_000_000_000u64);
    json["total_samples"] = serde_json::json!(100_000_000_000u64);
    let e = Manifest::from_json(&serde_json::to_vec(&json).unwrap(), Path::new("m.json")).unwrap_err().to_string();
    assert!(e.contains("m.json") && e.contains("shards[0].samples") && e.contains("at most 1000000"), "{e}");
}

#[test]
fn stale_temporary_shards_are_removed_but_never_a_live_writers() {
    let dir = tempfile::tempdir().unwrap();
    let samples = common::samples(0, 1, 2);
    // A live writer of shard 0, mid-way.
    let mut live = ShardWriter::create(dir.path(), common::info(0, 2, "h"), ShardOptions::default()).unwrap();
    live.write(&samples[0]).unwrap();
    // What killed writers of shards 0 and 1 left behind.
    std::fs::write(dir.path().join(".shard-00000.mcap.dead0.tmp"), b"partial").unwrap();
    std::fs::write(dir.path().join(".shard-00001.mcap.dead1.tmp"), b"partial").unwrap();
    let temps = || {
        let mut v: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    assert_eq!(temps().len(), 3);
    // A worker of shard 0 clears only its own shard's dead file.
    assert_eq!(remove_stale_temps(dir.path(), Some(0)).unwrap(), 1);
    assert!(temps().contains(&".shard-00001.mcap.dead1.tmp".to_owned()), "{:?}", temps());
    // The manifest job (all shards) clears the rest, and still not the live one.
    assert_eq!(remove_stale_temps(dir.path(), None).unwrap(), 1);
    assert_eq!(temps().len(), 1, "{:?}", temps());
    live.write(&samples[1]).unwrap();
    live.finish().unwrap();
    assert_eq!(temps(), vec!["shard-00000.mcap".to_owned()]);
}

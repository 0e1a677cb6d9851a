//! The near-optimal target end to end: shards that carry both regions (read back by the shard
//! reader), training on the band with the 8 symmetries of the square (bit-exact resume, the same
//! batches for any thread count), a clear error for a dataset without the band, and an evaluation
//! against the checkpoint's own target with the repair reported before and after.

use crate::common::{TINY, ok, open, same, text, write_config};
use lodestar_shards::Dataset;
use lodestar_shards::RegionKind;
use lodestar_trainer::{Batch, Loader, LoaderOptions, Position, Split};
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::Arc;

fn run(args: &[&str]) -> Output {
    crate::common::lodestar().env("RAYON_NUM_THREADS", "2").args(args).output().expect("runs")
}

/// tiny.toml with the band in its shards, trained on with augmentation and repaired at inference.
fn near_optimal_config(dir: &Path) -> PathBuf {
    let edits = [
        ("generation.near_optimal", "true"),
        ("generation.near_optimal_delta", "0.05"),
        ("model.repair", "\"connect\""),
        ("training.target", "\"near-optimal\""),
        ("training.augment", "true"),
    ];
    write_config(dir.join("near-optimal.toml"), TINY, &edits)
}

fn generate(config: &str, out: &Path) {
    ok(run(&["generate", "--config", config, "--out", out.to_str().unwrap(), "--jobs", "2"]));
}

fn batches(ds: &Arc<Dataset>, threads: usize, augment: bool, from: Position, n: usize) -> Vec<Batch> {
    let split = Arc::new(Split::new(ds, 0.2, 3));
    let opts = LoaderOptions {
        batch_size: 3,
        seed: 11,
        shuffle_window: 2,
        prefetch: 2,
        point_radius: 1,
        threads,
        target: RegionKind::NearOptimal,
        conditioning: Default::default(),
        augment,
    };
    let mut loader = Loader::start(ds.clone(), split, opts, from);
    (0..n).map(|_| loader.next_batch().unwrap()).collect()
}

fn train(config: &Path, data: &Path, ck: &Path, run_name: &str, extra: &[&str]) -> Output {
    let mut args = vec![
        "train",
        "--config",
        config.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--checkpoints",
        ck.to_str().unwrap(),
        "--run",
        run_name,
    ];
    args.extend_from_slice(extra);
    run(&args)
}

fn files(dir: &Path) -> Vec<Vec<u8>> {
    ["generator.safetensors", "d_map.safetensors", "d_point.safetensors", "optimizer.safetensors"]
        .iter()
        .map(|f| std::fs::read(dir.join(f)).unwrap())
        .collect()
}

#[test]
fn near_optimal_shards_train_resume_exactly_and_evaluate_against_their_target() {
    let t = tempfile::tempdir().unwrap();
    let config = near_optimal_config(t.path());
    let data = t.path().join("data");
    generate(config.to_str().unwrap(), &data);
    ok(run(&["shards", "verify", data.to_str().unwrap()]));

    // Every sample carries both regions; the band holds the start and the goal's pixels.
    let ds = open(&data);
    let samples = ds.read_samples(0).unwrap();
    assert!(!samples.is_empty());
    for s in &samples {
        let band = s.near_optimal.as_ref().expect("the band is stored");
        assert_eq!(band.delta, 0.05);
        assert!(band.cost >= s.start.distance(s.goal) - 1.0, "the band's cost is a path length");
        let px = |p: lodestar_world::Point| ((p.x * 64.0 / 201.0) as u32, (p.y * 64.0 / 201.0) as u32);
        for p in [s.start, s.goal] {
            let (x, y) = px(p);
            assert!(band.region.get(x, y), "sample {}: the band misses an end", s.ordinal);
        }
    }
    // The default config's shards do not carry it, and keep the hash they had.
    let plain = t.path().join("plain");
    generate(TINY, &plain);
    assert!(open(&plain).read_samples(0).unwrap().iter().all(|s| s.near_optimal.is_none()));

    // Augmented batches: the same for any thread count, resumable from a position, and
    // different from the unturned ones (the symmetry is drawn per sample).
    let n = 8;
    let one = batches(&ds, 1, true, Position::default(), n);
    let two = batches(&ds, 2, true, Position::default(), n);
    assert!(one.iter().zip(&two).all(|(a, b)| same(a, b)), "augmented batches depend on the thread count");
    let rest = batches(&ds, 2, true, one[3].next, n - 4);
    assert!(one[4..].iter().zip(&rest).all(|(a, b)| same(a, b)), "resuming changes the augmented batches");
    let unturned = batches(&ds, 1, false, Position::default(), n);
    assert!(one.iter().zip(&unturned).any(|(a, b)| a.map != b.map), "augmentation changed nothing");
    assert!(one.iter().zip(&unturned).all(|(a, b)| a.noise == b.noise), "augmentation must not move the noise");

    // Training on the band resumes bit-exactly.
    let ck = t.path().join("ck");
    ok(train(&config, &data, &ck, "straight", &[]));
    ok(train(&config, &data, &ck, "resumed", &["--steps", "2"]));
    ok(train(&config, &data, &ck, "resumed", &["--steps", "3", "--resume"]));
    assert!(
        files(&ck.join("straight/step-000003")) == files(&ck.join("resumed/step-000003")),
        "resumed weights differ"
    );

    // A dataset without the band is bad input, named, exit 3.
    let o = train(&config, &plain, &ck, "no-band", &[]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("near_optimal_region") && text(&o).contains("generation.near_optimal"), "{}", text(&o));

    // The evaluation scores against the band, and reports connectivity before the repair too.
    let out = t.path().join("eval");
    ok(run(&[
        "eval",
        "--config",
        config.to_str().unwrap(),
        "--checkpoint",
        ck.join("straight/step-000003").to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--runs",
        "2",
        "--rrt-star-tasks",
        "2",
    ]));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("eval.json")).unwrap()).unwrap();
    let set = &report["sets"][0];
    assert_eq!(set["target"], "near-optimal");
    for kind in ["rrt-union", "near-optimal"] {
        let iou = set["overlap"][kind]["iou"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&iou), "{kind}: {iou}");
    }
    assert_eq!(set["iou"], set["overlap"]["near-optimal"]["iou"]);
    let conn = &set["connectivity"];
    assert!(conn["predicted_raw"]["strict"].is_number());
    // The repair joins start and goal through free cells: at least as connected as before it.
    assert!(conn["predicted"]["strict"].as_f64().unwrap() >= conn["predicted_raw"]["strict"].as_f64().unwrap());
    // The oracle is the band itself, which always connects.
    assert_eq!(conn["oracle"]["strict"], 1.0);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("Target `near-optimal`") && md.contains("predicted_raw"), "{md}");
}

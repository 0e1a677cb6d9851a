//! A learning test (with a margin, not a timing): on a small generated dataset, 20 steps of the
//! `tiny` preset lift validation IoU on held-out maps clearly above the untrained generator's.
//! The schedule is the one that learns fastest on a CPU that we found: PathGAN-style pixel loss
//! (L1 × 100, as pix2pix), a generator learning rate of 2e-3, one discriminator step per
//! generator step, start and goal discs of radius 2.

use crate::common::TINY;

use std::process::Command;

fn config() -> String {
    let mut table: toml::Table = toml::from_str(&std::fs::read_to_string(TINY).unwrap()).unwrap();
    let families = toml::Value::Array(vec!["disks".into(), "rectangles".into()]);
    for (section, key, value) in [
        ("dataset", "num_shards", 10.into()),
        ("dataset", "maps_per_shard", 4.into()),
        ("dataset", "families", families),
        ("generation", "min_tasks", 8.into()),
        ("generation", "max_tasks", 12.into()),
        ("generation", "runs", 20.into()),
        ("model", "point_radius", 2.into()),
        ("training", "seed", 1.into()),
        ("training", "steps", 20.into()),
        ("training", "batch_size", 8.into()),
        ("training", "n_critic", 1.into()),
        ("training", "lr_generator", 0.002.into()),
        ("training", "pixel_loss", "l1".into()),
        ("training", "pixel_weight", 100.0.into()),
        ("training", "shuffle_window", 4.into()),
        ("training", "validation_samples", 64.into()),
        ("training", "log_every", 10.into()),
        ("training", "validate_every", 10.into()),
        ("training", "checkpoint_every", 20.into()),
    ] {
        let section = table.entry(section).or_insert_with(|| toml::Table::new().into());
        section.as_table_mut().unwrap().insert(key.into(), value);
    }
    toml::to_string(&table).unwrap()
}

#[test]
fn a_short_training_run_lifts_validation_iou_clearly_above_the_untrained_generator() {
    let t = tempfile::tempdir().unwrap();
    let cfg = t.path().join("learn.toml");
    std::fs::write(&cfg, config()).unwrap();
    let run = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_lodestar")).args(args).env("LODESTAR_LOG", "warn").output().unwrap();
        assert!(o.status.success(), "{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    };
    let data = t.path().join("data");
    let ck = t.path().join("ck");
    run(&["generate", "--config", cfg.to_str().unwrap(), "--out", data.to_str().unwrap()]);
    run(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--checkpoints",
        ck.to_str().unwrap(),
        "--run",
        "learn",
    ]);
    let metrics = std::fs::read_to_string(ck.join("learn/metrics.jsonl")).unwrap();
    let val: Vec<(u64, f64)> = metrics
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["kind"] == "val")
        .map(|v| (v["step"].as_u64().unwrap(), v["iou"].as_f64().unwrap()))
        .collect();
    assert_eq!(val.iter().map(|v| v.0).collect::<Vec<_>>(), vec![0, 10, 20], "{val:?}");
    let (untrained, trained) = (val[0].1, val[2].1);
    assert!(trained > untrained + 0.05, "validation IoU went from {untrained:.3} to {trained:.3} in 20 steps: {val:?}");
}

//! An independent client reads our shards: the Python `mcap` and `mcap-protobuf-support`
//! packages decode every sample through the schema stored in the file.

use lodestar_shards::{ShardOptions, ShardWriter};
use std::process::Command;

#[test]
fn python_mcap_decodes_every_sample() {
    let dir = tempfile::tempdir().unwrap();
    let samples = crate::common::samples(0, 2, 3);
    let mut w = ShardWriter::create(dir.path(), crate::common::info(0, 1, "h"), ShardOptions::default()).unwrap();
    for s in &samples {
        w.write(s).unwrap();
    }
    let done = w.finish().unwrap();
    let expected: Vec<serde_json::Value> = samples
        .iter()
        .cloned()
        .map(|s| s.quantized())
        .map(|s| {
            serde_json::json!({
                "ordinal": s.ordinal, "map_family": s.map_family,
                "map_width": s.grid.width(), "map_height": s.grid.height(),
                "start": [s.start.x, s.start.y], "goal": [s.goal.x, s.goal.y],
                "runs_attempted": s.runs_attempted, "runs_failed": s.runs_failed,
                "paths": s.paths.len(), "first_point": [s.paths[0][0].x, s.paths[0][0].y],
                "region_cells": s.region.count(), "obstacle_cells": s.grid.cells().iter().filter(|c| **c).count(),
                "near_optimal_cells": s.near_optimal.as_ref().map_or(0, |n| n.region.count()),
                "near_optimal_delta": s.near_optimal.as_ref().map_or(0.0, |n| n.delta),
            })
        })
        .collect();
    let exp = dir.path().join("expected.json");
    std::fs::write(&exp, serde_json::to_vec(&serde_json::json!({ "samples": expected })).unwrap()).unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/python/check_shard.py");
    let out = Command::new("python3").arg(script).arg(&done.path).arg(&exp).output().expect("python3 runs");
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(
        out.status.success(),
        "the Python MCAP client failed (CI installs it: pip install mcap mcap-protobuf-support):\n{text}"
    );
    assert!(text.contains("6 samples decoded and matched"), "{text}");
    assert!(text.contains("3 with the near-optimal band"), "{text}");
}

//! Helpers the end-to-end tests share: the binary with a quiet, engine-free environment, output
//! checks, and the loader's view of a dataset folder. Each test file uses a subset.
#![allow(dead_code)]

use lodestar_shards::{Dataset, LocalDir, SharedStore};
use lodestar_trainer::Batch;
use std::path::Path;
use std::process::{Command, Output};
use std::sync::Arc;

/// The `lodestar` binary, logging warnings only, with no Slurm or Kubernetes index in its
/// environment.
pub fn lodestar() -> Command {
    quiet(Command::new(env!("CARGO_BIN_EXE_lodestar")))
}

/// Quiet logs, and no scheduler variables from the test's own environment (for a command that
/// runs the binary through another program).
pub fn quiet(mut c: Command) -> Command {
    c.env("LODESTAR_LOG", "warn").env_remove("SLURM_ARRAY_TASK_ID").env_remove("JOB_COMPLETION_INDEX");
    c
}

pub fn run(args: &[&str]) -> Output {
    lodestar().args(args).output().expect("runs")
}

pub fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

pub fn ok(o: Output) -> Output {
    assert!(o.status.success(), "{}", text(&o));
    o
}

/// A dataset folder opened as the trainer opens it.
pub fn open(data: &Path) -> Arc<Dataset> {
    let store: SharedStore = Arc::new(LocalDir::new(data));
    Arc::new(Dataset::open(store).unwrap())
}

/// Whether two batches hold the same tensors and the same next position.
pub fn same(a: &Batch, b: &Batch) -> bool {
    a.map == b.map && a.point == b.point && a.noise == b.noise && a.region == b.region && a.next == b.next
}

/// The steps of the `train` lines of a `metrics.jsonl`, in order.
pub fn train_steps(metrics: &str) -> Vec<u64> {
    metrics
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["kind"] == "train")
        .map(|v| v["step"].as_u64().unwrap())
        .collect()
}

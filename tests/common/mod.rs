//! Helpers the end-to-end tests share: the binary with a quiet, engine-free environment, the
//! small config, output checks, and the loader's view of a dataset folder.

use lodestar_shards::{Dataset, LocalDir, SharedStore};
use lodestar_trainer::Batch;
use std::path::Path;
use std::process::{Command, Output};
use std::sync::Arc;

/// The small config most tests start from: three shards of 32² maps, the `tiny` model.
pub const TINY: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../pipeline/tiny.toml");

/// The TOML of the config at `base` with each `section.key` set to a value written as TOML
/// (`"30000"`, `"true"`, `"\"connect\""`). It edits the parsed table, so an edit naming no
/// section fails here, where a text replacement that matched nothing would pass unnoticed.
pub fn config_with(base: &str, edits: &[(&str, &str)]) -> String {
    let mut table: toml::Table = toml::from_str(&std::fs::read_to_string(base).unwrap()).unwrap();
    for &(key, value) in edits {
        let (section, field) = key.rsplit_once('.').unwrap_or_else(|| panic!("{key}: expected section.key"));
        let value = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .unwrap_or_else(|e| panic!("{key} = {value}: not a TOML value: {e}"))
            .remove("v")
            .unwrap();
        let mut t = &mut table;
        for part in section.split('.') {
            t = t.get_mut(part).and_then(|v| v.as_table_mut()).unwrap_or_else(|| panic!("{base} has no [{section}]"));
        }
        t.insert(field.to_owned(), value);
    }
    toml::to_string(&table).unwrap()
}

/// [`config_with`] written to `path`, which it returns.
pub fn write_config(path: std::path::PathBuf, base: &str, edits: &[(&str, &str)]) -> std::path::PathBuf {
    std::fs::write(&path, config_with(base, edits)).unwrap();
    path
}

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

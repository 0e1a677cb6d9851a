//! The retrain cycle: promotion both ways, the lock, and a cycle killed mid-way that converges
//! to the same state when run again.

use crate::common::{TINY, text, write_config};
use std::path::Path;
use std::process::{Command, Output};

fn retrain(workdir: &Path, config: &Path, fault: Option<&str>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_lodestar"));
    c.env("LODESTAR_LOG", "warn").env_remove("SLURM_ARRAY_TASK_ID").env_remove("JOB_COMPLETION_INDEX");
    if let Some(f) = fault {
        c.env("LODESTAR_FAULT", f);
    }
    c.args(["retrain", "--config", config.to_str().unwrap(), "--workdir", workdir.to_str().unwrap(), "--jobs", "2"])
        .output()
        .unwrap()
}

fn ok(o: Output) -> String {
    assert!(o.status.success(), "{}", text(&o));
    text(&o)
}

fn state(workdir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(workdir.join("checkpoints/retrain/retrain.json")).unwrap()).unwrap()
}

fn with_min_improvement(dir: &Path, v: f64) -> std::path::PathBuf {
    write_config(dir.join(format!("retrain-{v}.toml")), TINY, &[("retrain.min_improvement", &format!("{v:?}"))])
}

#[test]
fn cycles_promote_only_better_candidates_and_a_second_cycle_is_locked_out() {
    let t = tempfile::tempdir().unwrap();
    let w = t.path().join("w");
    let out = ok(retrain(&w, Path::new(TINY), None));
    assert!(out.contains("cycle 0") && out.contains("→ promoted"), "{out}");
    assert_eq!(std::fs::read_to_string(w.join("checkpoints/retrain/best")).unwrap().trim(), "step-000002");
    // A candidate that must beat the promoted one by 2 (impossible for a share): kept out.
    let out = ok(retrain(&w, &with_min_improvement(t.path(), 2.0), None));
    assert!(out.contains("cycle 1") && out.contains("not promoted"), "{out}");
    assert_eq!(std::fs::read_to_string(w.join("checkpoints/retrain/best")).unwrap().trim(), "step-000002");
    assert!(w.join("shards/tiny/cycle-001/manifest.json").is_file(), "the dataset grows by a part per cycle");
    // Any candidate is better by more than −2: promoted, trained from the promoted step 2.
    let out = ok(retrain(&w, &with_min_improvement(t.path(), -2.0), None));
    assert!(out.contains("cycle 2") && out.contains("→ promoted") && out.contains("3 parts"), "{out}");
    assert_eq!(std::fs::read_to_string(w.join("checkpoints/retrain/best")).unwrap().trim(), "step-000004");
    let s = state(&w);
    assert_eq!(s["completed_cycles"], 3);
    let promoted: Vec<bool> =
        s["history"].as_array().unwrap().iter().map(|h| h["promoted"].as_bool().unwrap()).collect();
    assert_eq!(promoted, vec![true, false, true]);
    assert_eq!(std::fs::read_to_string(w.join("checkpoints/leaderboard.jsonl")).unwrap().lines().count(), 3);
    // A second cycle while one holds the lock: refused, nothing changes.
    let lock = std::fs::File::options().write(true).open(w.join("checkpoints/retrain/retrain.lock")).unwrap();
    lock.try_lock().unwrap();
    let o = retrain(&w, Path::new(TINY), None);
    assert_eq!(o.status.code(), Some(75), "EX_TEMPFAIL for a scheduler: {}", text(&o));
    assert!(text(&o).contains("another retrain cycle"), "{}", text(&o));
    assert_eq!(state(&w), s);
}

#[test]
fn a_cycle_killed_mid_training_converges_when_run_again() {
    let t = tempfile::tempdir().unwrap();
    let (a, b) = (t.path().join("a"), t.path().join("b"));
    ok(retrain(&a, Path::new(TINY), None));
    let killed = retrain(&b, Path::new(TINY), Some("abort-in-checkpoint@2"));
    assert!(
        !killed.status.success() && killed.status.code().is_none(),
        "LODESTAR_FAULT did not kill it: the hook needs a build with --features \
         lodestar-cli/fault-injection, as scripts/test.sh makes\n{}",
        text(&killed)
    );
    assert_eq!(state_or_default(&b), serde_json::Value::Null, "a killed cycle records nothing");
    ok(retrain(&b, Path::new(TINY), None));
    assert_eq!(state(&a), state(&b));
    for f in ["generator.safetensors", "optimizer.safetensors"] {
        let p = |w: &Path| std::fs::read(w.join("checkpoints/retrain/step-000002").join(f)).unwrap();
        assert!(p(&a) == p(&b), "{f} differs after the interrupted cycle");
    }
}

fn state_or_default(w: &Path) -> serde_json::Value {
    std::fs::read(w.join("checkpoints/retrain/retrain.json"))
        .map_or(serde_json::Value::Null, |b| serde_json::from_slice(&b).unwrap())
}

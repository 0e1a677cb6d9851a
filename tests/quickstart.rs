//! The README cannot drift from the program: this runs the README's own quickstart lines (read
//! from README.md, not copied) in a fresh folder, and `lodestar run` end to end on the tiny
//! config, checking that every stage's outputs exist, verify and agree.

use crate::common::TINY;

use std::path::Path;
use std::process::Command;

const README: &str = include_str!("../README.md");

fn quickstart_lines() -> Vec<Vec<String>> {
    let section = &README[README.find("## Quickstart").expect("a Quickstart section")..];
    let block = section.split("```").nth(1).expect("a code block");
    block
        .lines()
        .filter(|l| l.starts_with("lodestar "))
        .map(|l| l.split(" # ").next().unwrap().split_whitespace().skip(1).map(str::to_owned).collect())
        .collect()
}

fn lodestar(dir: &Path, args: &[String]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_lodestar"))
        .args(args)
        .current_dir(dir)
        .env("LODESTAR_LOG", "warn")
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("JOB_COMPLETION_INDEX")
        .output()
        .unwrap()
}

#[test]
fn the_readme_quickstart_runs_as_written() {
    let t = tempfile::tempdir().unwrap();
    let maps = t.path().join("maps");
    std::fs::create_dir_all(&maps).unwrap();
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../crates/world/tests/fixtures");
    for f in ["brc000d.map", "tiny.png"] {
        std::fs::copy(fixtures.join(f), maps.join(f)).unwrap();
    }
    let lines = quickstart_lines();
    assert!(lines.len() >= 8, "the quickstart shrank to {} lines", lines.len());
    for args in &lines {
        let o = lodestar(t.path(), args);
        assert!(
            o.status.success(),
            "README line `lodestar {}` failed:\n{}{}",
            args.join(" "),
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
    }
    for f in ["sample.png", "plan.png", "guided.png", "checkpoints/leaderboard.jsonl", "checkpoints/first/latest"] {
        assert!(t.path().join(f).exists(), "{f} missing after the quickstart");
    }
}

#[test]
fn lodestar_run_goes_through_every_stage_and_a_rerun_changes_nothing() {
    let t = tempfile::tempdir().unwrap();
    let args: Vec<String> = ["run", "--config", TINY, "--workdir", "."].iter().map(|s| s.to_string()).collect();
    let o = lodestar(t.path(), &args);
    let out = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{out}");
    assert!(out.contains("| connectivity (strict / paper) |") && out.contains("| dataset | 24 samples"), "{out}");
    for data in ["shards/tiny", "shards/tiny-eval"] {
        let v = lodestar(t.path(), &["shards".into(), "verify".into(), data.into()]);
        assert!(v.status.success(), "{data} does not verify");
    }
    let latest = std::fs::read_to_string(t.path().join("checkpoints/tiny/latest")).unwrap();
    let ck = t.path().join("checkpoints/tiny").join(latest.trim());
    let meta: serde_json::Value = serde_json::from_slice(&std::fs::read(ck.join("meta.json")).unwrap()).unwrap();
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(t.path().join("shards/tiny/manifest.json")).unwrap()).unwrap();
    assert_eq!(meta["step"], 3);
    assert_eq!(meta["dataset"]["total_samples"], manifest["total_samples"]);
    let eval: serde_json::Value = serde_json::from_slice(&std::fs::read(ck.join("eval/eval.json")).unwrap()).unwrap();
    assert_eq!(eval["step"], 3);
    assert!(eval["sets"][0]["location"].as_str().unwrap().contains("tiny-eval"));
    let board = t.path().join("checkpoints/leaderboard.jsonl");
    assert_eq!(std::fs::read_to_string(&board).unwrap().lines().count(), 1);
    let before = std::fs::read(ck.join("eval/eval.json")).unwrap();
    let o = lodestar(t.path(), &args);
    assert!(o.status.success());
    assert_eq!(std::fs::read(ck.join("eval/eval.json")).unwrap(), before, "a rerun re-evaluated");
    assert_eq!(std::fs::read_to_string(&board).unwrap().lines().count(), 1, "a rerun appended to the leaderboard");
}

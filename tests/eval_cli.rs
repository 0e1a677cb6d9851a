//! End-to-end evaluation: baselines that must hold, identical reruns, plots, the leaderboard,
//! and the bad inputs of `lodestar eval`.

use crate::common::{TINY, lodestar, ok, text, write_config};
use std::path::{Path, PathBuf};
use std::process::Output;

/// A tiny dataset and a one-step checkpoint of it; the eval config asks for enough RRT*
/// iterations that uniform RRT* gets near the optimum.
fn setup(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let data = dir.join("data");
    ok(lodestar().args(["generate", "--config", TINY, "--out", data.to_str().unwrap()]).output().unwrap());
    let ck = dir.join("ck");
    ok(lodestar()
        .args(["train", "--config", TINY, "--data", data.to_str().unwrap(), "--checkpoints", ck.to_str().unwrap()])
        .args(["--run", "r", "--steps", "1"])
        .output()
        .unwrap());
    let edits = [
        ("evaluation.rrt_star_iterations", "30000"),
        ("evaluation.paper_iterations", "30000"),
        ("evaluation.runs", "6"),
    ];
    let cfg = write_config(dir.join("eval.toml"), TINY, &edits);
    (data, ck.join("r/step-000001"), cfg)
}

fn eval(cfg: &Path, ck: &Path, data: &Path, out: &Path, extra: &[&str]) -> Output {
    lodestar()
        .args(["eval", "--config", cfg.to_str().unwrap(), "--checkpoint", ck.to_str().unwrap()])
        .args(["--data", data.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(extra)
        .output()
        .unwrap()
}

/// eval.json without its wall-clock figures (every key naming seconds, and the method whose
/// sampler switches by the clock) and output paths.
fn timeless(v: &serde_json::Value) -> serde_json::Value {
    match v {
        serde_json::Value::Object(m) => serde_json::Value::Object(
            m.iter()
                .filter(|(k, _)| !k.contains("seconds") && *k != "predicted_concurrent")
                .map(|(k, v)| (k.clone(), timeless(v)))
                .collect(),
        ),
        serde_json::Value::Array(a) => serde_json::Value::Array(a.iter().map(timeless).collect()),
        other => other.clone(),
    }
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

#[test]
fn oracle_bounds_hold_reruns_are_identical_and_plots_are_pngs() {
    let t = tempfile::tempdir().unwrap();
    let (data, ck, cfg) = setup(t.path());
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../crates/world/tests/fixtures");
    let maps_dir = t.path().join("maps");
    std::fs::create_dir_all(&maps_dir).unwrap();
    for f in ["brc000d.map", "tiny.png"] {
        std::fs::copy(fixtures.join(f), maps_dir.join(f)).unwrap();
    }
    let maps = maps_dir.to_str().unwrap();
    let (a, b) = (t.path().join("a"), t.path().join("b"));
    ok(eval(&cfg, &ck, &data, &a, &["--data-unseen", maps]));
    // The run's folder stands for its latest checkpoint (the same one here).
    ok(eval(&cfg, ck.parent().unwrap(), &data, &b, &["--data-unseen", maps]));
    let (ja, jb) = (json(&a.join("eval.json")), json(&b.join("eval.json")));
    assert_eq!(timeless(&ja), timeless(&jb), "reruns differ beyond wall-clock fields");
    let test = &ja["sets"][0];
    assert_eq!(test["connectivity"]["oracle"]["strict"], 1.0, "the ground truth must connect every task");
    // The paper's figure: the ground-truth region speeds step-5 RRT* up.
    let oracle = test["rrt_star"]["oracle_paper"]["near_optimal"]["0.05"]["speedups"]["uniform_paper"]["iterations"]
        .as_f64()
        .unwrap();
    assert!(oracle > 1.0, "the oracle region should speed RRT* up, got ×{oracle}");
    // Every method is compared on the same tasks against every uniform planner, the strongest
    // named; against itself a planner's speedup is exactly 1.
    let strongest = test["rrt_star"]["uniform"]["near_optimal"]["0.01"]["strongest_by_seconds"].as_str().unwrap();
    assert!(["uniform", "informed", "uniform_paper", "exact"].contains(&strongest), "{strongest}");
    for m in [
        "uniform",
        "informed",
        "uniform_paper",
        "predicted",
        "predicted_paper",
        "oracle",
        "oracle_paper",
        "corridor",
        "predicted_end_to_end",
        "predicted_paper_end_to_end",
        "predicted_concurrent",
        "exact",
    ] {
        let n = &test["rrt_star"][m]["near_optimal"]["0.01"];
        assert!(n["reached_share"].as_f64().is_some(), "{m}: {n}");
        let runs = test["rrt_star"][m]["runs"].as_u64().unwrap();
        assert_eq!(n["iterations"]["runs"].as_u64(), Some(runs), "{m}: failure-aware figures count every run");
    }
    // The exact planner answers every query of these small maps within its budget, at c*.
    assert_eq!(test["exact"]["finished_share"], 1.0, "{}", test["exact"]);
    assert_eq!(test["rrt_star"]["exact"]["near_optimal"]["0.01"]["reached_share"], 1.0);
    // End to end counts the prediction: the same runs as the planner alone, each later by its
    // task's prediction, so never sooner and reaching no more often.
    let p = &ja["prediction"];
    assert_eq!((p["batch"].as_u64(), p["threads"].as_u64()), (Some(1), Some(1)), "{p}");
    assert!(p["p50_seconds"].as_f64().unwrap() > 0.0 && p["p99_seconds"].as_f64() >= p["p50_seconds"].as_f64());
    for (alone, whole) in [("predicted", "predicted_end_to_end"), ("predicted_paper", "predicted_paper_end_to_end")] {
        let (a, w) = (&test["rrt_star"][alone], &test["rrt_star"][whole]);
        assert_eq!(a["runs"], w["runs"]);
        assert_eq!(a["near_optimal"]["0.01"]["nodes"], w["near_optimal"]["0.01"]["nodes"], "the same runs");
        let first = |x: &serde_json::Value| x["first_seconds"]["q1"].as_f64().unwrap_or(f64::INFINITY);
        assert!(first(w) > first(a), "{whole} must be later than {alone}");
    }
    assert!(std::fs::read_to_string(a.join("report.md")).unwrap().contains("End to end"));
    let own = &test["rrt_star"]["informed"]["near_optimal"]["0.01"]["speedups"]["informed"];
    assert_eq!(own["iterations"].as_f64(), Some(1.0), "{own}");
    assert!(test["rrt_star_groups"].as_object().unwrap().keys().any(|k| k == "hard" || k == "easy"));
    // Imported maps group by family; the per-map rows stay in eval.json.
    let unseen = &ja["sets"][1];
    assert!(unseen["per_family"].as_object().unwrap().keys().all(|k| k.starts_with("imported:")));
    assert_eq!(unseen["per_map"].as_object().unwrap().len(), 2, "{}", unseen["per_map"]);
    assert!(test["iou"].as_f64().unwrap() >= 0.0 && ja["sets"][1]["tasks"].as_u64().unwrap() > 0);
    for png in ["convergence.png", "predictions.png", "box_first_cost_ratio.png", "box_near_iterations.png"] {
        let bytes = std::fs::read(a.join("plots").join(png)).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
    }
    assert!(std::fs::read_to_string(a.join("report.md")).unwrap().contains("| oracle |"));
    // Two evaluations → two leaderboard lines (beside the run folder), and the ranked table.
    let board = ck.parent().unwrap().parent().unwrap().join("leaderboard.jsonl");
    assert_eq!(std::fs::read_to_string(&board).unwrap().lines().count(), 2);
    let o = ok(lodestar().args(["leaderboard", "--file", board.to_str().unwrap()]).output().unwrap());
    assert!(text(&o).contains("| 1 |") && !text(&o).contains("| 2 |"), "one row per checkpoint and set: {}", text(&o));
    // --checkpoints skips what was evaluated on the same set.
    let pattern = format!("{}/step-*", ck.parent().unwrap().display());
    let o = ok(lodestar()
        .args(["eval", "--config", cfg.to_str().unwrap(), "--checkpoints", &pattern, "--data", data.to_str().unwrap()])
        .output()
        .unwrap());
    assert!(text(&o).contains("step-000001"), "{}", text(&o));
    let o = ok(lodestar()
        .args(["eval", "--config", cfg.to_str().unwrap(), "--checkpoints", &pattern, "--data", data.to_str().unwrap()])
        .output()
        .unwrap());
    assert!(text(&o).contains("already evaluated"), "{}", text(&o));
}

#[test]
fn bad_checkpoints_and_maps_are_named_and_nothing_is_appended() {
    let t = tempfile::tempdir().unwrap();
    let (data, ck, cfg) = setup(t.path());
    let board = t.path().join("board.jsonl");
    // A checkpoint with a tensor missing.
    let broken = copy_checkpoint(&ck, &t.path().join("broken"));
    let g = broken.join("generator.safetensors");
    let len = std::fs::metadata(&g).unwrap().len();
    std::fs::write(&g, &std::fs::read(&g).unwrap()[..(len / 2) as usize]).unwrap();
    let o = eval(&cfg, &broken, &data, &t.path().join("o1"), &["--leaderboard", board.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("generator.safetensors"), "{}", text(&o));
    // A map folder with an unreadable map.
    let maps = t.path().join("maps");
    std::fs::create_dir_all(&maps).unwrap();
    std::fs::write(maps.join("bad.map"), "type octile\nheight 3\nwidth x\nmap\n").unwrap();
    let o = eval(
        &cfg,
        &ck,
        &data,
        &t.path().join("o2"),
        &["--data-unseen", maps.to_str().unwrap(), "--leaderboard", board.to_str().unwrap()],
    );
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("bad.map"), "{}", text(&o));
    // A checkpoint whose meta.json asks for a point radius of 3·10⁶ pixels (it once looped for
    // minutes): refused by eval and plan, naming the file and the key.
    let huge = copy_checkpoint(&ck, &t.path().join("huge"));
    let meta_path = huge.join("meta.json");
    let mut meta = json(&meta_path);
    meta["model"]["point_radius"] = serde_json::json!(3_000_000);
    std::fs::write(&meta_path, serde_json::to_vec(&meta).unwrap()).unwrap();
    let o = eval(&cfg, &huge, &data, &t.path().join("o3"), &["--leaderboard", board.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("meta.json") && text(&o).contains("model.point_radius"), "{}", text(&o));
    let map = t.path().join("open.png");
    image_free(&map);
    let o = lodestar()
        .args(["plan", "--map", map.to_str().unwrap(), "--start", "2.5,2.5", "--goal", "40.5,40.5"])
        .args(["--checkpoint", huge.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("model.point_radius"), "{}", text(&o));
    assert!(!board.exists(), "a failed evaluation must not touch the leaderboard");
    // A checkpoint that is not a run's step (a shipped model) writes its leaderboard line beside
    // its report, not into the working directory.
    let shipped = copy_checkpoint(&ck, &t.path().join("models/shipped"));
    ok(lodestar()
        .current_dir(t.path())
        .args(["eval", "--config", cfg.to_str().unwrap(), "--checkpoint", "models/shipped"])
        .args(["--data", data.to_str().unwrap(), "--max-tasks", "2", "--rrt-star-tasks", "1", "--runs", "1"])
        .output()
        .unwrap());
    assert!(shipped.join("eval/leaderboard.jsonl").is_file(), "the line goes beside the report");
    assert!(!t.path().join("leaderboard.jsonl").exists(), "nothing is written into the working directory");
}

/// A copy of a checkpoint folder, to spoil.
fn copy_checkpoint(ck: &Path, to: &Path) -> PathBuf {
    std::fs::create_dir_all(to).unwrap();
    for f in std::fs::read_dir(ck).unwrap() {
        let f = f.unwrap();
        std::fs::copy(f.path(), to.join(f.file_name())).unwrap();
    }
    to.to_owned()
}

/// An all-free 48×48 map picture.
fn image_free(path: &Path) {
    image::GrayImage::from_pixel(48, 48, image::Luma([255])).save(path).unwrap();
}

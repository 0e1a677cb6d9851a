//! End-to-end: the `lodestar` binary's planning and map commands, and their errors.

mod common;

use common::{run as lodestar, text};
use std::path::Path;

fn sample_map(dir: &Path) -> String {
    let map = dir.join("map.png");
    let o = lodestar(&[
        "maps",
        "sample",
        "--family",
        "corridors",
        "--seed",
        "4",
        "--png",
        dir.join("pic.png").to_str().unwrap(),
        "--map-out",
        map.to_str().unwrap(),
        "--json",
        dir.join("tasks.json").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(image_ok(&dir.join("pic.png")));
    map.to_str().unwrap().to_owned()
}

fn image_ok(p: &Path) -> bool {
    std::fs::read(p).map(|b| b.starts_with(b"\x89PNG\r\n\x1a\n")).unwrap_or(false)
}

fn first_task(dir: &Path) -> (String, String) {
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("tasks.json")).unwrap()).unwrap();
    let t = &doc["tasks"][0];
    let p = |v: &serde_json::Value| format!("{},{}", v["x"].as_f64().unwrap(), v["y"].as_f64().unwrap());
    (p(&t["start"]), p(&t["goal"]))
}

#[test]
fn plan_on_a_sampled_map_with_every_planner() {
    let dir = tempfile::tempdir().unwrap();
    let map = sample_map(dir.path());
    let (s, g) = first_task(dir.path());
    // A region picture: the whole map (green), for heuristic RRT*.
    let region = dir.path().join("region.png");
    let img = image::RgbImage::from_pixel(64, 64, image::Rgb([0, 255, 0]));
    img.save(&region).unwrap();
    for planner in ["rrt", "rrt-star", "informed-rrt-star", "heuristic-rrt-star", "heuristic-informed-rrt-star"] {
        let json = dir.path().join(format!("{planner}.json"));
        let png = dir.path().join(format!("{planner}.png"));
        let o = lodestar(&[
            "plan",
            "--map",
            &map,
            "--start",
            &s,
            "--goal",
            &g,
            "--planner",
            planner,
            "--region",
            region.to_str().unwrap(),
            "--max-iterations",
            "20000",
            "--optimum",
            "--json",
            json.to_str().unwrap(),
            "--png",
            png.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{planner}: {}", text(&o));
        assert!(text(&o).contains("path found"), "{}", text(&o));
        let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        let cost = doc["result"]["cost"].as_f64().unwrap();
        let optimum = doc["optimum"].as_f64().unwrap();
        assert!(cost >= optimum - 1e-9, "{planner}: cost {cost} below optimum {optimum}");
        assert_eq!(doc["planner"], planner, "the JSON names the planner by its CLI name");
        assert!(image_ok(&png));
    }
}

#[test]
fn the_default_planner_gives_a_near_optimal_path_and_times_its_improvements() {
    let dir = tempfile::tempdir().unwrap();
    let map = sample_map(dir.path());
    let (s, g) = first_task(dir.path());
    let json = dir.path().join("plan.json");
    let o =
        lodestar(&["plan", "--map", &map, "--start", &s, "--goal", &g, "--optimum", "--json", json.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let out = text(&o);
    assert!(out.starts_with("informed-rrt-star: path found"), "{out}");
    assert!(out.contains("first path:") && out.contains("last improvement:"), "{out}");
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(doc["planner"], "informed-rrt-star");
    assert!((doc["options"]["step"].as_f64().unwrap() - 0.2 * 201f64.hypot(201.0)).abs() < 1e-9, "OMPL's range");
    assert_eq!(doc["rrt_star"]["time_limit"], 0.25);
    let (cost, optimum) = (doc["result"]["cost"].as_f64().unwrap(), doc["optimum"].as_f64().unwrap());
    // A quarter second of Informed RRT* at OMPL's range on a 201×201 map: well inside 1.05×
    // (scripts/plan-quality.py measures the medians over all five families and MovingAI).
    assert!(cost >= optimum - 1e-9 && cost <= 1.05 * optimum, "cost {cost}, optimum {optimum}");
    let history = doc["result"]["history"].as_array().unwrap();
    assert!(history.len() > 1, "the path improved after the first one");
}

#[test]
fn bad_queries_fail_cleanly_with_code_3() {
    let dir = tempfile::tempdir().unwrap();
    let map = sample_map(dir.path());
    let cases: [(&[&str], &str); 5] = [
        (&["--start", "-1,5", "--goal", "100.5,100.5"], "off the map"),
        (&["--start", "5.5,5.5", "--goal", "500,5"], "off the map"),
        (&["--start", "5.5,5.5", "--goal", "1e400,5"], "finite"),
        (&["--start", "5.5,5.5", "--goal", "100.5,100.5", "--planner", "heuristic-rrt-star"], "needs --region"),
        (&["--start", "abc", "--goal", "1,1"], "expected X,Y"),
    ];
    for (extra, want) in cases {
        let mut args = vec!["plan", "--map", &map];
        args.extend_from_slice(extra);
        let o = lodestar(&args);
        assert!(!o.status.success());
        assert!(text(&o).contains(want), "{extra:?}: {}", text(&o));
        assert!(!text(&o).contains("panicked"));
    }
    // An obstacle start, on a map we make: a wall splits it, so the goal is also unreachable.
    let walled = dir.path().join("walled.png");
    let mut img = image::GrayImage::from_pixel(50, 50, image::Luma([255]));
    for y in 0..50 {
        img.put_pixel(25, y, image::Luma([0]));
    }
    img.save(&walled).unwrap();
    let w = walled.to_str().unwrap();
    let o = lodestar(&["plan", "--map", w, "--start", "25.5,3.5", "--goal", "40.5,40.5"]);
    assert_eq!(o.status.code(), Some(3));
    assert!(text(&o).contains("inside obstacle cell (25, 3)"), "{}", text(&o));
    let o = lodestar(&["plan", "--map", w, "--start", "5.5,5.5", "--goal", "40.5,40.5"]);
    assert_eq!(o.status.code(), Some(3));
    assert!(text(&o).contains("cannot be reached"), "{}", text(&o));
    let o = lodestar(&[
        "plan",
        "--map",
        dir.path().join("missing.map").to_str().unwrap(),
        "--start",
        "1,1",
        "--goal",
        "2,2",
    ]);
    assert_eq!(o.status.code(), Some(3));
    assert!(text(&o).contains("missing.map"), "{}", text(&o));
}

#[test]
fn iteration_cap_is_reported_not_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let map = sample_map(dir.path());
    let (s, g) = first_task(dir.path());
    let o =
        lodestar(&["plan", "--map", &map, "--start", &s, "--goal", &g, "--planner", "rrt", "--max-iterations", "1"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("no path within the cap of 1 iterations"), "{}", text(&o));
}

#[test]
fn plan_reads_movingai_maps() {
    let map = concat!(env!("CARGO_MANIFEST_DIR"), "/../world/tests/fixtures/brc000d.map");
    // Two free cells of brc000d found by inspection of the file.
    let grid = lodestar_world::load_map(Path::new(map), Default::default()).unwrap();
    let comps = grid.components();
    let largest = (0..comps.sizes().len()).max_by_key(|&i| comps.sizes()[i]).unwrap() as u32;
    let free: Vec<(u32, u32)> = (0..grid.height())
        .flat_map(|y| (0..grid.width()).map(move |x| (x, y)))
        .filter(|&(x, y)| comps.label_of(lodestar_world::Point::new(x as f64 + 0.5, y as f64 + 0.5)) == Some(largest))
        .collect();
    let (a, b) = (free[0], free[free.len() - 1]);
    let o = lodestar(&[
        "plan",
        "--map",
        map,
        "--start",
        &format!("{}.5,{}.5", a.0, a.1),
        "--goal",
        &format!("{}.5,{}.5", b.0, b.1),
        "--planner",
        "rrt",
        "--max-iterations",
        "200000",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("path found"), "{}", text(&o));
}

/// Every model shipped under models/ loads (its meta.json's read-out included), predicts a
/// non-empty region on a corridors map, and guides heuristic Informed RRT* to a near-optimal path.
#[test]
fn every_shipped_model_answers_a_query() {
    let models = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models"));
    let dir = tempfile::tempdir().unwrap();
    let map = sample_map(dir.path());
    let (s, g) = first_task(dir.path());
    let mut shipped: Vec<_> =
        std::fs::read_dir(models).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()).collect();
    shipped.sort();
    assert!(!shipped.is_empty(), "no model under {}", models.display());
    for model in shipped {
        let json = dir.path().join("guided.json");
        let (model_arg, json_arg) = (model.to_str().unwrap(), json.to_str().unwrap());
        let guided: [&str; 5] = ["--planner", "heuristic-informed-rrt-star", "--checkpoint", model_arg, "--optimum"];
        let query: [&str; 9] = ["plan", "--map", &map, "--start", &s, "--goal", &g, "--json", json_arg];
        let o = lodestar(&[&query[..], &guided[..]].concat());
        let out = text(&o);
        assert!(o.status.success(), "{}: {out}", model.display());
        let pixels: u32 = out
            .lines()
            .find_map(|l| l.strip_prefix("region: ")?.split(' ').next()?.parse().ok())
            .unwrap_or_else(|| panic!("{}: no region line in {out}", model.display()));
        assert!(pixels > 0, "{}: an empty region", model.display());
        assert!(out.contains("path found"), "{}: {out}", model.display());
        let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        let (cost, optimum) = (doc["result"]["cost"].as_f64().unwrap(), doc["optimum"].as_f64().unwrap());
        assert!(cost >= optimum - 1e-9 && cost <= 1.1 * optimum, "{}: cost {cost}, optimum {optimum}", model.display());
    }
}

/// A 100×100 map split by a wall at x = 50 with a 10-cell gap at y ∈ [40, 50).
fn gap_map(dir: &Path) -> String {
    let path = dir.join("gap.png");
    let mut img = image::GrayImage::from_pixel(100, 100, image::Luma([255]));
    for y in (0..100).filter(|y| !(40..50).contains(y)) {
        img.put_pixel(50, y, image::Luma([0]));
    }
    img.save(&path).unwrap();
    path.to_str().unwrap().to_owned()
}

#[test]
fn a_car_plans_through_the_gap_with_its_footprint_clear() {
    let dir = tempfile::tempdir().unwrap();
    let map = gap_map(dir.path());
    for (motion, planner) in
        [("reeds-shepp", "hybrid-informed"), ("dubins", "hybrid-a-star"), ("reeds-shepp", "informed-rrt-star")]
    {
        let json = dir.path().join(format!("{motion}-{planner}.json"));
        let png = dir.path().join(format!("{motion}-{planner}.png"));
        let o = lodestar(&[
            "plan",
            "--map",
            &map,
            "--robot",
            "car",
            "--motion",
            motion,
            "--planner",
            planner,
            "--start",
            "20.5,20.5,0",
            "--goal",
            "80.5,80.5,1.5",
            "--time",
            "2",
            "--json",
            json.to_str().unwrap(),
            "--png",
            png.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{motion} {planner}: {}", text(&o));
        assert!(text(&o).contains(&format!("{}: path found", planner)), "{}", text(&o));
        assert!(image_ok(&png));
        let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        let poses = doc["poses"].as_array().unwrap();
        let at =
            |p: &serde_json::Value| (p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap(), p["theta"].as_f64().unwrap());
        let (first, last) = (at(&poses[0]), at(poses.last().unwrap()));
        assert!((first.0 - 20.5).abs() < 1e-9 && (first.1 - 20.5).abs() < 1e-9 && first.2.abs() < 1e-9);
        assert!((last.0 - 80.5).abs() < 1e-6 && (last.1 - 80.5).abs() < 1e-6 && (last.2 - 1.5).abs() < 1e-6);
        // The reference point crosses the wall's column only inside the gap.
        for p in poses.iter().map(at).filter(|p| (50.0..51.0).contains(&p.0)) {
            assert!((40.0..50.0).contains(&p.1), "{motion} {planner}: crosses the wall at {p:?}");
        }
        let cost = doc["cost"].as_f64().unwrap();
        assert!(cost >= 60.0 * 2f64.sqrt(), "{cost} is below the straight-line distance");
        if motion == "dubins" {
            assert_eq!(doc["reverses"], serde_json::json!(false));
        }
    }
}

#[test]
fn bad_car_queries_name_the_input_with_code_3() {
    let dir = tempfile::tempdir().unwrap();
    let map = gap_map(dir.path());
    let base = ["plan", "--map", map.as_str(), "--robot", "car"];
    let cases: [(&[&str], &str); 7] = [
        (&["--start", "20.5,20.5", "--goal", "80.5,80.5,0"], "--start 20.5,20.5 needs a heading"),
        (
            &["--start", "20.5,20.5,0", "--goal", "80.5,80.5,0", "--turning-radius", "0"],
            "`turning_radius` must be a positive",
        ),
        (&["--start", "20.5,20.5,0", "--goal", "80.5,80.5,0", "--footprint", "150x2"], "does not fit the 100×100 map"),
        (&["--start", "20.5,20.5,0", "--goal", "80.5,80.5,0", "--footprint", "wide"], "expected LENGTHxWIDTH"),
        (&["--start", "1,20.5,0", "--goal", "80.5,80.5,0"], "--start 1,20.5,0: the 4×2 footprint overlaps"),
        (&["--start", "20.5,20.5,0", "--goal", "50.5,60.5,0"], "--goal 50.5,60.5,0: the 4×2 footprint overlaps"),
        (&["--start", "20.5,20.5,0", "--goal", "80.5,80.5,0", "--planner", "rrt"], "plans for a point robot"),
    ];
    for (extra, want) in cases {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        let o = lodestar(&args);
        assert_eq!(o.status.code(), Some(3), "{extra:?}: {}", text(&o));
        assert!(text(&o).contains(want), "{extra:?}: {}", text(&o));
    }
    let o =
        lodestar(&["plan", "--map", &map, "--start", "20.5,20.5", "--goal", "80.5,80.5", "--planner", "hybrid-a-star"]);
    assert_eq!(o.status.code(), Some(3));
    assert!(text(&o).contains("add --robot car"), "{}", text(&o));
}

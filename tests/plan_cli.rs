//! End-to-end: the `lodestar` binary's planning and map commands, and their errors.

use crate::common::{run as lodestar, text};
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

/// `lodestar plan --map MAP --start S --goal G` with `extra` flags and `--json` into `dir`:
/// the output and the JSON (null when the command wrote none).
fn plan_json(dir: &Path, map: &str, s: &str, g: &str, extra: &[&str]) -> (std::process::Output, serde_json::Value) {
    let json = dir.join("plan.json");
    let _ = std::fs::remove_file(&json);
    let query = ["plan", "--map", map, "--start", s, "--goal", g, "--json", json.to_str().unwrap()];
    let o = lodestar(&[&query[..], extra].concat());
    let doc = std::fs::read(&json).map_or(serde_json::Value::Null, |b| serde_json::from_slice(&b).unwrap());
    (o, doc)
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
fn the_default_planner_is_the_exact_optimum() {
    let dir = tempfile::tempdir().unwrap();
    let map = sample_map(dir.path());
    let (s, g) = first_task(dir.path());
    let (o, doc) = plan_json(dir.path(), &map, &s, &g, &["--optimum"]);
    assert!(o.status.success(), "{}", text(&o));
    let out = text(&o);
    assert!(out.starts_with("exact: path found"), "{out}");
    assert!(out.contains("(the optimum)"), "{out}");
    assert_eq!(doc["planner"], "exact");
    assert_eq!(doc["fell_back"], serde_json::Value::Null);
    let (cost, optimum) = (doc["result"]["cost"].as_f64().unwrap(), doc["optimum"].as_f64().unwrap());
    assert_eq!(cost, optimum);
    // The path is the optimum: its length is its cost, and it is collision-free on the map.
    let grid = lodestar_world::load_map(Path::new(&map), Default::default()).unwrap();
    let checker = lodestar_planner::CollisionChecker::new(&grid);
    let path: Vec<lodestar_world::Point> = serde_json::from_value(doc["result"]["path"].clone()).unwrap();
    assert!(path.windows(2).all(|w| checker.segment_free(w[0], w[1])));
    let length: f64 = path.windows(2).map(|w| w[0].distance(w[1])).sum();
    assert!((length - cost).abs() < 1e-9, "length {length}, cost {cost}");
    // The exact planner takes no region.
    let o = lodestar(&["plan", "--map", &map, "--start", &s, "--goal", &g, "--planner", "exact", "--region", &map]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("takes no --region"), "{}", text(&o));
}

/// Isolated obstacle cells every third cell: tens of thousands of convex corners, more than the
/// exact planner's budget, so it hands the query to Informed RRT* and says so.
#[test]
fn the_exact_planner_falls_back_on_a_map_beyond_its_budget() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("speckled.png");
    let mut img = image::GrayImage::from_pixel(450, 450, image::Luma([255]));
    for y in (1..450).step_by(3) {
        for x in (1..450).step_by(3) {
            img.put_pixel(x, y, image::Luma([0]));
        }
    }
    img.save(&path).unwrap();
    let (o, doc) = plan_json(dir.path(), path.to_str().unwrap(), "0.5,0.5", "448.5,447.5", &["--time", "0.05"]);
    assert!(o.status.success(), "{}", text(&o));
    let out = text(&o);
    assert!(out.contains("fell back to informed-rrt-star"), "{out}");
    assert!(out.contains("informed-rrt-star: path found"), "{out}");
    assert_eq!(doc["planner"], "informed-rrt-star");
    assert_eq!(doc["requested_planner"], "exact");
    assert!(doc["fell_back"].as_str().unwrap().contains("visibility tests"), "{}", doc["fell_back"]);
}

#[test]
fn informed_rrt_star_gives_a_near_optimal_path_and_times_its_improvements() {
    let dir = tempfile::tempdir().unwrap();
    let map = sample_map(dir.path());
    let (s, g) = first_task(dir.path());
    let (o, doc) = plan_json(dir.path(), &map, &s, &g, &["--planner", "informed-rrt-star", "--optimum"]);
    assert!(o.status.success(), "{}", text(&o));
    let out = text(&o);
    assert!(out.starts_with("informed-rrt-star: path found"), "{out}");
    assert!(out.contains("first path:") && out.contains("last improvement:"), "{out}");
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

/// The output of a `plan --checkpoint` that succeeded with a non-empty predicted region.
fn predicted_query(o: &std::process::Output, model: &Path) -> String {
    let out = text(o);
    assert!(o.status.success(), "{}: {out}", model.display());
    let pixels: u32 = out
        .lines()
        .find_map(|l| l.strip_prefix("region: ")?.split(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("{}: no region line in {out}", model.display()));
    assert!(pixels > 0, "{}: an empty region", model.display());
    out
}

/// Every model shipped under models/ loads (its meta.json's read-out included), predicts a
/// non-empty region on a corridors map, and guides heuristic Informed RRT* to a near-optimal path;
/// a car's model answers a car's query.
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
        let model_arg = model.to_str().unwrap();
        let meta: serde_json::Value =
            serde_json::from_slice(&std::fs::read(model.join(lodestar_checkpoint::META)).unwrap()).unwrap();
        if meta["model"]["conditioning"] == "pose" {
            let gap = gap_map(dir.path());
            let car = ["plan", "--map", &gap, "--robot", "car", "--checkpoint", model_arg, "--time", "0.5"];
            let o = lodestar(&[&car[..], &["--start", "20.5,20.5,0", "--goal", "80.5,80.5,1.5"][..]].concat());
            let out = predicted_query(&o, &model);
            assert!(out.contains("hybrid-informed: path found"), "{}: {out}", model.display());
            continue;
        }
        let guided: [&str; 7] = [
            "--planner",
            "heuristic-informed-rrt-star",
            "--checkpoint",
            model_arg,
            "--optimum",
            "--region-at-iteration",
            "1",
        ];
        let (o, doc) = plan_json(dir.path(), &map, &s, &g, &guided);
        let out = predicted_query(&o, &model);
        assert!(out.contains("path found"), "{}: {out}", model.display());
        let (cost, optimum) = (doc["result"]["cost"].as_f64().unwrap(), doc["optimum"].as_f64().unwrap());
        assert!(cost >= optimum - 1e-9 && cost <= 1.1 * optimum, "{}: cost {cost}, optimum {optimum}", model.display());
        assert_eq!(doc["result"]["region_arrived"][0], 1, "the region is used from iteration 1");
        // The same query with an iteration cap gives the same path twice: the switch is
        // deterministic.
        let capped = [&guided[..], &["--max-iterations", "3000"][..]].concat();
        let (o, a) = plan_json(dir.path(), &map, &s, &g, &capped);
        assert!(o.status.success(), "{}", text(&o));
        let (o, b) = plan_json(dir.path(), &map, &s, &g, &capped);
        assert!(o.status.success(), "{}", text(&o));
        assert_eq!(a["result"]["path"], b["result"]["path"], "{}", model.display());
    }
}

/// With a checkpoint and no fixed switch, the planner starts uniform at once and samples the
/// region from the iteration the prediction (running beside it) arrives.
#[test]
fn a_checkpoint_guides_the_planner_from_when_its_prediction_arrives() {
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/near-optimal-tight-small");
    let dir = tempfile::tempdir().unwrap();
    let map = sample_map(dir.path());
    let (s, g) = first_task(dir.path());
    // Three seconds: far more than a prediction takes, even on a loaded machine.
    let (o, doc) = plan_json(dir.path(), &map, &s, &g, &["--checkpoint", model, "--time", "3"]);
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    assert!(out.contains("used from iteration"), "{out}");
    assert_eq!(doc["planner"], "heuristic-informed-rrt-star");
    let (it, seconds) =
        (doc["result"]["region_arrived"][0].as_u64().unwrap(), doc["result"]["region_arrived"][1].as_f64().unwrap());
    assert!(it >= 1 && seconds > 0.0 && seconds < 3.0, "arrived at iteration {it}, {seconds} s");
    assert!(doc["region"]["pixels"].as_u64().unwrap() > 0);
    assert!(doc["region"]["predict_seconds"].as_f64().unwrap() > 0.0);
    // A broken checkpoint is still refused, naming the file.
    let o =
        lodestar(&["plan", "--map", &map, "--start", &s, "--goal", &g, "--checkpoint", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("generator.safetensors"), "{}", text(&o));
}

/// A 100×100 map split by a wall at x = 50 with a 10-cell gap at y ∈ [40, 50).
pub(crate) fn gap_map(dir: &Path) -> String {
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

/// A `lodestar serve` on a free loopback port, stopped (SIGTERM) when dropped.
struct Server {
    child: std::process::Child,
    addr: String,
}

impl Server {
    fn start(args: &[&str]) -> Server {
        use std::io::BufRead;
        let mut child = crate::common::lodestar()
            .args(["serve", "--listen", "127.0.0.1:0"])
            .args(args)
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        std::io::BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        let addr = line
            .strip_prefix("listening on http://")
            .and_then(|l| l.split(' ').next())
            .unwrap_or_else(|| panic!("no address in {line:?}"))
            .to_owned();
        Server { child, addr }
    }

    /// One HTTP/1.1 request on its own connection: (status, body).
    fn request(&self, method: &str, path: &str, body: &[u8]) -> (u16, String) {
        self.exchange(method, path, body.len(), body)
    }

    /// A request that declares a body of `length` bytes and sends none.
    fn request_declaring(&self, method: &str, path: &str, length: usize) -> (u16, String) {
        self.exchange(method, path, length, b"")
    }

    /// Sends a request declaring `length` body bytes and then `body`: (status, response body).
    fn exchange(&self, method: &str, path: &str, length: usize, body: &[u8]) -> (u16, String) {
        use std::io::{Read, Write};
        let mut s = std::net::TcpStream::connect(&self.addr).unwrap();
        s.set_read_timeout(Some(std::time::Duration::from_secs(60))).unwrap();
        let head = format!(
            "{method} {path} HTTP/1.1\r\nHost: {}\r\nContent-Type: application/json\r\nContent-Length: {length}\r\nConnection: close\r\n\r\n",
            self.addr
        );
        s.write_all(head.as_bytes()).unwrap();
        s.write_all(body).unwrap();
        let mut out = Vec::new();
        let _ = s.read_to_end(&mut out);
        let text = String::from_utf8_lossy(&out).into_owned();
        let status = text.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
        (status, text.split_once("\r\n\r\n").map(|x| x.1.to_owned()).unwrap_or_default())
    }

    fn plan(&self, query: serde_json::Value) -> (u16, serde_json::Value) {
        let (status, body) = self.request("POST", "/v1/plan", query.to_string().as_bytes());
        (status, serde_json::from_str(&body).unwrap_or_else(|e| panic!("{status} {body:?}: {e}")))
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = std::process::Command::new("kill").arg(self.child.id().to_string()).status();
        let _ = self.child.wait();
    }
}

#[test]
fn serve_answers_concurrent_queries_and_refuses_bad_ones_by_field() {
    let dir = tempfile::tempdir().unwrap();
    let map = sample_map(dir.path());
    let (s, g) = first_task(dir.path());
    let xy = |v: &str| -> Vec<f64> { v.split(',').map(|c| c.parse().unwrap()).collect() };
    let (start, goal) = (xy(&s), xy(&g));
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/near-optimal-tight-small");
    let server = Server::start(&["--map", &format!("corridors={map}"), "--model", &format!("tight={model}")]);
    let (status, health) = server.request("GET", "/health", b"");
    assert_eq!(status, 200, "{health}");
    assert!(health.contains("corridors") && health.contains("tight"), "{health}");
    // The default planner is exact: the optimum, as `plan` gives it.
    let (status, doc) = server.plan(serde_json::json!({ "map": "corridors", "start": start, "goal": goal }));
    assert_eq!(status, 200, "{doc}");
    assert_eq!(doc["planner"], "exact");
    let (o, cli) = plan_json(dir.path(), &map, &s, &g, &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(doc["cost"], cli["result"]["cost"], "the service and the CLI share one entry point");
    // Guided: the prediction's and the planner's times are both reported.
    let guided = serde_json::json!({ "map": "corridors", "start": start, "goal": goal, "model": "tight", "time": 0.3 });
    let (status, doc) = server.plan(guided.clone());
    assert_eq!(status, 200, "{doc}");
    assert_eq!(doc["planner"], "heuristic-informed-rrt-star");
    assert!(doc["found"].as_bool().unwrap() && doc["predict_seconds"].as_f64().unwrap() > 0.0, "{doc}");
    assert!(doc["plan_seconds"].as_f64().unwrap() > 0.0);
    // Eight clients at once: every answer is a path.
    let answers: Vec<(u16, serde_json::Value)> = std::thread::scope(|scope| {
        let jobs: Vec<_> = (0..8)
            .map(|i| {
                let (server, guided) = (&server, &guided);
                scope.spawn(move || {
                    let mut q = guided.clone();
                    q["seed"] = i.into();
                    if i % 2 == 0 {
                        q = serde_json::json!({ "map": "corridors", "start": q["start"], "goal": q["goal"] });
                    }
                    server.plan(q)
                })
            })
            .collect();
        jobs.into_iter().map(|j| j.join().unwrap()).collect()
    });
    for (status, doc) in &answers {
        assert_eq!(*status, 200, "{doc}");
        assert!(doc["found"].as_bool().unwrap(), "{doc}");
    }
    // Bad requests: a 4xx naming the field, and the service stays up.
    let cases: [(serde_json::Value, u16, &str); 8] = [
        (serde_json::json!({ "map": "nowhere", "start": start, "goal": goal }), 404, "`map`"),
        (serde_json::json!({ "map": "corridors", "start": start, "goal": goal, "model": "gone" }), 404, "`model`"),
        (serde_json::json!({ "map": "corridors", "start": [-5.0, 1.0], "goal": goal }), 400, "`start`"),
        (serde_json::json!({ "map": "corridors", "start": start, "goal": [1e300, 1.0] }), 400, "`goal`"),
        (serde_json::json!({ "map": "corridors", "start": start, "goal": goal, "time": 1e9 }), 400, "`time`"),
        (
            serde_json::json!({ "map": "corridors", "start": start, "goal": goal, "planner": "a-star" }),
            400,
            "`planner`",
        ),
        (serde_json::json!({ "map": "corridors", "start": start, "goal": goal, "speed": 3 }), 400, "speed"),
        (serde_json::json!({ "map": "corridors", "start": start }), 400, "goal"),
    ];
    for (query, want_status, want) in cases {
        let (status, doc) = server.plan(query.clone());
        assert_eq!(status, want_status, "{query}: {doc}");
        assert!(doc["error"].as_str().unwrap().contains(want), "{query}: {doc}");
    }
    let (status, body) = server.request("POST", "/v1/plan", b"{not json");
    assert_eq!(status, 400, "{body}");
    // A body over --max-body is refused by its declared length, before it is sent.
    let (status, body) = server.request_declaring("POST", "/v1/plan", 1 << 20);
    assert_eq!(status, 413, "{body}");
    assert!(body.contains("--max-body"), "{body}");
    // The metrics count what happened, in Prometheus' text format.
    let (status, metrics) = server.request("GET", "/metrics", b"");
    assert_eq!(status, 200);
    assert!(metrics.contains("# TYPE lodestar_plan_seconds histogram"), "{metrics}");
    let ok_count: u64 = metrics
        .lines()
        .find_map(|l| l.strip_prefix("lodestar_requests_total{status=\"200\"} ")?.parse().ok())
        .unwrap_or_else(|| panic!("{metrics}"));
    assert_eq!(ok_count, 10);
    assert!(metrics.contains("lodestar_requests_total{status=\"404\"} 2"), "{metrics}");
    let (status, _) = server.request("GET", "/health", b"");
    assert_eq!(status, 200, "still up after every bad request");
}

#[test]
fn serve_refuses_a_missing_model_and_an_oversized_map_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let map = sample_map(dir.path());
    let o = lodestar(&[
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--map",
        &format!("m={map}"),
        "--model",
        "x=/nonexistent/model",
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("/nonexistent/model"), "{}", text(&o));
    let o = lodestar(&["serve", "--listen", "127.0.0.1:0", "--map", &format!("m={map}"), "--max-map-cells", "1000"]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("more than --max-map-cells 1000") && text(&o).contains("map.png"), "{}", text(&o));
    let o = lodestar(&["serve", "--listen", "127.0.0.1:0", "--map", "no-equals-sign"]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("expected NAME=FILE"), "{}", text(&o));
}

/// The guide's Python client, run as written against the server its section starts.
#[test]
fn the_guide_python_client_runs_against_a_live_server() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/guide.md")).unwrap();
    let section = &readme[readme.find("## Planning service").expect("the section")..];
    let client = section.split("```python\n").nth(1).and_then(|b| b.split("```").next()).expect("a python block");
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("rooms-map.png");
    let o = lodestar(&[
        "maps",
        "sample",
        "--family",
        "rooms",
        "--seed",
        "3",
        "--png",
        dir.path().join("rooms.png").to_str().unwrap(),
        "--map-out",
        map.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/near-optimal-tight-small");
    let server = Server::start(&["--map", &format!("rooms={}", map.display()), "--model", &format!("tight={model}")]);
    let script = dir.path().join("client.py");
    std::fs::write(&script, client).unwrap();
    let o = std::process::Command::new("python3").arg(&script).arg(format!("http://{}", server.addr)).output().unwrap();
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    let lines: Vec<&str> = out.lines().collect();
    assert!(lines[0].starts_with("exact "), "{out}");
    assert!(lines[1].starts_with("heuristic-informed-rrt-star ") && lines[1].contains("prediction"), "{out}");
    assert!(lines[2].starts_with("400 `start`"), "{out}");
}

#[test]
fn serve_answers_a_cars_query_with_the_car_model_and_refuses_mixed_robots() {
    let dir = tempfile::tempdir().unwrap();
    let gap = gap_map(dir.path());
    let model = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/car-small");
    let server = Server::start(&["--map", &format!("gap={gap}"), "--model", &format!("car={model}")]);
    let car = serde_json::json!({ "length": 4.0, "width": 2.0, "turning_radius": 8.0, "motion": "reeds-shepp" });
    let query = |extra: serde_json::Value| {
        let mut q = serde_json::json!({
            "map": "gap", "robot": car, "start": [20.5, 20.5, 0.0], "goal": [80.5, 80.5, 1.5], "time": 0.3
        });
        q.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
        q
    };
    for extra in [serde_json::json!({}), serde_json::json!({ "model": "car" })] {
        let (status, doc) = server.plan(query(extra.clone()));
        assert_eq!(status, 200, "{extra}: {doc}");
        assert_eq!(doc["found"], true, "{doc}");
        assert_eq!(doc["planner"], "hybrid-informed");
        let poses = doc["poses"].as_array().unwrap();
        let (first, last) = (&poses[0], poses.last().unwrap());
        assert_eq!((first[0].as_f64(), first[1].as_f64()), (Some(20.5), Some(20.5)));
        assert!((last[2].as_f64().unwrap() - 1.5).abs() < 1e-6, "{last}");
        // The reference point crosses the wall's column only inside the gap.
        for p in poses.iter().filter(|p| (50.0..51.0).contains(&p[0].as_f64().unwrap())) {
            assert!((40.0..50.0).contains(&p[1].as_f64().unwrap()), "crosses the wall at {p}");
        }
        assert_eq!(doc["predict_seconds"].is_number(), extra.get("model").is_some(), "{doc}");
    }
    let refused: [(serde_json::Value, u16, &str); 5] = [
        (query(serde_json::json!({ "start": [20.5, 20.5] })), 400, "`start`: a car takes [x, y, θ]"),
        (query(serde_json::json!({ "planner": "exact" })), 400, "`planner`"),
        (query(serde_json::json!({ "goal": [50.5, 70.5, 0.0] })), 422, "`goal`"),
        (serde_json::json!({ "map": "gap", "start": [20.5, 20.5, 0.0], "goal": [80.5, 80.5] }), 400, "needs `robot`"),
        (
            serde_json::json!({ "map": "gap", "model": "car", "start": [20.5, 20.5], "goal": [80.5, 80.5] }),
            400,
            "`model`",
        ),
    ];
    for (q, want, says) in refused {
        let (status, doc) = server.plan(q.clone());
        assert_eq!(status, want, "{q}: {doc}");
        assert!(doc["error"].as_str().unwrap().contains(says), "{q}: {doc}");
    }
}

//! End-to-end: dataset generation by workers and by the local engine, and its faults.

use crate::common::{TINY, lodestar, quiet, run, text, write_config};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .map(|e| (e.file_name().to_string_lossy().into_owned(), std::fs::read(e.path()).unwrap()))
        .collect();
    v.sort();
    v
}

fn slower_config(dir: &Path) -> PathBuf {
    // More maps and the paper's 50 runs: a shard takes long enough to be killed mid-write.
    write_config(dir.join("slow.toml"), TINY, &[("dataset.maps_per_shard", "12"), ("generation.runs", "50")])
}

#[test]
fn engine_output_is_identical_for_any_worker_count_and_reruns_are_noops() {
    let root = tempfile::tempdir().unwrap();
    let (a, b, c) = (root.path().join("a"), root.path().join("b"), root.path().join("c"));
    let o = run(&["generate", "--config", TINY, "--out", a.to_str().unwrap(), "--jobs", "1"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = run(&["generate", "--config", TINY, "--out", b.to_str().unwrap(), "--jobs", "3"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(files(&a), files(&b));
    // Workers one by one, as an engine would start them, then the manifest.
    for i in 0..3 {
        let o = lodestar()
            .args(["generate", "--config", TINY, "--out", c.to_str().unwrap(), "--shard-index", "auto"])
            .env("SLURM_ARRAY_TASK_ID", i.to_string())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
    }
    let o = run(&["shards", "index", c.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(files(&a), files(&c));
    // A rerun finds everything committed and changes nothing.
    let before = files(&a);
    let o = run(&["generate", "--config", TINY, "--out", a.to_str().unwrap(), "--jobs", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(before, files(&a));
    let o = run(&["shards", "verify", a.to_str().unwrap()]);
    assert!(o.status.success() && text(&o).contains("3 of 3 shards good"), "{}", text(&o));
}

#[test]
fn killed_worker_leaves_no_partial_shard_and_rerun_gives_same_bytes() {
    let root = tempfile::tempdir().unwrap();
    let cfg = slower_config(root.path());
    let cfg = cfg.to_str().unwrap();
    let reference = root.path().join("ref");
    let o = run(&["generate", "--config", cfg, "--out", reference.to_str().unwrap(), "--shard-index", "0"]);
    assert!(o.status.success(), "{}", text(&o));
    let out = root.path().join("out");
    let mut child = lodestar()
        .args(["generate", "--config", cfg, "--out", out.to_str().unwrap(), "--shard-index", "0"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once its temporary file exists (it is writing), with SIGKILL: no cleanup runs.
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(20) {
        let writing = std::fs::read_dir(&out)
            .map(|d| d.flatten().any(|e| e.file_name().to_string_lossy().ends_with(".tmp")))
            .unwrap_or(false);
        if writing {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let names: Vec<String> =
        std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert!(!names.iter().any(|n| n == "shard-00000.mcap"), "a partial shard is visible: {names:?}");
    let o = run(&["generate", "--config", cfg, "--out", out.to_str().unwrap(), "--shard-index", "0"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        std::fs::read(out.join("shard-00000.mcap")).unwrap(),
        std::fs::read(reference.join("shard-00000.mcap")).unwrap()
    );
}

#[test]
fn killed_engine_resumes_to_the_same_bytes() {
    let root = tempfile::tempdir().unwrap();
    let cfg = slower_config(root.path());
    let cfg = cfg.to_str().unwrap();
    let reference = root.path().join("ref");
    let o = run(&["generate", "--config", cfg, "--out", reference.to_str().unwrap(), "--jobs", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    let out = root.path().join("out");
    let mut engine = lodestar()
        .args(["generate", "--config", cfg, "--out", out.to_str().unwrap(), "--jobs", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(30) && !out.join("shard-00000.mcap").exists() {
        std::thread::sleep(Duration::from_millis(5));
    }
    engine.kill().unwrap();
    engine.wait().unwrap();
    // Let an orphaned worker (if any) finish or die; every committed shard must verify.
    std::thread::sleep(Duration::from_millis(1500));
    assert!(!out.join("manifest.json").exists(), "manifest written for an unfinished dataset");
    for e in std::fs::read_dir(&out).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with("shard-") {
            lodestar_shards::ShardReader::open(&e.path()).unwrap().verify().unwrap();
        }
    }
    let o = run(&["generate", "--config", cfg, "--out", out.to_str().unwrap(), "--jobs", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(files(&reference), files(&out));
}

#[test]
fn permanent_failures_are_reported_by_shard_and_block_the_manifest() {
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("out");
    // Shard 1 already committed by another config: that worker fails permanently (exit 3).
    let other = root.path().join("other.toml");
    write_config(other.clone(), TINY, &[("dataset.seed", "8")]);
    let o =
        run(&["generate", "--config", other.to_str().unwrap(), "--out", out.to_str().unwrap(), "--shard-index", "1"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = run(&["generate", "--config", TINY, "--out", out.to_str().unwrap(), "--shard-index", "1"]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("another config"), "{}", text(&o));
    let o = run(&["generate", "--config", TINY, "--out", out.to_str().unwrap(), "--jobs", "2"]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("1 of 3 shards failed") && text(&o).contains("shard 1: permanent failure"),
        "{}",
        text(&o)
    );
    assert!(!out.join("manifest.json").exists());
    // Bad configs and indexes exit 3, naming the key.
    let bad = root.path().join("bad.toml");
    write_config(bad.clone(), TINY, &[("generation.runs", "0")]);
    let o = run(&["generate", "--config", bad.to_str().unwrap(), "--out", out.to_str().unwrap(), "--shard-index", "0"]);
    assert_eq!(o.status.code(), Some(3));
    assert!(text(&o).contains("generation.runs"), "{}", text(&o));
    let o = run(&["generate", "--config", TINY, "--out", out.to_str().unwrap(), "--shard-index", "9"]);
    assert_eq!(o.status.code(), Some(3));
    assert!(text(&o).contains("outside 0..3"), "{}", text(&o));
    let o = run(&["generate", "--config", TINY, "--out", out.to_str().unwrap(), "--shard-index", "auto"]);
    assert_eq!(o.status.code(), Some(3));
}

#[test]
fn files_follow_the_umask_so_other_users_of_a_cluster_folder_can_read_them() {
    use std::os::unix::fs::PermissionsExt;
    for (umask, want) in [("022", 0o644), ("077", 0o600)] {
        let t = tempfile::tempdir().unwrap();
        let out = t.path().join("d");
        let o = quiet(Command::new("sh"))
            .arg("-c")
            .arg(format!("umask {umask} && exec \"$0\" generate --config \"$1\" --out \"$2\" --jobs 1"))
            .args([env!("CARGO_BIN_EXE_lodestar"), TINY, out.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", text(&o));
        for (name, _) in files(&out) {
            let mode = std::fs::metadata(out.join(&name)).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, want, "umask {umask}: {name} has mode {mode:o}");
        }
    }
}

/// A car dataset small enough for a test: 2 shards of one 64² map, 2 tasks each.
pub(crate) fn car_config(dir: &Path) -> PathBuf {
    let text = "[dataset]\nname = \"car-test\"\nseed = 5\nnum_shards = 2\nmaps_per_shard = 1\nmap_size = 64\n\
                families = [\"rectangles\", \"rooms\"]\n\
                [generation]\nrobot = \"car\"\nmin_tasks = 2\nmax_tasks = 2\nmin_distance = 20.0\nruns = 4\n\
                step = 16.0\nmax_iterations = 3000\nnear_optimal = true\nnear_optimal_delta = 0.1\n\
                [generation.car]\nturning_radius = 6.0\n[model]\n[training]\n[evaluation]\n";
    let p = dir.join("car.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn a_car_dataset_carries_poses_the_robot_and_both_regions_the_same_for_any_worker_count() {
    let root = tempfile::tempdir().unwrap();
    let config = car_config(root.path());
    let config = config.to_str().unwrap();
    let (a, b) = (root.path().join("a"), root.path().join("b"));
    let o = run(&["generate", "--config", config, "--out", a.to_str().unwrap(), "--jobs", "1"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = crate::common::lodestar()
        .env("RAYON_NUM_THREADS", "1")
        .args(["generate", "--config", config, "--out", b.to_str().unwrap(), "--jobs", "2"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(files(&a), files(&b), "a car dataset depends on the worker or thread count");
    let o = run(&["shards", "verify", a.to_str().unwrap()]);
    assert!(o.status.success() && text(&o).contains("2 of 2 shards good"), "{}", text(&o));

    let ds = crate::common::open(&a);
    let mut samples = ds.read_samples(0).unwrap();
    samples.extend(ds.read_samples(1).unwrap());
    assert!(!samples.is_empty());
    // The map is 64², as the regions are: a pixel is a cell.
    let px = |p: lodestar_world::Point| (p.x as u32, p.y as u32);
    for s in &samples {
        let car = s.car.as_ref().expect("a car sample says so");
        assert_eq!((car.robot.length, car.robot.width, car.robot.turning_radius), (4.0, 2.0, 6.0));
        assert_eq!((car.robot.reference.as_str(), car.robot.motion.as_str()), ("centre", "reeds-shepp"));
        for h in [car.start_heading, car.goal_heading] {
            assert!(h.abs() <= std::f64::consts::PI, "heading {h}");
        }
        assert!(s.start.distance(s.goal) >= 20.0);
        let band = s.near_optimal.as_ref().expect("the band is stored");
        assert!(band.cost >= s.start.distance(s.goal) - 1e-9, "the band's cost is a path length");
        for p in [s.start, s.goal] {
            let (x, y) = px(p);
            assert!(band.region.get(x, y), "sample {}: the band misses an end", s.ordinal);
        }
        if s.runs_failed < s.runs_attempted {
            // The swept region holds each end (the footprint covers its own reference point).
            for p in [s.start, s.goal] {
                let (x, y) = px(p);
                assert!(s.region.get(x, y), "sample {}: the swept region misses an end", s.ordinal);
            }
            assert_eq!(s.paths.len() as u32, s.runs_attempted - s.runs_failed);
        }
    }
    // The pipeline refuses to train a point model on it, and says what to set instead.
    let o = run(&["run", "--config", config, "--workdir", root.path().join("w").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("model.conditioning") && text(&o).contains("pose"), "{}", text(&o));
}

/// A ROS map_server map (PGM + YAML) of a floor: walls on a 40 × 30 grid, each with a door.
fn ros_floor(dir: &Path) -> lodestar_world::Grid {
    let img = image::GrayImage::from_fn(150, 130, |x, y| {
        let wall = (x % 40 < 2 && y % 30 > 9) || (y % 30 < 2 && x % 40 > 12);
        image::Luma([if wall { 0 } else { 254 }])
    });
    img.save(dir.join("floor.pgm")).unwrap();
    let yaml = "image: floor.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n\
                occupied_thresh: 0.65\nfree_thresh: 0.196\n";
    std::fs::write(dir.join("floor.yaml"), yaml).unwrap();
    lodestar_world::load_map(&dir.join("floor.yaml"), Default::default()).unwrap()
}

#[test]
fn crops_of_a_real_map_are_windows_of_it_sealed_by_its_digest() {
    let root = tempfile::tempdir().unwrap();
    let maps = root.path().join("maps");
    std::fs::create_dir(&maps).unwrap();
    let floor = ros_floor(&maps);
    // The path is the config file's folder's: the engine's workers run elsewhere.
    let mut config = crate::common::config_with(
        TINY,
        &[("dataset.map_size", "64"), ("generation.min_distance", "20.0"), ("dataset.num_shards", "2")],
    );
    config.push_str("\n[dataset.crops]\nmaps = [\"maps/floor.yaml\"]\nshare = 0.75\n");
    let config_path = root.path().join("crops.toml");
    std::fs::write(&config_path, config).unwrap();
    let config = config_path.to_str().unwrap();
    let (a, b) = (root.path().join("a"), root.path().join("b"));
    let elsewhere = tempfile::tempdir().unwrap();
    let o = lodestar()
        .current_dir(elsewhere.path())
        .args(["generate", "--config", config, "--out", a.to_str().unwrap(), "--jobs", "1"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let o = run(&["generate", "--config", config, "--out", b.to_str().unwrap(), "--jobs", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(files(&a), files(&b), "crops depend on the worker count");

    let ds = crate::common::open(&a);
    let mut samples = ds.read_samples(0).unwrap();
    samples.extend(ds.read_samples(1).unwrap());
    let crops: Vec<_> = samples.iter().filter(|s| s.map_family == "crop:floor").collect();
    assert!(!crops.is_empty() && crops.len() < samples.len(), "share 0.75 of 4 maps: some crops, some families");
    for s in crops {
        let found = (0..=150 - 64).any(|x0| (0..=130 - 64).any(|y0| floor.window(x0, y0, 64, 64) == s.grid));
        assert!(found, "sample {}: the map is no window of floor.yaml", s.ordinal);
    }
    // The dataset records the maps' digest, not where this host keeps them.
    let manifest = std::fs::read_to_string(a.join("manifest.json")).unwrap();
    let sealed = lodestar_pipeline::Config::load(Some(&config_path)).unwrap();
    assert_eq!(sealed.dataset.crops.digest.len(), 64);
    assert!(!manifest.contains("floor.yaml"));

    // An edited source map is another dataset: the committed shards are refused, not mixed in.
    let mut edited = image::open(maps.join("floor.pgm")).unwrap().to_luma8();
    edited.put_pixel(20, 5, image::Luma([0]));
    edited.save(maps.join("floor.pgm")).unwrap();
    let o = run(&["generate", "--config", config, "--out", a.to_str().unwrap(), "--jobs", "1"]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("another config"), "{}", text(&o));
    // A source too small for a window names the key and the file.
    std::fs::write(
        &config_path,
        std::fs::read_to_string(&config_path).unwrap().replace("map_size = 64", "map_size = 140"),
    )
    .unwrap();
    let o = run(&["generate", "--config", config, "--out", root.path().join("c").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3), "{}", text(&o));
    assert!(text(&o).contains("dataset.crops.maps") && text(&o).contains("150×130"), "{}", text(&o));
}

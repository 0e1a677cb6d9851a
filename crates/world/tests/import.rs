//! Importers on small fixture files of each format, and export round trips.

use lodestar_world::{Grid, MapError, PngImport, load_map, save_png};
use std::path::PathBuf;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// The layout every fixture encodes (`#`/`@` obstacles).
const ROWS: [&str; 6] = ["........", "..##....", "..##..@.", "........", ".....@@.", "@......."];

fn expected() -> Grid {
    let cells = ROWS.iter().flat_map(|r| r.chars().map(|c| c != '.')).collect();
    Grid::from_cells(8, 6, cells).unwrap()
}

#[test]
fn png_movingai_and_ros_fixtures_agree() {
    let png = load_map(&fixture("tiny.png"), PngImport::default()).unwrap();
    assert_eq!(png, expected());
    let mai = load_map(&fixture("tiny.map"), PngImport::default()).unwrap();
    assert_eq!(mai, expected());
    // The ROS fixture marks cell (7, 0) unknown (205): unknown counts as an obstacle.
    let ros = load_map(&fixture("tiny.yaml"), PngImport::default()).unwrap();
    let mut want = expected();
    want.set(7, 0, true);
    assert_eq!(ros, want);
}

#[test]
fn png_threshold_is_configurable() {
    // Obstacles are luma 20 and free 230: a threshold of 10 sees no obstacle at all.
    let g = load_map(&fixture("tiny.png"), PngImport { threshold: 10 }).unwrap();
    assert_eq!(g.obstacle_fraction(), 0.0);
}

#[test]
fn bad_files_name_the_file_and_field() {
    let e = load_map(&fixture("bad_thresh.yaml"), PngImport::default()).unwrap_err();
    assert!(matches!(&e, MapError::RosYaml { field, .. } if field == "occupied_thresh"), "{e}");
    assert!(e.to_string().contains("bad_thresh.yaml"));
    let e = load_map(&fixture("bad_row.map"), PngImport::default()).unwrap_err().to_string();
    assert!(e.contains("bad_row.map:6") && e.contains("expected width 3"), "{e}");
    let e = load_map(&fixture("missing.png"), PngImport::default()).unwrap_err().to_string();
    assert!(e.contains("missing.png"), "{e}");
    let e = load_map(&fixture("tiny.txt"), PngImport::default()).unwrap_err().to_string();
    assert!(e.contains("unknown map format"), "{e}");
}

#[test]
fn png_export_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.png");
    let g = lodestar_world::MapFamily::Clutter.generate(201, 201, &mut lodestar_world::rng::stream(1, &[]));
    save_png(&g, &out).unwrap();
    assert_eq!(load_map(&out, PngImport::default()).unwrap(), g);
}

#[test]
fn real_movingai_map_loads() {
    // brc000d (Dragon Age: Origins), a real benchmark map from MovingAI, 257×261.
    let g = load_map(&fixture("brc000d.map"), PngImport::default()).unwrap();
    assert_eq!((g.width(), g.height()), (257, 261));
    assert!((0.55..0.6).contains(&g.obstacle_fraction()), "{}", g.obstacle_fraction());
}

//! The exact planner's benchmark: `lodestar plan`'s default on the five families (201×201) and on
//! real maps at full size, as a user meets it.
//!
//! `cargo run --release -p lodestar-planner --example exact_queries -- [--per-family N]
//! [--movingai DIR] [--per-map K]` prints, per family and per map: queries, how many the
//! visibility graph answered within its work budget ([`QUERY_WORK`]) and how many fell back, and
//! the median and worst time of the exact search, one thread, the checker built before the clock
//! (as `plan` builds it once per map). Queries are seeded: free cells at least a quarter of the
//! map's diagonal apart, in one connected component.

use lodestar_planner::{CollisionChecker, QUERY_WORK, optimal_path_within};
use lodestar_world::rng::stream;
use lodestar_world::{Grid, MapFamily, PngImport, Point, load_map};
use rand::Rng;
use std::path::PathBuf;
use std::time::Instant;

fn arg<T: std::str::FromStr>(args: &[String], flag: &str, default: T) -> T {
    args.windows(2).find(|w| w[0] == flag).map_or(default, |w| w[1].parse().ok().expect("a value after the flag"))
}

/// `n` seeded queries on a map: free cell centres at least a quarter of the diagonal apart and
/// joined by a free path.
fn queries(grid: &Grid, n: usize, seed: u64) -> Vec<(Point, Point)> {
    let mut rng = stream(seed, &[0x4558_4143]);
    let components = grid.components();
    let checker = CollisionChecker::new(grid);
    let diagonal = (grid.width() as f64).hypot(grid.height() as f64);
    let mut out = Vec::new();
    for _ in 0..1_000_000 {
        if out.len() == n {
            break;
        }
        let mut draw = || {
            Point::new(rng.random_range(0..grid.width()) as f64 + 0.5, rng.random_range(0..grid.height()) as f64 + 0.5)
        };
        let (s, g) = (draw(), draw());
        if checker.point_free(s)
            && checker.point_free(g)
            && s.distance(g) >= diagonal / 4.0
            && components.connected(s, g)
        {
            out.push((s, g));
        }
    }
    out
}

/// Times the exact search on each query: (answered, fell back, sorted times in seconds).
fn time_queries(grid: &Grid, qs: &[(Point, Point)]) -> (usize, usize, Vec<f64>) {
    let checker = CollisionChecker::new(grid);
    let (mut answered, mut fell_back, mut times) = (0, 0, Vec::new());
    for &(s, g) in qs {
        let clock = Instant::now();
        let found = optimal_path_within(&checker, s, g, QUERY_WORK);
        times.push(clock.elapsed().as_secs_f64());
        match found {
            Ok(Some(_)) => answered += 1,
            _ => fell_back += 1,
        }
    }
    times.sort_by(f64::total_cmp);
    (answered, fell_back, times)
}

fn row(name: &str, size: String, r: &(usize, usize, Vec<f64>)) {
    let (answered, fell_back, times) = r;
    let ms = |v: f64| format!("{:.2}", v * 1e3);
    println!(
        "| {name} | {size} | {} | {answered} | {fell_back} | {} | {} |",
        times.len(),
        times.get(times.len() / 2).map_or("-".into(), |&v| ms(v)),
        times.last().map_or("-".into(), |&v| ms(v)),
    );
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let per_family: u64 = arg(&args, "--per-family", 20);
    let per_map: usize = arg(&args, "--per-map", 5);
    let movingai: PathBuf = arg(&args, "--movingai", PathBuf::from("../shared/maps/movingai"));
    println!("exact planner, budget {QUERY_WORK} work units");
    println!("| maps | size | queries | answered | fell back | median ms | max ms |");
    println!("|---|---|---|---|---|---|---|");
    let mut all = Vec::new();
    for family in MapFamily::ALL {
        let (mut answered, mut fell_back, mut times) = (0, 0, Vec::new());
        for m in 0..per_family {
            let grid = family.generate(201, 201, &mut stream(2026, &[family as u64, m]));
            let (a, f, t) = time_queries(&grid, &queries(&grid, 1, m));
            (answered, fell_back) = (answered + a, fell_back + f);
            times.extend(t);
        }
        times.sort_by(f64::total_cmp);
        all.extend_from_slice(&times);
        row(&family.to_string(), "201×201".into(), &(answered, fell_back, times));
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(&movingai)
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "map")).collect()
        })
        .unwrap_or_default();
    files.sort();
    for (k, f) in files.iter().enumerate() {
        let grid = load_map(f, PngImport::default()).expect("a MovingAI map");
        let r = time_queries(&grid, &queries(&grid, per_map, k as u64));
        all.extend_from_slice(&r.2);
        let name = f.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        row(&name, format!("{}×{}", grid.width(), grid.height()), &r);
    }
    all.sort_by(f64::total_cmp);
    if let (Some(median), Some(max)) = (all.get(all.len() / 2), all.last()) {
        println!("\nall {} queries: median {:.2} ms, max {:.2} ms", all.len(), median * 1e3, max * 1e3);
    }
}

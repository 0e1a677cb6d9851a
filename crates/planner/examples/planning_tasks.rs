//! The lodestar half of the OMPL comparison (`benches/ompl/run.sh`).
//!
//! `planning_tasks write FILE [--maps-per-family N] [--tasks-per-map K]` writes seeded maps of the
//! five families with start/goal tasks and their exact optimum c*; `planning_tasks run FILE
//! [--runs R] [--budget S]` plans each task R times, on one thread, at OMPL's default range,
//! with lodestar's RRT*, Informed RRT*, and heuristic Informed RRT* on the ground-truth region
//! (the paper's union of 50 RRT paths, μ = 0.1; built before the clock starts), and prints one
//! CSV line per run: the same columns the C++ harness prints for OMPL, so one script compares
//! both.
//!
//! File format (text): `lodestar-tasks 1`, then `maps M`, each map as `map FAMILY W H` and H rows
//! of W characters (`#` obstacle, `.` free; row y = 0 first), then `tasks N` and one
//! `task MAP SX SY GX GY CSTAR` line each.

use lodestar_planner::{
    CollisionChecker, GroundTruthOptions, RegionCells, RrtOptions, RrtStarOptions, RrtStarRun, Sampler, default_range,
    ground_truth, optimal_path, rrt_star,
};
use lodestar_world::rng::stream;
use lodestar_world::{Grid, MapFamily, Point, TaskOptions, sample_tasks};
use std::fmt::Write as _;

struct Task {
    map: usize,
    start: Point,
    goal: Point,
    optimum: f64,
}

fn arg(args: &[String], flag: &str, default: f64) -> f64 {
    args.windows(2).find(|w| w[0] == flag).map_or(default, |w| w[1].parse().expect("a number after the flag"))
}

fn write(path: &str, maps_per_family: u64, tasks_per_map: u32) {
    let mut out = String::from("lodestar-tasks 1\n");
    let mut maps = Vec::new();
    let mut tasks = Vec::new();
    for family in MapFamily::ALL {
        for m in 0..maps_per_family {
            let grid = family.generate(201, 201, &mut stream(4242, &[family as u64, m]));
            let opts = TaskOptions {
                min_tasks: tasks_per_map,
                max_tasks: tasks_per_map,
                min_distance: 50.0,
                ..Default::default()
            };
            let checker = CollisionChecker::new(&grid);
            for t in sample_tasks(&grid, &opts, &mut stream(4242, &[family as u64, m, 1])).expect("tasks") {
                let optimum =
                    optimal_path(&checker, t.start, t.goal).expect("within budget").expect("tasks are connected").cost;
                tasks.push((maps.len(), t.start, t.goal, optimum));
            }
            maps.push((family, grid));
        }
    }
    let _ = writeln!(out, "maps {}", maps.len());
    for (family, grid) in &maps {
        let _ = writeln!(out, "map {family} {} {}", grid.width(), grid.height());
        for y in 0..grid.height() {
            let row: String =
                (0..grid.width()).map(|x| if grid.is_obstacle(x as i64, y as i64) { '#' } else { '.' }).collect();
            out.push_str(&row);
            out.push('\n');
        }
    }
    let _ = writeln!(out, "tasks {}", tasks.len());
    for (map, s, g, c) in tasks {
        let _ = writeln!(out, "task {map} {} {} {} {} {c:.9}", s.x, s.y, g.x, g.y);
    }
    std::fs::write(path, out).expect("write the task file");
}

fn read(path: &str) -> (Vec<(String, Grid)>, Vec<Task>) {
    let text = std::fs::read_to_string(path).expect("read the task file");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("lodestar-tasks 1"), "{path}: not a lodestar task file");
    let count = |line: Option<&str>, key: &str| -> usize {
        let line = line.unwrap_or_default();
        line.strip_prefix(key).and_then(|n| n.trim().parse().ok()).unwrap_or_else(|| panic!("expected '{key} N'"))
    };
    let n_maps = count(lines.next(), "maps");
    let mut maps = Vec::with_capacity(n_maps);
    for _ in 0..n_maps {
        let head: Vec<&str> = lines.next().expect("map line").split_whitespace().collect();
        let (w, h): (u32, u32) = (head[2].parse().expect("width"), head[3].parse().expect("height"));
        let mut cells = Vec::with_capacity((w * h) as usize);
        for _ in 0..h {
            cells.extend(lines.next().expect("map row").bytes().map(|b| b == b'#'));
        }
        maps.push((head[1].to_owned(), Grid::from_cells(w, h, cells).expect("rows of the declared width")));
    }
    let n_tasks = count(lines.next(), "tasks");
    let tasks = (0..n_tasks)
        .map(|_| {
            let f: Vec<f64> = lines
                .next()
                .expect("task line")
                .split_whitespace()
                .skip(1)
                .map(|v| v.parse().expect("number"))
                .collect();
            Task { map: f[0] as usize, start: Point::new(f[1], f[2]), goal: Point::new(f[3], f[4]), optimum: f[5] }
        })
        .collect();
    (maps, tasks)
}

fn run(path: &str, runs: u64, budget: f64) {
    let (maps, tasks) = read(path);
    let checkers: Vec<CollisionChecker> = maps.iter().map(|(_, g)| CollisionChecker::new(g)).collect();
    println!("planner,family,task,run,first_s,t105_s,t101_s,final_ratio,iterations,nodes,nodes105,nodes101");
    let cell = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.6}"));
    for (i, t) in tasks.iter().enumerate() {
        let (family, grid) = &maps[t.map];
        let checker = &checkers[t.map];
        let opts = RrtOptions {
            step: default_range(grid.width(), grid.height()),
            max_iterations: u32::MAX,
            ..RrtOptions::default()
        };
        // The oracle region, as a shard holds it: 64×64 pixels, one-pixel lines, free cells only.
        let truth = ground_truth(checker, t.start, t.goal, &GroundTruthOptions::default(), 7, &[i as u64]);
        let mask = truth.region(grid.width(), grid.height(), 64, 1).to_map_cells(grid);
        let cells: Vec<u32> = (0..mask.len() as u32).filter(|&k| mask[k as usize]).collect();
        let region = RegionCells::new(cells, grid.width(), t.start, t.goal);
        let oracle = Sampler::Region { region: &region, mu: 0.1 };
        for (k, (name, informed, sampler)) in [
            ("lodestar_rrtstar", false, Sampler::Uniform),
            ("lodestar_informed", true, Sampler::Uniform),
            ("lodestar_oracle_informed", true, oracle),
        ]
        .into_iter()
        .enumerate()
        {
            let star = RrtStarOptions {
                stop_at_cost: Some(1.01 * t.optimum + 1e-9),
                time_limit: Some(budget),
                informed,
                ..RrtStarOptions::default()
            };
            for r in 0..runs {
                let res = rrt_star(
                    checker,
                    &RrtStarRun { opts, star, sampler, ..RrtStarRun::new(t.start, t.goal) },
                    &mut stream(99, &[i as u64, r, k as u64]),
                );
                let at = |ratio: f64| res.first_at_or_below(ratio * t.optimum + 1e-9);
                println!(
                    "{name},{family},{i},{r},{},{},{},{},{},{},{},{}",
                    cell(res.history.first().map(|h| h.seconds)),
                    cell(at(1.05).map(|h| h.seconds)),
                    cell(at(1.01).map(|h| h.seconds)),
                    cell(res.cost.map(|c| c / t.optimum)),
                    res.iterations,
                    res.nodes,
                    at(1.05).map_or(String::new(), |h| h.nodes.to_string()),
                    at(1.01).map_or(String::new(), |h| h.nodes.to_string()),
                );
            }
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match (args.first().map(String::as_str), args.get(1)) {
        (Some("write"), Some(path)) => {
            write(path, arg(&args, "--maps-per-family", 4.0) as u64, arg(&args, "--tasks-per-map", 3.0) as u32)
        }
        (Some("run"), Some(path)) => run(path, arg(&args, "--runs", 5.0) as u64, arg(&args, "--budget", 1.0)),
        _ => {
            eprintln!("usage: planning_tasks write FILE [--maps-per-family N] [--tasks-per-map K]");
            eprintln!("       planning_tasks run FILE [--runs R] [--budget SECONDS]");
            std::process::exit(2);
        }
    }
}

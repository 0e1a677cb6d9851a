//! The lodestar half of the car comparison (`benches/ompl/car.sh`).
//!
//! `car_tasks write FILE [--maps-per-family N] [--tasks-per-map K] [--min-distance D]` writes
//! seeded 201² maps of the five families and car tasks on them (start and goal poses free with
//! the grown 4×2 footprint, at least D cells apart, in one free component); `car_tasks run FILE
//! [--runs R] [--budget S] [--planners a,b]` plans each task R times on one thread and prints
//! one CSV line per run with every improvement of the best cost, the columns the C++ harness
//! prints for OMPL, so one script compares both.
//!
//! Planners: `hybrid-a-star` (Hybrid A*, 72 headings, weight 1.5 unless `--hybrid-weight`, then
//! shortcut), `hybrid-anytime` (Hybrid A* at weights 1.5, 1.2, 1, the best kept),
//! `hybrid-informed` (anytime Hybrid A*'s path seeding Informed RRT* for the rest of the budget),
//! `rrt-star`, `informed-rrt-star`.
//!
//! `car_tasks write-motions FILE` writes 1,024 short motions on a clutter map in the same format,
//! and `car_tasks check FILE` times lodestar's motion check on them (`benches/ompl/car_motions.sh`
//! times OMPL's discrete motion validator on the same file).
//!
//! File format (text): `lodestar-car-tasks 1`, `car LENGTH WIDTH REFERENCE RADIUS MOTION
//! RESOLUTION`, `maps M`, each map as `map FAMILY W H` and H rows of W characters (`#` obstacle,
//! `.` free; row y = 0 first), then `tasks N` and one `task MAP SX SY STHETA GX GY GTHETA` each.

use lodestar_planner::car::*;
use lodestar_world::rng::stream;
use lodestar_world::{Grid, MapFamily, Pose};
use std::fmt::Write as _;
use std::time::Instant;

struct Task {
    map: usize,
    start: Pose,
    goal: Pose,
}

fn arg<T: std::str::FromStr>(args: &[String], flag: &str, default: T) -> T {
    args.windows(2).find(|w| w[0] == flag).map_or(default, |w| w[1].parse().ok().expect("a value after the flag"))
}

/// The task file of `maps` (family, grid) and `tasks` (map index, start, goal) for the default car.
fn task_file(maps: &[(MapFamily, Grid)], tasks: &[(usize, Pose, Pose)]) -> String {
    let car = Car::default();
    let mut out = String::from("lodestar-car-tasks 1\n");
    let _ = writeln!(
        out,
        "car {} {} {} {} {} {}",
        car.length,
        car.width,
        car.reference.name(),
        car.turning_radius,
        car.motion.name(),
        MOTION_RESOLUTION
    );
    let _ = writeln!(out, "maps {}", maps.len());
    for (family, grid) in maps {
        let _ = writeln!(out, "map {family} {} {}", grid.width(), grid.height());
        for y in 0..grid.height() {
            let row: String =
                (0..grid.width()).map(|x| if grid.is_obstacle(x as i64, y as i64) { '#' } else { '.' }).collect();
            let _ = writeln!(out, "{row}");
        }
    }
    let _ = writeln!(out, "tasks {}", tasks.len());
    for (m, s, g) in tasks {
        let _ =
            writeln!(out, "task {m} {:.17} {:.17} {:.17} {:.17} {:.17} {:.17}", s.x, s.y, s.theta, g.x, g.y, g.theta);
    }
    out
}

fn write(path: &str, maps_per_family: u64, tasks_per_map: usize, min_distance: f64) {
    let car = Car::default();
    let mut maps = Vec::new();
    let mut tasks = Vec::new();
    for family in MapFamily::ALL {
        for m in 0..maps_per_family {
            let grid = family.generate(201, 201, &mut stream(2929, &[family as u64, m]));
            let checker = FootprintChecker::new(&grid, car, MOTION_RESOLUTION).expect("the car fits");
            let mut rng = stream(2929, &[family as u64, m, 1]);
            for (start, goal) in sample_car_tasks(&grid, &checker, tasks_per_map, min_distance, &mut rng) {
                tasks.push((maps.len(), start, goal));
            }
            maps.push((family, grid));
        }
    }
    std::fs::write(path, task_file(&maps, &tasks)).expect("write the task file");
    eprintln!("wrote {} maps, {} tasks to {path}", maps.len(), tasks.len());
}

/// Motions for the collision-checking comparison: on one clutter map, from 1,024 poses where a
/// motion can start, the shortest Reeds–Shepp path to the pose 8 cells ahead turned by 0.5 rad.
fn write_motions(path: &str) {
    use rand::Rng;
    let grid = MapFamily::Clutter.generate(201, 201, &mut stream(5, &[]));
    let checker = FootprintChecker::new(&grid, Car::default(), MOTION_RESOLUTION).expect("the car fits");
    let mut rng = stream(6, &[]);
    let mut motions = Vec::new();
    while motions.len() < 1024 {
        let a = Pose::new(
            rng.random::<f64>() * 201.0,
            rng.random::<f64>() * 201.0,
            rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
        );
        if checker.pose_free_grown(a) {
            let b = Pose::new(a.x + 8.0 * a.theta.cos(), a.y + 8.0 * a.theta.sin(), a.theta + 0.5);
            motions.push((0, a, b));
        }
    }
    std::fs::write(path, task_file(&[(MapFamily::Clutter, grid)], &motions)).expect("write the motion file");
}

/// Times lodestar's motion check over the file's tasks (each the shortest path start → goal).
fn check_motions(path: &str, repeat: u32) {
    let (maps, tasks) = read(path);
    let checker = FootprintChecker::new(&maps[0].1, Car::default(), MOTION_RESOLUTION).expect("the car fits");
    let paths: Vec<_> = tasks.iter().map(|t| Motion::ReedsShepp.path(t.start, t.goal, 8.0)).collect();
    let accepted = paths.iter().filter(|p| checker.path_free(p)).count();
    let clock = Instant::now();
    let mut n = 0usize;
    for _ in 0..repeat {
        n += paths.iter().filter(|p| checker.path_free(std::hint::black_box(p))).count();
    }
    let ns = clock.elapsed().as_secs_f64() * 1e9 / (repeat as f64 * paths.len() as f64);
    println!(
        "lodestar path_free (grown rectangle every 0.5 cells, conservative): {ns:.0} ns per motion, {accepted} of {} accepted ({n})",
        paths.len()
    );
}

fn read(path: &str) -> (Vec<(String, Grid)>, Vec<Task>) {
    let text = std::fs::read_to_string(path).expect("read the task file");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("lodestar-car-tasks 1"), "not a car task file");
    let _car = lines.next().expect("car line");
    let n: usize = lines.next().and_then(|l| l.strip_prefix("maps ")).expect("maps N").parse().unwrap();
    let mut maps = Vec::new();
    for _ in 0..n {
        let head: Vec<&str> = lines.next().expect("map line").split(' ').collect();
        let (w, h): (u32, u32) = (head[2].parse().unwrap(), head[3].parse().unwrap());
        let mut cells = Vec::new();
        for _ in 0..h {
            cells.extend(lines.next().expect("row").chars().map(|c| c == '#'));
        }
        maps.push((head[1].to_string(), Grid::from_cells(w, h, cells).expect("rows")));
    }
    let n: usize = lines.next().and_then(|l| l.strip_prefix("tasks ")).expect("tasks N").parse().unwrap();
    let tasks = (0..n)
        .map(|_| {
            let v: Vec<f64> = lines.next().expect("task").split(' ').skip(1).map(|t| t.parse().unwrap()).collect();
            Task { map: v[0] as usize, start: Pose::new(v[1], v[2], v[3]), goal: Pose::new(v[4], v[5], v[6]) }
        })
        .collect();
    (maps, tasks)
}

fn run(path: &str, runs: u64, budget: f64, planners: &[String], hybrid: HybridAStarOptions) {
    let (maps, tasks) = read(path);
    let car = Car::default();
    println!("planner,family,task,run,solved,first_s,final_cost,seconds,history,iterations");
    for (t, task) in tasks.iter().enumerate() {
        let (family, grid) = &maps[task.map];
        let checker = FootprintChecker::new(grid, car, MOTION_RESOLUTION).expect("the car fits");
        for planner in planners {
            for r in 0..runs {
                let mut rng = stream(7, &[t as u64, r]);
                let clock = Instant::now();
                let query = CarQuery {
                    start: task.start,
                    goal: task.goal,
                    planner: CarPlanner::from_name(planner).unwrap_or_else(|| panic!("unknown planner {planner}")),
                    budget,
                    hybrid,
                    rrt: CarRrtOptions::default(),
                    sampler: CarSampler::Uniform,
                    area: None,
                };
                let result = plan_car(grid, &checker, &query, &mut rng, clock);
                let seconds = clock.elapsed().as_secs_f64();
                let history: Vec<String> =
                    result.history.iter().map(|i| format!("{:.6}:{:.6}", i.seconds, i.cost)).collect();
                println!(
                    "lodestar_{},{family},{t},{r},{},{},{},{seconds:.6},{},{}",
                    planner.replace('-', "_"),
                    result.solved() as u8,
                    result.history.first().map_or(String::new(), |i| format!("{:.6}", i.seconds)),
                    result.cost.map_or(String::new(), |c| format!("{c:.6}")),
                    history.join(";"),
                    result.iterations,
                );
            }
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("write") => write(
            &args[2],
            arg(&args, "--maps-per-family", 2),
            arg(&args, "--tasks-per-map", 1),
            arg(&args, "--min-distance", 100.0),
        ),
        Some("write-motions") => write_motions(&args[2]),
        Some("check") => check_motions(&args[2], arg(&args, "--repeat", 200)),
        Some("run") => {
            let planners: String = arg(&args, "--planners", CarPlanner::ALL.map(CarPlanner::name).join(","));
            let planners: Vec<String> = planners.split(',').map(str::to_string).collect();
            let hybrid = HybridAStarOptions {
                heuristic_weight: arg(&args, "--hybrid-weight", 1.5),
                step: arg(&args, "--hybrid-step", HybridAStarOptions::default().step),
                ..HybridAStarOptions::default()
            };
            run(&args[2], arg(&args, "--runs", 3), arg(&args, "--budget", 1.0), &planners, hybrid)
        }
        _ => {
            eprintln!("usage: car_tasks write FILE [--maps-per-family N] [--tasks-per-map K] [--min-distance D]");
            eprintln!("       car_tasks run FILE [--runs R] [--budget S] [--planners a,b]");
            eprintln!("       car_tasks write-motions FILE | car_tasks check FILE [--repeat R]");
            std::process::exit(2);
        }
    }
}

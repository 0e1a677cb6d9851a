//! What each car region kind is worth to a car planner, as an oracle (the region computed, not
//! predicted, so its cost is left out): on held-out seeded maps, failure-aware time to 1.05× the
//! best-known cost for the strongest classical planner (`hybrid-informed`), uniform Informed
//! RRT*, and both with (x, y) drawn from the swept RRT union or the near-optimal band at the
//! model's 64² resolution; `confined`: Hybrid A* searches only the region grown by 3 cells
//! first. A learned region is worth at most its oracle, less its prediction.
//!
//! `cargo run --release -p lodestar-planner --example car_oracle [SIZE|DIR] [MAPS] [SEEDS] [BUDGET] [MU]`
//! (defaults: 201² maps, 2 maps × 2 tasks per family ≥ SIZE/2 apart, 3 seeds, 1 s, μ = 0.1: a
//! draw is uniform with probability μ; the regions as `pipeline/car.toml` makes them: 10 RRT runs,
//! δ = 0.1). With a folder of MovingAI `.map` files instead of a size, one task per map at full
//! size, ≥ half its side apart. Runs go two at a time, one per core.

use lodestar_planner::RegionCells;
use lodestar_planner::car::*;
use lodestar_world::rng::stream;
use lodestar_world::{MapFamily, Pose, RegionMask};
use rayon::prelude::*;
use std::time::Instant;

fn arg<T: std::str::FromStr>(i: usize, default: T) -> T {
    std::env::args().nth(i).map_or(default, |a| a.parse().ok().expect("a number"))
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Region {
    None,
    Swept,
    Band,
}

/// (name, planner, region, whether Hybrid A* is confined to the grown region first).
const METHODS: [(&str, CarPlanner, Region, bool); 7] = [
    ("hybrid-informed", CarPlanner::HybridInformed, Region::None, false),
    ("hybrid-informed + band", CarPlanner::HybridInformed, Region::Band, false),
    ("hybrid-informed + band, confined", CarPlanner::HybridInformed, Region::Band, true),
    ("hybrid-informed + swept, confined", CarPlanner::HybridInformed, Region::Swept, true),
    ("informed-rrt-star", CarPlanner::InformedRrtStar, Region::None, false),
    ("informed-rrt-star + swept", CarPlanner::InformedRrtStar, Region::Swept, false),
    ("informed-rrt-star + band", CarPlanner::InformedRrtStar, Region::Band, false),
];

struct Task {
    family: String,
    grid: lodestar_world::Grid,
    checker: FootprintChecker,
    start: Pose,
    goal: Pose,
    swept: RegionCells,
    band: RegionCells,
    swept_area: SearchArea,
    band_area: SearchArea,
    upper: Option<f64>,
}

fn cells(mask: &RegionMask, grid: &lodestar_world::Grid, task: (Pose, Pose)) -> RegionCells {
    RegionCells::new(mask.free_cells(grid), grid.width(), task.0.point(), task.1.point())
}

/// The failure-aware median: a miss is slower than every hit.
fn median(mut v: Vec<Option<f64>>) -> Option<f64> {
    v.sort_by(|a, b| match (a, b) {
        (Some(a), Some(b)) => a.total_cmp(b),
        (Some(_), None) => std::cmp::Ordering::Less,
        (None, Some(_)) => std::cmp::Ordering::Greater,
        (None, None) => std::cmp::Ordering::Equal,
    });
    v[v.len() / 2]
}

fn main() {
    let first = std::env::args().nth(1).unwrap_or_default();
    let folder = std::path::Path::new(&first).is_dir().then(|| std::path::PathBuf::from(&first));
    let (maps, seeds, budget, mu): (u64, u64, f64, f64) = (arg(2, 2), arg(3, 3), arg(4, 1.0), arg(5, 0.1));
    rayon::ThreadPoolBuilder::new().num_threads(2).build_global().expect("first pool");
    let mut grids: Vec<(String, lodestar_world::Grid, usize)> = Vec::new();
    match &folder {
        Some(dir) => {
            let mut files: Vec<_> = std::fs::read_dir(dir)
                .expect("a folder")
                .map(|e| e.expect("an entry").path())
                .filter(|p| p.extension().is_some_and(|e| e == "map"))
                .collect();
            files.sort();
            for f in files {
                let grid = lodestar_world::io::load_movingai(&f).expect("a MovingAI map");
                grids.push((f.file_stem().unwrap().to_string_lossy().into_owned(), grid, 1));
            }
        }
        None => {
            // Held out: a seed no dataset config uses.
            let size: u32 = arg(1, 201);
            for family in MapFamily::ALL {
                for m in 0..maps {
                    let grid = family.generate(size, size, &mut stream(90_210, &[m, family as u64]));
                    grids.push((family.name().to_owned(), grid, 2));
                }
            }
        }
    }
    let gt = CarGroundTruthOptions { runs: 10, max_iterations: 5000, ..CarGroundTruthOptions::default() };
    let mut tasks = Vec::new();
    for (m, (name, grid, count)) in grids.iter().enumerate() {
        let m = m as u64;
        let checker = FootprintChecker::new(grid, Car::default(), MOTION_RESOLUTION).expect("the car fits");
        let apart = grid.width().min(grid.height()) as f64 / 2.0;
        let pairs = sample_car_tasks(grid, &checker, *count, apart, &mut stream(90_210, &[m, 1]));
        for (t, &(s, g)) in pairs.iter().enumerate() {
            let truth = car_ground_truth(&checker, s, g, &gt, 3, &[m, t as u64]);
            let upper = car_upper_bound(grid, &checker, s, g, &truth, 3, &[m, t as u64, 1]);
            let band = car_near_optimal_band(grid, &checker, s, g, 0.1, upper, &CarBandOptions::default());
            let swept = cells(&truth.region(&checker, 64), grid, (s, g));
            let band = cells(&band.region(&checker, 64), grid, (s, g));
            let (w, h) = (grid.width(), grid.height());
            let swept_area = SearchArea::grown(swept.cells(), w, h, REGION_GROW, s.point(), g.point());
            let band_area = SearchArea::grown(band.cells(), w, h, REGION_GROW, s.point(), g.point());
            let (grid, checker) = (grid.clone(), checker.clone());
            let family = name.clone();
            tasks.push(Task { family, grid, checker, start: s, goal: g, swept, band, swept_area, band_area, upper });
        }
    }
    println!(
        "{} tasks on {} maps ({}), {seeds} seeds, {budget} s, μ = {mu}; oracle regions at 64²",
        tasks.len(),
        grids.len(),
        folder.as_ref().map_or("five generated families, held-out seed".to_string(), |d| d.display().to_string())
    );
    // Every run's (method, task, seed) → its history; runs are independent, two at a time.
    // Methods interleaved, so that no method's runs share the machine only with their own kind.
    let runs: Vec<(usize, usize, u64)> = (0..tasks.len())
        .flat_map(|t| (0..seeds).flat_map(move |s| (0..METHODS.len()).map(move |m| (m, t, s))))
        .collect();
    let results: Vec<CarPlanResult> = runs
        .par_iter()
        .map(|&(m, t, seed)| {
            let (_, planner, region, confined) = METHODS[m];
            let task = &tasks[t];
            let sampler = match region {
                Region::None => CarSampler::Uniform,
                Region::Swept => CarSampler::Region { region: &task.swept, mu },
                Region::Band => CarSampler::Region { region: &task.band, mu },
            };
            let area = match region {
                _ if !confined => None,
                Region::None => None,
                Region::Swept => Some(&task.swept_area),
                Region::Band => Some(&task.band_area),
            };
            let q = CarQuery {
                start: task.start,
                goal: task.goal,
                planner,
                budget,
                hybrid: HybridAStarOptions { heuristic_weight: 1.5, ..HybridAStarOptions::default() },
                rrt: CarRrtOptions::default(),
                sampler,
                area,
            };
            plan_car(&task.grid, &task.checker, &q, &mut stream(seed, &[t as u64, 77]), Instant::now())
        })
        .collect();
    // The best-known cost: every run's best here and the ground truth's upper bound.
    let mut best: Vec<f64> = tasks.iter().map(|t| t.upper.unwrap_or(f64::INFINITY)).collect();
    for (&(_, t, _), r) in runs.iter().zip(&results) {
        if let Some(c) = r.cost {
            best[t] = best[t].min(c);
        }
    }
    println!(
        "| method | runs | solved | first path (ms) | reached 1.05 | time to 1.05 (ms) | ×hybrid-informed | reached 1.01 | time to 1.01 (ms) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut reference = None;
    for (m, (name, _, _, _)) in METHODS.iter().enumerate() {
        let mine: Vec<(usize, &CarPlanResult)> =
            runs.iter().zip(&results).filter(|((mm, _, _), _)| *mm == m).map(|(&(_, t, _), r)| (t, r)).collect();
        let first: Vec<Option<f64>> = mine.iter().map(|(_, r)| r.history.first().map(|i| i.seconds)).collect();
        let reach: Vec<Option<f64>> =
            mine.iter().map(|&(t, r)| r.first_at_or_below(1.05 * best[t] + 1e-9).map(|i| i.seconds)).collect();
        let tight: Vec<Option<f64>> =
            mine.iter().map(|&(t, r)| r.first_at_or_below(1.01 * best[t] + 1e-9).map(|i| i.seconds)).collect();
        let reached_tight = tight.iter().filter(|f| f.is_some()).count();
        let solved = first.iter().filter(|f| f.is_some()).count();
        let reached = reach.iter().filter(|f| f.is_some()).count();
        let med = median(reach.clone());
        if m == 0 {
            reference = med;
        }
        let ms = |v: Option<f64>| v.map_or("miss".to_string(), |s| format!("{:.1}", s * 1e3));
        let ratio = match (reference, med) {
            (Some(r), Some(x)) => format!("{:.2}", r / x),
            (None, Some(_)) => "≥ ∞".into(),
            _ => "—".into(),
        };
        println!(
            "| {name} | {} | {:.0}% | {} | {:.0}% | {} | {ratio} | {:.0}% | {} |",
            mine.len(),
            100.0 * solved as f64 / mine.len() as f64,
            ms(median(first)),
            100.0 * reached as f64 / mine.len() as f64,
            ms(med),
            100.0 * reached_tight as f64 / mine.len() as f64,
            ms(median(tight))
        );
    }
    let mut per_map: Vec<&str> = tasks.iter().map(|t| t.family.as_str()).collect();
    per_map.dedup();
    println!("tasks on: {per_map:?}");
}

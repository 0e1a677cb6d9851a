//! `lodestar plan`: answer one query (map, start, goal) with a path, for a point robot or (in
//! `car.rs`) a car.

mod car;

use crate::exit::bad_input;
use anyhow::Context;
use clap::{Args, ValueEnum};
use lodestar_planner::{
    Arrival, CollisionChecker, PlanResult, PointPlan, PointPlanner, PointQuery, QUERY_WORK, RegionCells, RrtOptions,
    RrtStarOptions, Sampler, default_range, optimal_path, plan_point,
};
use lodestar_world::picture::{Canvas, GREEN, GREY, ORANGE};
use lodestar_world::rng::stream;
use lodestar_world::{Grid, PngImport, Point, RegionMask, load_map, load_region_png};
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PlannerKind {
    /// Point robot, its default: the exact shortest path (visibility graph + A*); falls back to
    /// informed-rrt-star, and says so, when a map needs more than its work budget.
    Exact,
    /// RRT: the first path found.
    Rrt,
    /// RRT*, uniform samples.
    RrtStar,
    /// Informed RRT*: after the first path, samples from the ellipse that can still improve it.
    InformedRrtStar,
    /// RRT* sampling the region with probability 1 − μ (the paper's planner).
    HeuristicRrtStar,
    /// Informed RRT* sampling the region's cells inside the ellipse with probability 1 − μ.
    HeuristicInformedRrtStar,
    /// Car only: Hybrid A* (72 headings, analytic expansion), then shortcut.
    HybridAStar,
    /// Car only, its default: anytime Hybrid A* seeding Informed RRT* for the rest of --time.
    HybridInformed,
}

/// The robot a query plans for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RobotKind {
    /// A point (poses X,Y).
    Point,
    /// A car: --footprint, --turning-radius, --motion, --reference (poses X,Y,θ).
    Car,
}

/// Which way a car may drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MotionKind {
    /// Forward only (Dubins).
    Dubins,
    /// Forward and reverse (Reeds–Shepp).
    ReedsShepp,
}

/// Where a car's pose sits on its footprint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ReferenceKind {
    Centre,
    /// The middle of the rear edge (no rear overhang).
    RearAxle,
}

impl PlannerKind {
    pub(super) fn name(self) -> String {
        self.to_possible_value().map(|v| v.get_name().to_owned()).unwrap_or_default()
    }

    pub(super) fn heuristic(self) -> bool {
        matches!(self, Self::HeuristicRrtStar | Self::HeuristicInformedRrtStar)
    }

    /// The point planner of this name (`None` for the car-only ones).
    fn point(self) -> Option<PointPlanner> {
        PointPlanner::from_name(&self.name())
    }
}

/// A query's start or goal: X,Y, or X,Y,θ for a car.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QueryPose {
    pub point: Point,
    pub theta: Option<f64>,
}

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Map file: .png (dark = obstacle), .map (MovingAI) or .yaml (ROS map_server).
    #[arg(long)]
    map: PathBuf,
    /// Start as X,Y in cells (continuous; 10.5,20.5 is the centre of cell (10, 20)); for a car
    /// X,Y,θ, θ in radians counter-clockwise from +x.
    #[arg(long, value_parser = super::parse_query_pose, allow_hyphen_values = true)]
    start: QueryPose,
    /// Goal as X,Y in cells (a car: X,Y,θ).
    #[arg(long, value_parser = super::parse_query_pose, allow_hyphen_values = true)]
    goal: QueryPose,
    /// Default: heuristic-informed-rrt-star with --checkpoint or --region, exact otherwise; for
    /// a car, hybrid-informed.
    #[arg(long, value_enum)]
    planner: Option<PlannerKind>,
    /// The robot: a point, or a car with a rectangular footprint and a turning radius.
    #[arg(long, value_enum, default_value_t = RobotKind::Point)]
    robot: RobotKind,
    /// A car's footprint, LENGTHxWIDTH in cells.
    #[arg(long, default_value = "4x2")]
    footprint: String,
    /// A car's minimum turning radius in cells.
    #[arg(long, default_value_t = 8.0)]
    turning_radius: f64,
    /// A car's motion model.
    #[arg(long, value_enum, default_value_t = MotionKind::ReedsShepp)]
    motion: MotionKind,
    /// Where a car's pose sits on its footprint.
    #[arg(long, value_enum, default_value_t = ReferenceKind::Centre)]
    reference: ReferenceKind,
    /// Region picture for heuristic RRT* (green = region), any resolution.
    #[arg(long, conflicts_with = "checkpoint")]
    region: Option<PathBuf>,
    /// A checkpoint folder (or its object-store URL, or a run's folder or URL for its `latest`):
    /// its generator predicts the region, and the planner defaults to heuristic RRT*.
    #[arg(long)]
    checkpoint: Option<String>,
    /// Share of uniform samples in heuristic RRT* (heuristic-informed-rrt-star widens it while
    /// the cost stalls, so a region around the wrong corridor cannot trap it).
    #[arg(long, default_value_t = 0.1)]
    mu: f64,
    /// With --checkpoint: predict first, then switch the sampler to the region at this iteration
    /// (reproducible to the byte). Without it the planner starts at once and switches when the
    /// prediction, running beside it, arrives.
    #[arg(long, requires = "checkpoint")]
    region_at_iteration: Option<u32>,
    /// PNG map threshold: pixels darker than this are obstacles.
    #[arg(long, default_value_t = 128)]
    threshold: u8,
    /// Longest edge of the tree, in cells (default: OMPL's rule, a fifth of the map's diagonal,
    /// 56.85 on 201×201). `--step` is the same setting.
    #[arg(long, alias = "step")]
    range: Option<f64>,
    /// Probability of sampling the goal itself.
    #[arg(long, default_value_t = 0.05)]
    goal_bias: f64,
    /// A node this close to the goal (with a free segment to it) connects to it.
    #[arg(long, default_value_t = 5.0)]
    goal_radius: f64,
    /// Seconds the RRT* planners improve the path for.
    #[arg(long, default_value_t = 0.25)]
    time: f64,
    /// Seconds to keep searching while no path is found yet (then the answer is "no path").
    #[arg(long, default_value_t = 10.0)]
    give_up: f64,
    /// Stop at this many iterations, whatever the time (for runs reproducible to the byte).
    #[arg(long)]
    max_iterations: Option<u32>,
    /// Stop as soon as the path costs this much or less.
    #[arg(long)]
    target_cost: Option<f64>,
    /// Seed of the planner's random stream (the same seed, map and query give the same path).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also compute the exact optimum (visibility graph) and report the cost ratio.
    #[arg(long)]
    optimum: bool,
    /// Picture of the map, region, tree and path.
    #[arg(long)]
    png: Option<PathBuf>,
    /// The result as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn check_point(grid: &Grid, checker: &CollisionChecker, p: Point, flag: &str, map: &Path) -> anyhow::Result<()> {
    if !grid.contains(p) {
        return Err(bad_input(format!(
            "--{flag} {},{} is off the map {} ({}×{} cells; x in [0, {}), y in [0, {}))",
            p.x,
            p.y,
            map.display(),
            grid.width(),
            grid.height(),
            grid.width(),
            grid.height()
        )));
    }
    if !checker.point_free(p) {
        let (cx, cy) = p.cell();
        return Err(bad_input(format!(
            "--{flag} {},{} is inside obstacle cell ({cx}, {cy}) of {}",
            p.x,
            p.y,
            map.display()
        )));
    }
    Ok(())
}

pub fn run(a: PlanArgs) -> anyhow::Result<()> {
    if a.robot == RobotKind::Car {
        return car::run(a);
    }
    if let Some(p) = a.planner.filter(|p| matches!(p, PlannerKind::HybridAStar | PlannerKind::HybridInformed)) {
        return Err(bad_input(format!("--planner {} plans for a car: add --robot car", p.name())));
    }
    if a.start.theta.is_some() || a.goal.theta.is_some() {
        tracing::warn!("a point robot has no heading: the θ of --start/--goal is ignored (--robot car uses it)");
    }
    let (start, goal) = (a.start.point, a.goal.point);
    let planner = a.planner.unwrap_or(if a.checkpoint.is_some() || a.region.is_some() {
        PlannerKind::HeuristicInformedRrtStar
    } else {
        PlannerKind::Exact
    });
    if planner == PlannerKind::Exact && (a.checkpoint.is_some() || a.region.is_some()) {
        return Err(bad_input(
            "--planner exact takes no --region or --checkpoint: drop them, or pick heuristic-informed-rrt-star",
        ));
    }
    let grid = load_map(&a.map, PngImport { threshold: a.threshold })?;
    let checker = CollisionChecker::new(&grid);
    check_point(&grid, &checker, start, "start", &a.map)?;
    check_point(&grid, &checker, goal, "goal", &a.map)?;
    if !grid.components().connected(start, goal) {
        return Err(bad_input(format!(
            "the goal {},{} cannot be reached from the start {},{} on {}: no continuous free path joins them",
            goal.x,
            goal.y,
            start.x,
            start.y,
            a.map.display()
        )));
    }
    let range = a.range.unwrap_or_else(|| default_range(grid.width(), grid.height()));
    let positive = |v: f64| v > 0.0 && v.is_finite();
    if !(positive(range)
        && positive(a.goal_radius)
        && (0.0..=1.0).contains(&a.goal_bias)
        && (0.0..=1.0).contains(&a.mu))
    {
        return Err(bad_input("--range and --goal-radius must be positive; --goal-bias and --mu in [0, 1]"));
    }
    if !(positive(a.time) && a.time <= 3600.0 && positive(a.give_up) && a.give_up <= 3600.0) {
        return Err(bad_input("--time and --give-up must be positive seconds, at most 3600"));
    }
    if a.target_cost.is_some_and(|c| !positive(c)) {
        return Err(bad_input("--target-cost must be a positive path length in cells"));
    }
    // RRT stops at its first path; a cap keeps an unlucky run bounded in memory.
    let default_cap = if planner == PlannerKind::Rrt { 1_000_000 } else { u32::MAX };
    let opts = RrtOptions {
        step: range,
        goal_bias: a.goal_bias,
        goal_radius: a.goal_radius,
        max_iterations: a.max_iterations.unwrap_or(default_cap),
    };
    let star = RrtStarOptions {
        stop_at_cost: a.target_cost,
        time_limit: Some(a.time),
        unsolved_time_limit: Some(a.give_up.max(a.time)),
        informed: matches!(
            planner,
            PlannerKind::InformedRrtStar | PlannerKind::HeuristicInformedRrtStar | PlannerKind::Exact
        ),
        widen_on_stall: planner == PlannerKind::HeuristicInformedRrtStar,
        ..RrtStarOptions::default()
    };
    let keep_tree = a.png.is_some();
    let mut rng = stream(a.seed, &[]);
    let query = PointQuery {
        start,
        goal,
        planner: planner.point().expect("car planners are refused above"),
        opts,
        star,
        sampler: Sampler::Uniform,
        exact_work: QUERY_WORK,
        keep_tree,
    };
    let (planned, region) = if planner == PlannerKind::Exact {
        (plan_point(&checker, &query, &mut rng), None)
    } else {
        let region = match (&a.region, &a.checkpoint) {
            (Some(path), _) => Guide::Given(load_region_png(path)?),
            (None, Some(location)) => Guide::Predicted(super::open_checkpoint(location)?),
            (None, None) if planner.heuristic() => {
                return Err(bad_input(format!("--planner {} needs --region FILE or --checkpoint DIR", planner.name())));
            }
            (None, None) => Guide::None,
        };
        guided(&a, &grid, &checker, region, &query, &mut rng)?
    };
    let PointPlan { result, used, fell_back, exact_seconds } = planned;
    let used = PlannerKind::from_str(used.name(), false).expect("every point planner is a CLI planner");
    let optimum = match (used, a.optimum) {
        (PlannerKind::Exact, _) => result.cost,
        (_, true) => match optimal_path(&checker, start, goal) {
            Ok(o) => o.map(|o| o.cost),
            Err(e) => {
                tracing::warn!("no exact optimum to compare with: {e}");
                None
            }
        },
        (_, false) => None,
    };
    if let Some(why) = &fell_back {
        println!("exact: {why}; fell back to informed-rrt-star");
    }
    report(used, &result, optimum, &opts);
    if let Some(path) = &a.png {
        draw(&grid, region.as_ref().map(|r| &r.mask), &result, start, goal, path)?;
    }
    if let Some(path) = &a.json {
        let doc = serde_json::json!({
            "map": a.map, "start": start, "goal": goal,
            "planner": used.name(), "requested_planner": planner.name(), "fell_back": fell_back,
            "exact_seconds": exact_seconds,
            "options": opts, "rrt_star": star, "seed": a.seed,
            "optimum": optimum, "result": result,
            "region": region.as_ref().map(|r| serde_json::json!({
                "source": r.source, "pixels": r.mask.count(),
                "predict_seconds": r.predict_seconds, "arrived": result.region_arrived,
            })),
        });
        lodestar_world::atomic_write(path, serde_json::to_string_pretty(&doc)?.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Where a sampling planner's region comes from.
enum Guide {
    None,
    Given(RegionMask),
    Predicted(super::CheckpointSource),
}

/// The region a run sampled, for the report.
struct ShownRegion {
    mask: RegionMask,
    source: String,
    predict_seconds: Option<f64>,
}

/// Loads a checkpoint and predicts a query's region: its mask, its free map cells, and the
/// seconds both took.
fn predict_region(
    dir: &Path,
    grid: &Grid,
    start: Point,
    goal: Point,
    seed: u64,
) -> anyhow::Result<(RegionMask, Vec<u32>, f64)> {
    let clock = std::time::Instant::now();
    let predictor = lodestar_gan::RegionPredictor::load(dir)?;
    if predictor.conditioning == lodestar_gan::Conditioning::Pose {
        return Err(bad_input(format!(
            "--checkpoint {}: a car's model (model.conditioning = \"pose\"): plan with --robot car and X,Y,θ poses",
            dir.display()
        )));
    }
    let region = predictor.predict(grid, start, goal, seed)?;
    Ok((region.mask, region.cells, clock.elapsed().as_secs_f64()))
}

/// A sampling planner, with its region given, predicted before planning
/// (`--region-at-iteration`), or predicted while it plans.
fn guided(
    a: &PlanArgs,
    grid: &Grid,
    checker: &CollisionChecker,
    guide: Guide,
    query: &PointQuery<'_>,
    rng: &mut lodestar_world::rng::StreamRng,
) -> anyhow::Result<(PointPlan, Option<ShownRegion>)> {
    let (start, goal) = (a.start.point, a.goal.point);
    let planner = query.planner;
    let run = |sampler: Sampler<'_>, rng: &mut lodestar_world::rng::StreamRng| {
        plan_point(checker, &PointQuery { sampler, ..*query }, rng)
    };
    let cells_of = |mask: &RegionMask| RegionCells::new(mask.free_cells(grid), grid.width(), start, goal);
    let warn_empty = |cells: &RegionCells| {
        if cells.is_empty() {
            tracing::warn!("the region holds no free cell of the map; sampling uniformly");
        }
    };
    let guide = match guide {
        Guide::Given(_) | Guide::Predicted(_) if !planner.heuristic() => {
            tracing::warn!("--planner {} samples uniformly: the region is not used", planner.name());
            Guide::None
        }
        other => other,
    };
    match guide {
        Guide::None => Ok((run(Sampler::Uniform, rng), None)),
        Guide::Given(mask) => {
            let cells = cells_of(&mask);
            warn_empty(&cells);
            let result = run(Sampler::Region { region: &cells, mu: a.mu }, rng);
            let source = a.region.as_ref().map(|p| p.display().to_string()).unwrap_or_default();
            Ok((result, Some(ShownRegion { mask, source, predict_seconds: None })))
        }
        Guide::Predicted(source) => {
            let shown = source.url.clone().unwrap_or_else(|| source.dir.display().to_string());
            let seed = a.seed;
            if let Some(at) = a.region_at_iteration {
                let (mask, cells, predict_seconds) = predict_region(&source.dir, grid, start, goal, seed)?;
                println!("region: {} of 64×64 pixels predicted by {shown}, used from iteration {at}", mask.count());
                let cells = RegionCells::new(cells, grid.width(), start, goal);
                warn_empty(&cells);
                let result = run(Sampler::Late { arrival: Arrival::AtIteration(at, &cells), mu: a.mu }, rng);
                let region = ShownRegion { mask, source: shown, predict_seconds: Some(predict_seconds) };
                return Ok((result, Some(region)));
            }
            // The prediction (model load included) runs beside the planner, which starts
            // uniform at once and switches when the region lands in `cell`.
            let cell: Arc<OnceLock<RegionCells>> = Arc::new(OnceLock::new());
            let predicting = {
                let (cell, grid, dir) = (cell.clone(), grid.clone(), source.dir.clone());
                std::thread::spawn(move || -> anyhow::Result<(RegionMask, f64)> {
                    let (mask, cells, seconds) = predict_region(&dir, &grid, start, goal, seed)?;
                    let _ = cell.set(RegionCells::new(cells, grid.width(), start, goal));
                    Ok((mask, seconds))
                })
            };
            let planned = run(Sampler::Late { arrival: Arrival::Signal(&cell), mu: a.mu }, rng);
            // A prediction still running when the planner is done is not waited for.
            if !predicting.is_finished() {
                println!("region: still being predicted by {shown} when planning ended; the run sampled uniformly");
                return Ok((planned, None));
            }
            let (mask, predict_seconds) =
                predicting.join().map_err(|_| anyhow::anyhow!("the prediction thread panicked"))??;
            match planned.result.region_arrived {
                Some((it, at)) => println!(
                    "region: {} of 64×64 pixels predicted by {shown} in {:.1} ms, used from iteration {it} ({:.1} ms)",
                    mask.count(),
                    predict_seconds * 1e3,
                    at * 1e3
                ),
                None => println!(
                    "region: {} of 64×64 pixels predicted by {shown} in {:.1} ms, after the planner's last iteration",
                    mask.count(),
                    predict_seconds * 1e3
                ),
            }
            warn_empty(cell.get().expect("set by the finished prediction"));
            Ok((planned, Some(ShownRegion { mask, source: shown, predict_seconds: Some(predict_seconds) })))
        }
    }
}

fn report(planner: PlannerKind, r: &PlanResult, optimum: Option<f64>, opts: &RrtOptions) {
    if let (PlannerKind::Exact, Some(cost), Some(path)) = (planner, r.cost, &r.path) {
        println!(
            "exact: path found, cost {cost:.3} (the optimum), {} vertices, {:.3} ms (visibility graph)",
            path.len(),
            r.seconds * 1e3
        );
        return;
    }
    let planner = planner.name();
    match r.cost {
        Some(cost) => {
            print!("{planner}: path found, cost {cost:.3}");
            if let Some(o) = optimum {
                print!(" (optimum {o:.3}, ratio {:.4})", cost / o);
            }
            println!();
            if let (Some(first), Some(last)) = (r.history.first(), r.history.last()) {
                println!(
                    "  first path: cost {:.3} after {:.3} ms, {} iterations, {} nodes",
                    first.cost,
                    first.seconds * 1e3,
                    first.iteration,
                    first.nodes
                );
                println!(
                    "  last improvement: cost {:.3} after {:.3} ms, {} iterations, {} nodes",
                    last.cost,
                    last.seconds * 1e3,
                    last.iteration,
                    last.nodes
                );
            }
        }
        None if r.iterations >= opts.max_iterations => println!(
            "{planner}: no path within the cap of {} iterations (not an error; raise --max-iterations)",
            r.iterations
        ),
        None => println!(
            "{planner}: no path within {:.2} s, {} iterations (not an error; raise --give-up)",
            r.seconds, r.iterations
        ),
    }
    println!(
        "  {} iterations, {} nodes, {:.3} ms, {} improvements, range {:.2}",
        r.iterations,
        r.nodes,
        r.seconds * 1e3,
        r.history.len(),
        opts.step
    );
}

fn draw(
    grid: &Grid,
    region: Option<&RegionMask>,
    r: &PlanResult,
    s: Point,
    g: Point,
    out: &Path,
) -> anyhow::Result<()> {
    let mut canvas = Canvas::of_map(grid, 804);
    if let Some(region) = region {
        canvas.region(region, GREEN);
    }
    for (a, b) in r.tree.iter().flatten() {
        canvas.line(*a, *b, GREY, 1);
    }
    if let Some(path) = &r.path {
        canvas.polyline(path, ORANGE, 3);
    }
    canvas.start_goal(s, g);
    canvas.save(out)?;
    Ok(())
}

//! `lodestar plan`: answer one query (map, start, goal) with a path, for a point robot or (in
//! `car.rs`) a car.

mod car;

use crate::exit::bad_input;
use anyhow::Context;
use clap::{Args, ValueEnum};
use lodestar_planner::{
    CollisionChecker, PlanResult, RegionCells, RrtOptions, RrtStarOptions, Sampler, default_range, optimal_path, rrt,
    rrt_star,
};
use lodestar_world::picture::{Canvas, GREEN, GREY, ORANGE};
use lodestar_world::rng::stream;
use lodestar_world::{Grid, PngImport, Point, RegionMask, load_map, load_region_png};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PlannerKind {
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
    /// Default: heuristic-informed-rrt-star with --checkpoint or --region, informed-rrt-star
    /// otherwise; for a car, hybrid-informed.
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
    /// Share of uniform samples in heuristic RRT*.
    #[arg(long, default_value_t = 0.1)]
    mu: f64,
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
        PlannerKind::InformedRrtStar
    });
    let grid = load_map(&a.map, PngImport { threshold: a.threshold }).map_err(|e| bad_input(e.to_string()))?;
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
        informed: matches!(planner, PlannerKind::InformedRrtStar | PlannerKind::HeuristicInformedRrtStar),
        ..RrtStarOptions::default()
    };
    let region = match (&a.region, &a.checkpoint, planner) {
        (Some(path), _, _) => Some(load_region_png(path).map_err(|e| bad_input(e.to_string()))?),
        (None, Some(location), _) => {
            let source = super::open_checkpoint(location)?;
            // The checkpoint's meta.json sets the threshold, point radius and repair.
            let predictor = lodestar_gan::RegionPredictor::load(&source.dir).map_err(|e| bad_input(e.to_string()))?;
            let predicted = predictor.predict(&grid, start, goal, a.seed)?;
            let shown = source.url.clone().unwrap_or_else(|| source.dir.display().to_string());
            println!("region: {} of 64×64 pixels predicted by {shown}", predicted.mask.count());
            Some(predicted.mask)
        }
        (None, None, p) if p.heuristic() => {
            return Err(bad_input(format!("--planner {} needs --region FILE or --checkpoint DIR", p.name())));
        }
        (None, None, _) => None,
    };
    let region_cells = region.as_ref().map(|r| r.free_cells(&grid)).unwrap_or_default();
    let region_cells = RegionCells::new(region_cells, grid.width(), start, goal);
    let mut rng = stream(a.seed, &[]);
    let keep_tree = a.png.is_some();
    let result = match planner {
        PlannerKind::Rrt => rrt(&checker, start, goal, &opts, keep_tree, &mut rng),
        PlannerKind::RrtStar | PlannerKind::InformedRrtStar => {
            rrt_star(&checker, start, goal, &opts, &star, &Sampler::Uniform, keep_tree, &mut rng)
        }
        PlannerKind::HybridAStar | PlannerKind::HybridInformed => unreachable!("refused above"),
        PlannerKind::HeuristicRrtStar | PlannerKind::HeuristicInformedRrtStar => {
            if region_cells.is_empty() {
                tracing::warn!("the region holds no free cell of the map; sampling uniformly");
            }
            let sampler = Sampler::Region { region: &region_cells, mu: a.mu };
            rrt_star(&checker, start, goal, &opts, &star, &sampler, keep_tree, &mut rng)
        }
    };
    let optimum = match a.optimum.then(|| optimal_path(&checker, start, goal)) {
        Some(Ok(o)) => o.map(|o| o.cost),
        Some(Err(e)) => {
            tracing::warn!("no exact optimum to compare with: {e}");
            None
        }
        None => None,
    };
    report(planner, &result, optimum, &opts);
    if let Some(path) = &a.png {
        draw(&grid, region.as_ref(), &result, start, goal, path)?;
    }
    if let Some(path) = &a.json {
        let doc = serde_json::json!({
            "map": a.map, "start": start, "goal": goal,
            "planner": planner.name(), "options": opts, "rrt_star": star, "seed": a.seed,
            "optimum": optimum, "result": result,
        });
        lodestar_world::atomic_write(path, serde_json::to_string_pretty(&doc)?.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn report(planner: PlannerKind, r: &PlanResult, optimum: Option<f64>, opts: &RrtOptions) {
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

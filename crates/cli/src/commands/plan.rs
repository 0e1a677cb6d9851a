//! `lodestar plan`: answer one query (map, start, goal) with a path.

use crate::exit::bad_input;
use anyhow::Context;
use clap::{Args, ValueEnum};
use lodestar_planner::{
    CollisionChecker, PlanResult, RrtOptions, RrtStarOptions, Sampler, optimal_path, rrt, rrt_star,
};
use lodestar_world::picture::{Canvas, GREEN, GREY, ORANGE};
use lodestar_world::rng::stream;
use lodestar_world::{Grid, PngImport, Point, RegionMask, load_map, load_region_png};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PlannerKind {
    Rrt,
    RrtStar,
    HeuristicRrtStar,
}

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Map file: .png (dark = obstacle), .map (MovingAI) or .yaml (ROS map_server).
    #[arg(long)]
    map: PathBuf,
    /// Start as X,Y in cells (continuous; 10.5,20.5 is the centre of cell (10, 20)).
    #[arg(long, value_parser = super::parse_point, allow_hyphen_values = true)]
    start: Point,
    /// Goal as X,Y in cells.
    #[arg(long, value_parser = super::parse_point, allow_hyphen_values = true)]
    goal: Point,
    /// Default: heuristic-rrt-star with --checkpoint or --region, rrt-star otherwise.
    #[arg(long, value_enum)]
    planner: Option<PlannerKind>,
    /// Region picture for heuristic RRT* (green = region), any resolution.
    #[arg(long, conflicts_with = "checkpoint")]
    region: Option<PathBuf>,
    /// A checkpoint folder: its generator predicts the region, and the planner defaults to
    /// heuristic RRT*.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Share of uniform samples in heuristic RRT*.
    #[arg(long, default_value_t = 0.1)]
    mu: f64,
    /// PNG map threshold: pixels darker than this are obstacles.
    #[arg(long, default_value_t = 128)]
    threshold: u8,
    #[arg(long, default_value_t = 5.0)]
    step: f64,
    #[arg(long, default_value_t = 0.05)]
    goal_bias: f64,
    #[arg(long, default_value_t = 5.0)]
    goal_radius: f64,
    #[arg(long, default_value_t = 5000)]
    max_iterations: u32,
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

pub fn run(mut a: PlanArgs) -> anyhow::Result<()> {
    let planner = a.planner.unwrap_or(if a.checkpoint.is_some() || a.region.is_some() {
        PlannerKind::HeuristicRrtStar
    } else {
        PlannerKind::RrtStar
    });
    a.planner = Some(planner);
    let grid = load_map(&a.map, PngImport { threshold: a.threshold }).map_err(|e| bad_input(e.to_string()))?;
    let checker = CollisionChecker::new(&grid);
    check_point(&grid, &checker, a.start, "start", &a.map)?;
    check_point(&grid, &checker, a.goal, "goal", &a.map)?;
    if !grid.components().connected(a.start, a.goal) {
        return Err(bad_input(format!(
            "the goal {},{} cannot be reached from the start {},{} on {}: no continuous free path joins them",
            a.goal.x,
            a.goal.y,
            a.start.x,
            a.start.y,
            a.map.display()
        )));
    }
    if !(a.step > 0.0 && a.goal_radius > 0.0 && (0.0..=1.0).contains(&a.goal_bias) && (0.0..=1.0).contains(&a.mu)) {
        return Err(bad_input("--step and --goal-radius must be positive; --goal-bias and --mu in [0, 1]"));
    }
    let opts = RrtOptions {
        step: a.step,
        goal_bias: a.goal_bias,
        goal_radius: a.goal_radius,
        max_iterations: a.max_iterations,
    };
    let region = match (&a.region, &a.checkpoint, planner) {
        (Some(path), _, _) => Some(load_region_png(path).map_err(|e| bad_input(e.to_string()))?),
        (None, Some(dir), _) => {
            let mut predictor = lodestar_gan::RegionPredictor::load(dir).map_err(|e| bad_input(e.to_string()))?;
            if let Ok(meta) = lodestar_trainer::CheckpointMeta::load(dir) {
                predictor.threshold = meta.model.threshold;
                predictor.point_radius = meta.model.point_radius;
            }
            let predicted = predictor.predict(&grid, a.start, a.goal, a.seed)?;
            println!("region: {} of 64×64 pixels predicted by {}", predicted.mask.count(), dir.display());
            Some(predicted.mask)
        }
        (None, None, PlannerKind::HeuristicRrtStar) => {
            return Err(bad_input("--planner heuristic-rrt-star needs --region FILE or --checkpoint DIR"));
        }
        (None, None, _) => None,
    };
    let region_cells: Vec<u32> = region
        .as_ref()
        .map(|r| {
            r.to_map_cells(&grid)
                .iter()
                .enumerate()
                .filter(|(_, in_region)| **in_region)
                .map(|(i, _)| i as u32)
                .collect()
        })
        .unwrap_or_default();
    let mut rng = stream(a.seed, &[]);
    let keep_tree = a.png.is_some();
    let result = match planner {
        PlannerKind::Rrt => rrt(&checker, a.start, a.goal, &opts, keep_tree, &mut rng),
        PlannerKind::RrtStar => rrt_star(
            &checker,
            a.start,
            a.goal,
            &opts,
            &RrtStarOptions::default(),
            &Sampler::Uniform,
            keep_tree,
            &mut rng,
        ),
        PlannerKind::HeuristicRrtStar => {
            if region_cells.is_empty() {
                tracing::warn!("the region holds no free cell of the map; sampling uniformly");
            }
            let sampler = Sampler::Region { cells: &region_cells, mu: a.mu };
            rrt_star(&checker, a.start, a.goal, &opts, &RrtStarOptions::default(), &sampler, keep_tree, &mut rng)
        }
    };
    let optimum = a.optimum.then(|| optimal_path(&checker, a.start, a.goal).map(|o| o.cost)).flatten();
    report(&a, &result, optimum);
    if let Some(path) = &a.png {
        draw(&grid, region.as_ref(), &result, a.start, a.goal, path)?;
    }
    if let Some(path) = &a.json {
        let doc = serde_json::json!({
            "map": a.map, "start": a.start, "goal": a.goal,
            "planner": format!("{:?}", a.planner), "options": opts, "seed": a.seed,
            "optimum": optimum, "result": result,
        });
        lodestar_world::atomic_write(path, serde_json::to_string_pretty(&doc)?.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn report(a: &PlanArgs, r: &PlanResult, optimum: Option<f64>) {
    let planner = a.planner.and_then(|p| p.to_possible_value()).map(|v| v.get_name().to_owned()).unwrap_or_default();
    match r.cost {
        Some(cost) => {
            print!("{planner}: path found, cost {cost:.3}");
            if let Some(o) = optimum {
                print!(" (optimum {o:.3}, ratio {:.4})", cost / o);
            }
            println!();
            if let Some(first) = r.history.first() {
                println!(
                    "  first path: cost {:.3} after {} iterations, {} nodes, {:.3} ms",
                    first.cost,
                    first.iteration,
                    first.nodes,
                    first.seconds * 1e3
                );
            }
        }
        None => println!(
            "{planner}: no path within the cap of {} iterations (not an error; raise --max-iterations)",
            r.iterations
        ),
    }
    println!(
        "  {} iterations, {} nodes, {:.3} ms, {} improvements",
        r.iterations,
        r.nodes,
        r.seconds * 1e3,
        r.history.len()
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

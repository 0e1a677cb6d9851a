//! `lodestar plan --robot car`: one car query, answered by `lodestar_planner::car::plan_car`.

use super::{MotionKind, PlanArgs, PlannerKind, QueryPose, ReferenceKind};
use crate::exit::bad_input;
use anyhow::Context;
use lodestar_planner::RegionCells;
use lodestar_planner::car::{
    Car, CarPlanResult, CarPlanner, CarQuery, CarRrtOptions, CarSampler, FootprintChecker, HybridAStarOptions,
    MOTION_RESOLUTION, Motion, REGION_GROW, Reference, SearchArea, plan_car,
};
use lodestar_world::picture::{BLUE, Canvas, GREEN, GREY, ORANGE, RED};
use lodestar_world::rng::stream;
use lodestar_world::{Grid, PngImport, Pose, RegionMask, load_map, load_region_png};
use std::path::Path;
use std::time::Instant;

fn pose_of(q: QueryPose, flag: &str) -> anyhow::Result<Pose> {
    let theta = q.theta.ok_or_else(|| {
        bad_input(format!(
            "--{flag} {},{} needs a heading for a car: X,Y,θ with θ in radians (e.g. {},{},0)",
            q.point.x, q.point.y, q.point.x, q.point.y
        ))
    })?;
    Ok(Pose::new(q.point.x, q.point.y, theta))
}

pub fn run(a: PlanArgs) -> anyhow::Result<()> {
    let planner = match a.planner {
        None | Some(PlannerKind::HybridInformed) => CarPlanner::HybridInformed,
        Some(PlannerKind::HybridAStar) => CarPlanner::HybridAStar,
        Some(PlannerKind::RrtStar | PlannerKind::HeuristicRrtStar) => CarPlanner::RrtStar,
        Some(PlannerKind::InformedRrtStar | PlannerKind::HeuristicInformedRrtStar) => CarPlanner::InformedRrtStar,
        Some(p @ (PlannerKind::Rrt | PlannerKind::Exact)) => {
            return Err(bad_input(format!(
                "--planner {} plans for a point robot; a car takes hybrid-informed (the default), hybrid-a-star, rrt-star or informed-rrt-star",
                p.name()
            )));
        }
    };
    let heuristic = a.planner.is_some_and(PlannerKind::heuristic);
    let guided = a.region.is_some() || a.checkpoint.is_some();
    if heuristic && !guided {
        return Err(bad_input(
            "--planner heuristic-rrt-star and heuristic-informed-rrt-star sample a region: give --region FILE or --checkpoint DIR",
        ));
    }
    if a.region.is_some() && !heuristic {
        return Err(bad_input(
            "a car samples a given --region FILE with --planner heuristic-rrt-star or heuristic-informed-rrt-star \
             (with --checkpoint, every car planner uses the predicted region)",
        ));
    }
    let (length, width) = Car::parse_footprint(&a.footprint).map_err(|e| bad_input(format!("--footprint: {e}")))?;
    let car = Car {
        length,
        width,
        reference: match a.reference {
            ReferenceKind::Centre => Reference::Centre,
            ReferenceKind::RearAxle => Reference::RearAxle,
        },
        turning_radius: a.turning_radius,
        motion: match a.motion {
            MotionKind::Dubins => Motion::Dubins,
            MotionKind::ReedsShepp => Motion::ReedsShepp,
        },
    };
    let (start, goal) = (pose_of(a.start, "start")?, pose_of(a.goal, "goal")?);
    let grid = load_map(&a.map, PngImport { threshold: a.threshold })?;
    let checker = FootprintChecker::new(&grid, car, MOTION_RESOLUTION)
        .map_err(|e| bad_input(format!("--footprint/--turning-radius on {}: {e}", a.map.display())))?;
    for (flag, pose) in [("start", start), ("goal", goal)] {
        if !checker.pose_free_grown(pose) {
            let fits = checker.pose_free(pose);
            return Err(bad_input(format!(
                "--{flag} {pose}: the {}×{} footprint {} on {}",
                car.length,
                car.width,
                if fits {
                    format!(
                        "touches an obstacle within the {:.2}-cell motion margin, so no motion can leave it",
                        checker.margin()
                    )
                } else {
                    "overlaps an obstacle cell or leaves the map".to_string()
                },
                a.map.display()
            )));
        }
    }
    let positive = |v: f64| v > 0.0 && v.is_finite();
    if !(positive(a.time) && a.time <= 3600.0) {
        return Err(bad_input("--time must be positive seconds, at most 3600"));
    }
    if !(0.0..=1.0).contains(&a.goal_bias) || !(0.0..=1.0).contains(&a.mu) {
        return Err(bad_input("--goal-bias and --mu must be in [0, 1]"));
    }
    // With a checkpoint the query's clock starts before the prediction, so every time printed
    // counts it; loading the model (once per process in a service) is reported apart.
    let mut clock = Instant::now();
    let region = match (&a.region, &a.checkpoint) {
        (Some(file), _) => Some(load_region_png(file)?),
        (None, Some(location)) => {
            let source = super::super::open_checkpoint(location)?;
            let load = Instant::now();
            let predictor = lodestar_gan::RegionPredictor::load(&source.dir)?;
            let load_seconds = load.elapsed().as_secs_f64();
            clock = Instant::now();
            let predicted = predictor.predict_poses(&[(&grid, start, goal)], a.seed)?.remove(0);
            println!(
                "region: {} of 64×64 pixels predicted by {} ({} conditioning) in {:.1} ms (model load {:.0} ms, apart)",
                predicted.mask.count(),
                source.url.as_deref().unwrap_or(&location.to_string()),
                predictor.conditioning.name(),
                clock.elapsed().as_secs_f64() * 1e3,
                load_seconds * 1e3
            );
            Some(predicted.mask)
        }
        (None, None) => None,
    };
    let cells = region.as_ref().map(|r| r.free_cells(&grid)).unwrap_or_default();
    let area = region.as_ref().map(|_| {
        let (s, g) = (start.point(), goal.point());
        SearchArea::grown(&cells, grid.width(), grid.height(), REGION_GROW, s, g)
    });
    let cells = RegionCells::new(cells, grid.width(), start.point(), goal.point());
    let sampler = if region.is_some() { CarSampler::Region { region: &cells, mu: a.mu } } else { CarSampler::Uniform };
    let defaults = CarRrtOptions::default();
    let query = CarQuery {
        start,
        goal,
        planner,
        budget: a.time,
        hybrid: HybridAStarOptions::default(),
        rrt: CarRrtOptions {
            range: a.range.unwrap_or(defaults.range),
            goal_bias: a.goal_bias,
            max_iterations: a.max_iterations.unwrap_or(defaults.max_iterations),
            stop_at_cost: a.target_cost,
            ..defaults
        },
        sampler,
        // A predicted region confines Hybrid A* first (the whole map if it misses the way).
        area: area.as_ref().filter(|_| a.checkpoint.is_some()),
    };
    let result = plan_car(&grid, &checker, &query, &mut stream(a.seed, &[]), clock);
    report(planner, &car, &result);
    if let Some(path) = &a.png {
        draw(&grid, region.as_ref(), &car, &result, start, goal, path)?;
    }
    if let Some(path) = &a.json {
        let poses = result.path.as_ref().map(|p| p.poses(MOTION_RESOLUTION));
        let doc = serde_json::json!({
            "map": a.map, "start": start, "goal": goal, "robot": car,
            "planner": planner.name(), "seed": a.seed, "budget_seconds": a.time,
            "cost": result.cost, "seconds": result.seconds, "iterations": result.iterations, "nodes": result.nodes,
            "reverses": result.path.as_ref().map(|p| p.reverses()), "history": result.history,
            "poses_every_cells": MOTION_RESOLUTION, "poses": poses,
        });
        lodestar_world::atomic_write(path, serde_json::to_string_pretty(&doc)?.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn report(planner: CarPlanner, car: &Car, r: &CarPlanResult) {
    let name = planner.name();
    let robot = format!("car {}×{}, radius {}, {}", car.length, car.width, car.turning_radius, car.motion.name());
    match (&r.path, r.cost) {
        (Some(path), Some(cost)) => {
            println!(
                "{name}: path found, cost {cost:.3} ({robot}; {} pieces, reverses: {})",
                path.segments.len(),
                path.reverses()
            );
            if let (Some(first), Some(last)) = (r.history.first(), r.history.last()) {
                println!("  first path: cost {:.3} after {:.3} ms", first.cost, first.seconds * 1e3);
                println!("  last improvement: cost {:.3} after {:.3} ms", last.cost, last.seconds * 1e3);
            }
        }
        _ => println!(
            "{name}: no path within {:.2} s ({robot}; not an error: raise --time, or the car may not fit)",
            r.seconds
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

/// The footprint's outline at `pose`, and a heading tick from the reference point.
fn footprint(canvas: &mut Canvas, car: &Car, pose: Pose, rgb: [u8; 3], width: u32) {
    let c = car.corners(pose, 0.0);
    for i in 0..4 {
        canvas.line(c[i], c[(i + 1) % 4], rgb, width);
    }
    let tip =
        lodestar_world::Point::new(pose.x + car.length * pose.theta.cos(), pose.y + car.length * pose.theta.sin());
    canvas.line(pose.point(), tip, rgb, width);
}

fn draw(
    grid: &Grid,
    region: Option<&RegionMask>,
    car: &Car,
    r: &CarPlanResult,
    s: Pose,
    g: Pose,
    out: &Path,
) -> anyhow::Result<()> {
    let mut canvas = Canvas::of_map(grid, 804);
    if let Some(region) = region {
        canvas.region(region, GREEN);
    }
    if let Some(path) = &r.path {
        // The footprint every car length, then the reference point's curve on top.
        for pose in path.poses(car.length) {
            footprint(&mut canvas, car, pose, GREY, 1);
        }
        let curve: Vec<_> = path.poses(0.25).into_iter().map(Pose::point).collect();
        canvas.polyline(&curve, ORANGE, 3);
    }
    footprint(&mut canvas, car, s, RED, 3);
    footprint(&mut canvas, car, g, BLUE, 3);
    canvas.save(out)?;
    Ok(())
}

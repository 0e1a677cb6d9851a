//! Planning for a car-like robot in SE(2): the robot model, exact Dubins and Reeds–Shepp
//! steering, footprint collision checking along curves, Hybrid A* and RRT* / Informed RRT*
//! (uniform or drawing (x, y) from a region), path shortcutting, and ground truth (the swept
//! union of many RRT runs and the near-optimal band over (x, y, θ)).

pub mod footprint;
pub mod ground_truth;
pub mod hybrid;
pub mod query;
pub mod robot;
pub mod rrt;
pub mod steer;

pub use footprint::{FootprintChecker, MOTION_RESOLUTION, Primitive};
pub use ground_truth::{
    CarBand, CarBandOptions, CarGroundTruth, CarGroundTruthOptions, car_ground_truth, car_ground_truth_tasks,
    car_near_optimal_band, car_near_optimal_bands, car_upper_bound,
};
pub use hybrid::{
    ANYTIME_WEIGHTS, AnytimeHybrid, GoalDistance, HybridAStarOptions, REGION_GROW, SearchArea, anytime_hybrid_a_star,
    hybrid_a_star, hybrid_a_star_with, hybrid_a_star_within,
};
pub use query::{CarPlanner, CarQuery, plan_car};
pub use robot::{Car, Reference, RobotError};
pub use rrt::{CarRrtOptions, CarRrtRun, CarSampler, car_rrt_star, car_rrt_star_timed};
pub use steer::{LocalPose, Motion, SteerPath, Turn, dubins, longer_than, reeds_shepp};

use crate::rrt::Improvement;
use lodestar_world::Pose;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A car's path: steering pieces end to end.
#[derive(Debug, Clone, PartialEq)]
pub struct CarPath {
    pub segments: Vec<SteerPath>,
}

impl CarPath {
    pub fn length(&self) -> f64 {
        self.segments.iter().map(|s| s.length()).sum()
    }

    /// Poses every `step` or closer, both ends included.
    pub fn poses(&self, step: f64) -> Vec<Pose> {
        let mut out: Vec<Pose> = Vec::new();
        for seg in &self.segments {
            let poses = seg.poses(step);
            let skip = usize::from(!out.is_empty());
            out.extend(poses.into_iter().skip(skip));
        }
        out
    }

    /// The poses where segments meet, both ends included.
    pub fn waypoints(&self) -> Vec<Pose> {
        let mut out: Vec<Pose> = self.segments.iter().map(|s| s.start()).collect();
        if let Some(last) = self.segments.last() {
            out.push(last.end());
        }
        out
    }

    /// Whether the car drives in reverse anywhere.
    pub fn reverses(&self) -> bool {
        self.segments.iter().any(|s| s.reverses())
    }
}

/// What one car planner run did (the SE(2) counterpart of [`crate::PlanResult`]).
#[derive(Debug, Clone)]
pub struct CarPlanResult {
    pub path: Option<CarPath>,
    pub cost: Option<f64>,
    /// Samples drawn (RRT*) or nodes expanded (Hybrid A*).
    pub iterations: u32,
    /// Tree nodes (RRT*) or search nodes generated (Hybrid A*).
    pub nodes: u32,
    pub seconds: f64,
    /// First solution and every improvement after it.
    pub history: Vec<Improvement>,
}

impl CarPlanResult {
    pub fn solved(&self) -> bool {
        self.path.is_some()
    }

    /// The first improvement reaching `cost` or below.
    pub fn first_at_or_below(&self, cost: f64) -> Option<&Improvement> {
        self.history.iter().find(|i| i.cost <= cost)
    }
}

/// How long a shortcutting pass may try.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShortcutOptions {
    /// Random pairs of waypoints tried.
    pub attempts: u32,
}

impl Default for ShortcutOptions {
    fn default() -> Self {
        Self { attempts: 200 }
    }
}

/// Shortens a path by replacing the stretch between two of its waypoints with the shortest
/// steering path between them where that is free and shorter (OMPL's `reduceVertices`, first
/// from the start towards the goal, then at random pairs). Deterministic for a given `rng`.
pub fn shortcut(checker: &FootprintChecker, path: &CarPath, opts: &ShortcutOptions, rng: &mut impl Rng) -> CarPath {
    let car = checker.car();
    let mut points = path.waypoints();
    let mut segs = path.segments.clone();
    if segs.len() < 2 {
        return path.clone();
    }
    let try_replace = |points: &mut Vec<Pose>, segs: &mut Vec<SteerPath>, i: usize, j: usize| -> bool {
        let old: f64 = segs[i..j].iter().map(|s| s.length()).sum();
        let direct = car.motion.path(points[i], points[j], car.turning_radius);
        if direct.length() < old - 1e-9 && checker.path_free(&direct) {
            segs.splice(i..j, [direct]);
            points.drain(i + 1..j);
            true
        } else {
            false
        }
    };
    // Greedy: from each waypoint, the farthest one reachable in a halving search.
    let mut i = 0;
    while i + 1 < segs.len() {
        let mut span = segs.len() - i;
        while span >= 2 {
            if try_replace(&mut points, &mut segs, i, i + span) {
                break;
            }
            span /= 2;
        }
        i += 1;
    }
    for _ in 0..opts.attempts {
        if segs.len() < 2 {
            break;
        }
        let a = rng.random_range(0..segs.len() - 1);
        let b = rng.random_range(a + 2..=segs.len());
        try_replace(&mut points, &mut segs, a, b);
    }
    CarPath { segments: segs }
}

/// Start and goal poses on a map for a car: both free with the grown footprint (so motions can
/// leave and reach them), at least `min_distance` apart, and joined through the free space.
pub fn sample_car_tasks(
    grid: &lodestar_world::Grid,
    checker: &FootprintChecker,
    count: usize,
    min_distance: f64,
    rng: &mut impl Rng,
) -> Vec<(Pose, Pose)> {
    let components = grid.components();
    let (w, h) = (grid.width() as f64, grid.height() as f64);
    let draw = |rng: &mut _| {
        for _ in 0..10_000 {
            let p = Pose::new(
                Rng::random::<f64>(rng) * w,
                Rng::random::<f64>(rng) * h,
                Rng::random_range(rng, -std::f64::consts::PI..std::f64::consts::PI),
            );
            if checker.pose_free_grown(p) {
                return Some(p);
            }
        }
        None
    };
    let mut tasks = Vec::new();
    for _ in 0..count * 200 {
        if tasks.len() == count {
            break;
        }
        let (Some(s), Some(g)) = (draw(rng), draw(rng)) else { break };
        if s.point().distance(g.point()) >= min_distance && components.connected(s.point(), g.point()) {
            tasks.push((s, g));
        }
    }
    tasks
}

//! Ground truth for a car's task, in two kinds:
//!
//! - **the paper's**: the union of the cells the footprint sweeps along many independent RRT runs
//!   in SE(2) ([`car_ground_truth`]);
//! - **near-optimal**: the cells the reference point of some path within (1 + δ)× the best-known
//!   cost passes through ([`car_near_optimal_band`]), from a forward and a backward cost field
//!   over (x, y, θ) on Hybrid A*'s lattice.
//!
//! Both are pure functions of their inputs and a seed, whatever the thread count.

use super::footprint::{FootprintChecker, Primitive};
use super::hybrid::{HybridAStarOptions, hybrid_a_star};
use super::rrt::{CarRrtOptions, CarRrtRun, car_rrt_star};
use super::{CarPath, ShortcutOptions, shortcut};
use lodestar_world::rng::stream;
use lodestar_world::{Grid, Point, Pose, RegionMask};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// How the paper's kind of region is made for a car.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CarGroundTruthOptions {
    /// Independent RRT runs per task (the paper: 50).
    pub runs: u32,
    /// Longest steering length a new node extends by, in cells.
    pub range: f64,
    /// Probability of sampling the goal pose.
    pub goal_bias: f64,
    /// Samples a run draws before it counts as failed.
    pub max_iterations: u32,
}

impl Default for CarGroundTruthOptions {
    fn default() -> Self {
        Self { runs: 50, range: 16.0, goal_bias: 0.05, max_iterations: 20_000 }
    }
}

/// Spacing of the poses at which a path's footprint is rasterised, and of a stored path's
/// points, in cells (half of [`super::MOTION_RESOLUTION`]'s cell, so no swept cell is skipped by
/// a 4×2 footprint turning at radius 8).
const SWEEP_STEP: f64 = 0.5;

/// The successful paths of a task's car RRT runs.
#[derive(Debug, Clone, PartialEq)]
pub struct CarGroundTruth {
    pub paths: Vec<CarPath>,
    pub runs: u32,
    pub failures: u32,
}

impl CarGroundTruth {
    /// The map cells the footprint covers along any path, row-major.
    pub fn swept_cells(&self, checker: &FootprintChecker) -> Vec<bool> {
        let w = checker.width() as usize;
        let mut cells = vec![false; w * checker.height() as usize];
        for path in &self.paths {
            for pose in path.poses(SWEEP_STEP) {
                checker.for_each_cell(pose, |x, y| cells[y as usize * w + x as usize] = true);
            }
        }
        cells
    }

    /// The paper's region at `size × size`: a pixel is in when the footprint swept any of its cells.
    pub fn region(&self, checker: &FootprintChecker, size: u32) -> RegionMask {
        RegionMask::from_map_cells(checker.width(), checker.height(), &self.swept_cells(checker), size)
    }

    /// Each path as the reference point's polyline, a point every [`SWEEP_STEP`] or closer.
    pub fn polylines(&self) -> Vec<Vec<Point>> {
        self.paths.iter().map(|p| p.poses(SWEEP_STEP).into_iter().map(Pose::point).collect()).collect()
    }

    /// The length of the shortest path after shortcutting: an upper bound of the optimum
    /// (`None` when every run failed). Deterministic in `seed`.
    pub fn upper_bound(&self, checker: &FootprintChecker, seed: u64, stream_path: &[u64]) -> Option<f64> {
        let shortest = self.paths.iter().min_by(|a, b| a.length().total_cmp(&b.length()))?;
        let short = shortcut(checker, shortest, &ShortcutOptions::default(), &mut stream(seed, stream_path));
        Some(short.length().min(shortest.length()))
    }
}

/// Expansions after which the Hybrid A* of [`car_upper_bound`] gives up (a 201² map has 2.9
/// million states; a task it cannot solve in this many keeps the RRT bound).
const UPPER_BOUND_EXPANSIONS: u32 = 200_000;

/// The best-known cost of a task, for cutting and pruning its band: the smaller of the shortcut
/// RRT path's ([`CarGroundTruth::upper_bound`]) and Hybrid A*'s at weight 1.5, shortcut
/// (deterministic, a few milliseconds). `None` when neither finds a path.
pub fn car_upper_bound(
    grid: &Grid,
    checker: &FootprintChecker,
    start: Pose,
    goal: Pose,
    truth: &CarGroundTruth,
    seed: u64,
    stream_path: &[u64],
) -> Option<f64> {
    let opts =
        HybridAStarOptions { heuristic_weight: 1.5, max_expansions: UPPER_BOUND_EXPANSIONS, ..Default::default() };
    let hybrid = hybrid_a_star(grid, checker, start, goal, &opts).cost;
    let rrt = truth.upper_bound(checker, seed, stream_path);
    [hybrid, rrt].into_iter().flatten().reduce(f64::min)
}

/// Runs `opts.runs` plain RRTs in SE(2) for one task, each to its first path; run `r` draws from
/// `stream(seed, [stream_path…, r])`.
pub fn car_ground_truth(
    checker: &FootprintChecker,
    start: Pose,
    goal: Pose,
    opts: &CarGroundTruthOptions,
    seed: u64,
    stream_path: &[u64],
) -> CarGroundTruth {
    // RRT* without rewiring or informed sampling, stopping at its first path, is RRT.
    let rrt = CarRrtOptions {
        range: opts.range,
        goal_bias: opts.goal_bias,
        max_iterations: opts.max_iterations,
        time_limit: None,
        stop_at_cost: Some(f64::INFINITY),
        informed: false,
        rewire_factor: 0.0,
        ..CarRrtOptions::default()
    };
    let mut path = stream_path.to_vec();
    path.push(0);
    let mut paths = Vec::with_capacity(opts.runs as usize);
    for r in 0..opts.runs {
        *path.last_mut().expect("pushed") = r as u64;
        let run = car_rrt_star(checker, &CarRrtRun::new(start, goal, rrt), &mut stream(seed, &path));
        paths.extend(run.path);
    }
    let failures = opts.runs - paths.len() as u32;
    CarGroundTruth { paths, runs: opts.runs, failures }
}

/// [`car_ground_truth`] for many tasks of one map on the rayon pool; task `i` uses
/// `stream_path + [i]`. The output is in task order, whatever the thread count.
pub fn car_ground_truth_tasks(
    checker: &FootprintChecker,
    tasks: &[(Pose, Pose)],
    opts: &CarGroundTruthOptions,
    seed: u64,
    stream_path: &[u64],
) -> Vec<CarGroundTruth> {
    crate::ground_truth::per_task(tasks, stream_path, |&(s, g), path| car_ground_truth(checker, s, g, opts, seed, path))
}

/// The lattice the near-optimal band is computed on: Hybrid A*'s primitives (arcs at the turning
/// radius and straight, forward and for Reeds–Shepp reverse, of one length) over cells × heading
/// bins, each state keeping the continuous pose of its cheapest arrival.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CarBandOptions {
    /// Heading bins.
    pub headings: u32,
    /// Length of each primitive, in cells (> √2, so it leaves its cell).
    pub step: f64,
}

impl Default for CarBandOptions {
    /// 10° bins and Hybrid A*'s step: measured against the best-known costs in the README.
    fn default() -> Self {
        Self { headings: 36, step: 1.5 }
    }
}

/// A car task's near-optimal band at map resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct CarBand {
    /// Row-major: whether the reference point of some lattice path of cost ≤ (1 + δ)·`cost`
    /// passes through the cell.
    pub cells: Vec<bool>,
    /// The cost the band is cut against: the smaller of the lattice's shortest start–goal cost
    /// and the known path's (∞ when neither exists).
    pub cost: f64,
    /// The lattice's own shortest start–goal cost (∞ if its fields never meet).
    pub lattice_cost: f64,
}

impl CarBand {
    pub fn region(&self, checker: &FootprintChecker, size: u32) -> RegionMask {
        RegionMask::from_map_cells(checker.width(), checker.height(), &self.cells, size)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Open {
    g: f64,
    node: u32,
}
impl Eq for Open {}
impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        other.g.total_cmp(&self.g).then(other.node.cmp(&self.node))
    }
}
impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

const UNSEEN: u32 = u32::MAX;

/// A lower bound of what the rest of a band path from a point to `target` costs: the larger of
/// the straight line and the point robot's geodesic distance (the reference point of a free
/// footprint moves through free space, so its path is a point's path), the latter from fast
/// marching less its error and the half-diagonal from the point to its cell's centre; both less a
/// cell's diagonal, since the fields join two poses that share a cell rather than one pose.
struct LowerBound {
    target: Point,
    field: Vec<f64>,
    width: usize,
}

impl LowerBound {
    fn new(grid: &Grid, target: Point) -> Self {
        Self { target, field: crate::near_optimal::distance_field(grid, target), width: grid.width() as usize }
    }

    #[inline]
    fn at(&self, p: Point) -> f64 {
        let euclid = p.distance(self.target);
        let d = self.field[p.y as usize * self.width + p.x as usize];
        if d.is_finite() {
            let geodesic = d / (1.0 + crate::near_optimal::MARCHING_SLACK) - std::f64::consts::FRAC_1_SQRT_2;
            euclid.max(geodesic) - std::f64::consts::SQRT_2
        } else {
            // Not joined to the target for a point, so not for the car either.
            f64::INFINITY
        }
    }
}

/// One cost field: Dijkstra over the lattice from `source`, driving each primitive `sign`
/// (forward from the start; for the backward field from the goal, the primitives driven the other
/// way, so a backward path read in reverse is a forward one). States whose cost plus a lower
/// bound of the rest of the way to the other end exceeds `limit` are not expanded: no path
/// through them can be within it.
struct Field {
    /// State (cell × bin) → node + 1, or [`UNSEEN`].
    slot: Vec<u32>,
    g: Vec<f64>,
    key: Vec<u32>,
}

fn cost_field(
    checker: &FootprintChecker,
    source: Pose,
    other: &LowerBound,
    sign: f64,
    limit: f64,
    opts: &CarBandOptions,
) -> Field {
    let (w, h) = (checker.width() as usize, checker.height() as usize);
    let bins = opts.headings.max(1) as usize;
    let bin_width = std::f64::consts::TAU / bins as f64;
    let key_of = |p: Pose| -> usize {
        let (x, y) = ((p.x as usize).min(w - 1), (p.y as usize).min(h - 1));
        let b = ((p.theta + std::f64::consts::PI) / bin_width) as usize % bins;
        (y * w + x) * bins + b
    };
    let mut field = Field { slot: vec![UNSEEN; w * h * bins], g: Vec::new(), key: Vec::new() };
    let mut poses: Vec<Pose> = Vec::new();
    let mut closed: Vec<bool> = Vec::new();
    let mut open = BinaryHeap::new();
    if !checker.pose_free_grown(source) {
        return field;
    }
    let k0 = key_of(source);
    field.slot[k0] = 0;
    field.g.push(0.0);
    field.key.push(k0 as u32);
    poses.push(source);
    closed.push(false);
    open.push(Open { g: 0.0, node: 0 });
    // Each motion's poses relative to its start, once: an expansion places them.
    let primitives = Primitive::lattice(checker, sign * opts.step);
    while let Some(Open { g, node }) = open.pop() {
        let n = node as usize;
        if closed[n] || g > field.g[n] {
            continue;
        }
        closed[n] = true;
        let pose = poses[n];
        let turned = pose.theta.sin_cos();
        for primitive in &primitives {
            let end = primitive.end_from(pose, turned);
            let ng = g + opts.step;
            if ng > limit || (limit.is_finite() && ng + other.at(end.point()) > limit) {
                continue;
            }
            let k = key_of(end);
            let existing = field.slot[k];
            if existing != UNSEEN && (closed[existing as usize] || field.g[existing as usize] <= ng) {
                continue;
            }
            if !checker.primitive_free(pose, turned, primitive) {
                continue;
            }
            let id = if existing == UNSEEN {
                let id = field.g.len() as u32;
                field.slot[k] = id;
                field.g.push(ng);
                field.key.push(k as u32);
                poses.push(end);
                closed.push(false);
                id
            } else {
                // A cheaper way into a state not yet expanded replaces its pose, as in
                // Hybrid A*.
                field.g[existing as usize] = ng;
                poses[existing as usize] = end;
                existing
            };
            open.push(Open { g: ng, node: id });
        }
    }
    field
}

/// The cells a car's reference point crosses on some lattice path from `start` to `goal` of cost
/// at most (1 + δ)·c, with c the smaller of the lattice's shortest cost and `upper` (the cost of
/// a known free path, e.g. [`CarGroundTruth::upper_bound`]).
///
/// A state's total is its forward cost from the start plus its backward cost to the goal; the
/// fields join in a state without an exact link between the two poses that reached it (they
/// share a cell and a heading bin), so a total can undercut a drivable path by the short
/// manoeuvre that link would take, and the lattice's fixed primitives overshoot the continuous
/// optimum. `upper` prunes both fields to the states that can lie within (1 + δ)·`upper`.
pub fn car_near_optimal_band(
    grid: &Grid,
    checker: &FootprintChecker,
    start: Pose,
    goal: Pose,
    delta: f64,
    upper: Option<f64>,
    opts: &CarBandOptions,
) -> CarBand {
    let cells_len = checker.width() as usize * checker.height() as usize;
    let limit = upper.map_or(f64::INFINITY, |u| (1.0 + delta) * u + 1e-9);
    let (forward, backward) = rayon::join(
        || cost_field(checker, start, &LowerBound::new(grid, goal.point()), 1.0, limit, opts),
        || cost_field(checker, goal, &LowerBound::new(grid, start.point()), -1.0, limit, opts),
    );
    let total = |node: usize| -> f64 {
        let b = backward.slot[forward.key[node] as usize];
        if b == UNSEEN { f64::INFINITY } else { forward.g[node] + backward.g[b as usize] }
    };
    let lattice_cost = (0..forward.g.len()).map(total).fold(f64::INFINITY, f64::min);
    let cost = lattice_cost.min(upper.unwrap_or(f64::INFINITY));
    let mut cells = vec![false; cells_len];
    if cost.is_finite() {
        let cut = (1.0 + delta) * cost + 1e-9;
        let bins = opts.headings.max(1) as usize;
        for node in 0..forward.g.len() {
            if total(node) <= cut {
                cells[forward.key[node] as usize / bins] = true;
            }
        }
        for p in [start.point(), goal.point()] {
            let (x, y) = p.cell();
            cells[y as usize * checker.width() as usize + x as usize] = true;
        }
    }
    CarBand { cells, cost, lattice_cost }
}

/// [`car_near_optimal_band`] for many tasks of one map on the rayon pool, in task order.
pub fn car_near_optimal_bands(
    grid: &Grid,
    checker: &FootprintChecker,
    tasks: &[(Pose, Pose)],
    upper: &[Option<f64>],
    delta: f64,
    opts: &CarBandOptions,
) -> Vec<CarBand> {
    tasks
        .par_iter()
        .enumerate()
        .map(|(i, &(s, g))| car_near_optimal_band(grid, checker, s, g, delta, upper.get(i).copied().flatten(), opts))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::car::{Car, MOTION_RESOLUTION, Motion, sample_car_tasks};
    use lodestar_world::{Grid, MapFamily};

    fn map(seed: u64) -> (Grid, FootprintChecker, Vec<(Pose, Pose)>) {
        let grid = MapFamily::Disks.generate(96, 96, &mut stream(seed, &[0]));
        let checker = FootprintChecker::new(&grid, Car::default(), MOTION_RESOLUTION).expect("car fits");
        let tasks = sample_car_tasks(&grid, &checker, 3, 30.0, &mut stream(seed, &[1]));
        (grid, checker, tasks)
    }

    #[test]
    fn the_swept_region_covers_every_footprint_and_only_free_cells() {
        let (grid, checker, tasks) = map(3);
        let opts = CarGroundTruthOptions { runs: 6, ..CarGroundTruthOptions::default() };
        let truths = car_ground_truth_tasks(&checker, &tasks, &opts, 7, &[0]);
        let again = car_ground_truth_tasks(&checker, &tasks, &opts, 7, &[0]);
        assert_eq!(truths, again, "ground truth is a pure function of its seed");
        let solved: Vec<_> = truths.iter().filter(|t| !t.paths.is_empty()).collect();
        assert!(!solved.is_empty(), "some run solves a disks task: {:?}", truths.iter().map(|t| t.failures));
        for (truth, &(s, g)) in truths.iter().zip(&tasks) {
            let swept = truth.swept_cells(&checker);
            for (i, &c) in swept.iter().enumerate() {
                if c {
                    assert!(!grid.cells()[i], "the footprint never sweeps an obstacle cell");
                }
            }
            if let Some(path) = truth.paths.first() {
                assert!((path.waypoints()[0].theta - s.theta).abs() < 1e-9);
                assert!(path.waypoints().last().unwrap().point().distance(g.point()) < 1e-6);
                let w = grid.width() as usize;
                checker.for_each_cell(g, |x, y| assert!(swept[y as usize * w + x as usize]));
                let upper = truth.upper_bound(&checker, 1, &[2]).unwrap();
                assert!(upper <= path.length() + 1e-9 && upper >= s.point().distance(g.point()) - 1e-9);
                assert_eq!(truth.polylines().len(), truth.paths.len());
            }
            assert_eq!(truth.runs, 6);
        }
    }

    #[test]
    fn the_band_holds_the_best_path_and_shrinks_with_delta() {
        let (grid, checker, tasks) = map(5);
        let (s, g) = tasks[0];
        let wide = car_near_optimal_band(&grid, &checker, s, g, 0.3, None, &CarBandOptions::default());
        let tight = car_near_optimal_band(&grid, &checker, s, g, 0.02, None, &CarBandOptions::default());
        assert!(wide.lattice_cost.is_finite(), "the fields meet on a disks task");
        assert!(wide.lattice_cost >= s.point().distance(g.point()) - 1e-9);
        let count = |b: &CarBand| b.cells.iter().filter(|&&c| c).count();
        assert!(count(&tight) <= count(&wide));
        assert!(tight.cells.iter().zip(&wide.cells).all(|(t, w)| !t || *w), "a tighter band is inside a wider one");
        // The start's and goal's cells are always in.
        let w = checker.width() as usize;
        for p in [s.point(), g.point()] {
            let (x, y) = p.cell();
            assert!(tight.cells[y as usize * w + x as usize]);
        }
        // A known path's cost prunes the work but not the band when the lattice is cheaper.
        let pruned =
            car_near_optimal_band(&grid, &checker, s, g, 0.3, Some(wide.lattice_cost), &CarBandOptions::default());
        assert_eq!(pruned.cells, wide.cells);
        assert_eq!(pruned.lattice_cost, wide.lattice_cost);
    }

    #[test]
    fn a_dubins_band_uses_forward_motions_only() {
        let (grid, _, tasks) = map(5);
        let car = Car { motion: Motion::Dubins, ..Car::default() };
        let checker = FootprintChecker::new(&grid, car, MOTION_RESOLUTION).unwrap();
        let (s, g) = tasks[0];
        let dubins = car_near_optimal_band(&grid, &checker, s, g, 0.1, None, &CarBandOptions::default());
        let rs_checker = FootprintChecker::new(&grid, Car::default(), MOTION_RESOLUTION).unwrap();
        let rs = car_near_optimal_band(&grid, &rs_checker, s, g, 0.1, None, &CarBandOptions::default());
        assert!(dubins.lattice_cost >= rs.lattice_cost - 1e-9, "reversing can only help");
    }
}

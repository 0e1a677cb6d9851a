//! RRT* and Informed RRT* in SE(2) with Dubins or Reeds–Shepp steering, uniform or drawing
//! (x, y) from a region (the heading uniform), optionally seeded with a path (e.g. Hybrid A*'s)
//! so informed sampling starts at once.
//!
//! Steering lengths are at least the Euclidean distance, so a Euclidean ball holds every node
//! within a steering radius (the neighbourhood is exact), and the (x, y) ellipse
//! `|p − s| + |p − g| ≤ c` holds every pose of a path of cost ≤ c (informed sampling is
//! admissible).

use super::footprint::FootprintChecker;
use super::steer::{SteerPath, longer_than};
use super::{CarPath, CarPlanResult};
use crate::nn::BucketIndex;
use crate::rrt::Improvement;
use crate::sampling::{Ellipse, RegionCells, draw_informed, draw_region_informed};
use lodestar_world::{Point, Pose};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// RRT*'s settings in SE(2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CarRrtOptions {
    /// Longest steering length a new node extends by, in cells.
    pub range: f64,
    /// Probability of sampling the goal pose itself.
    pub goal_bias: f64,
    /// Samples drawn before giving up.
    pub max_iterations: u32,
    /// Stop after this many seconds (runs with a time limit are not reproducible to the byte).
    pub time_limit: Option<f64>,
    /// Stop as soon as the best cost is at or below this.
    pub stop_at_cost: Option<f64>,
    /// Informed RRT*: once a path of cost c exists, draw (x, y) from its ellipse.
    pub informed: bool,
    /// Scale of the rewiring radius `γ·(ln n / n)^(1/3)` over the asymptotically optimal γ.
    pub rewire_factor: f64,
    /// Candidates whose steering distance is computed for the nearest node.
    pub nearest_candidates: u32,
}

impl Default for CarRrtOptions {
    fn default() -> Self {
        Self {
            range: 16.0,
            goal_bias: 0.05,
            max_iterations: 1_000_000,
            time_limit: Some(1.0),
            stop_at_cost: None,
            informed: true,
            rewire_factor: 1.0,
            nearest_candidates: 16,
        }
    }
}

/// Where (x, y) samples come from; headings are always uniform.
#[derive(Debug, Clone, Copy)]
pub enum CarSampler<'a> {
    Uniform,
    /// With probability `mu` uniform (or from the ellipse), otherwise from a region cell.
    Region {
        region: &'a RegionCells,
        mu: f64,
    },
}

struct Tree {
    index: BucketIndex,
    poses: Vec<Pose>,
    parent: Vec<u32>,
    cost: Vec<f64>,
    children: Vec<Vec<u32>>,
}

const NO_PARENT: u32 = u32::MAX;

impl Tree {
    fn add(&mut self, pose: Pose, parent: u32, cost: f64) -> u32 {
        let id = self.index.insert(pose.point());
        self.poses.push(pose);
        self.parent.push(parent);
        self.cost.push(cost);
        self.children.push(Vec::new());
        if parent != NO_PARENT {
            self.children[parent as usize].push(id);
        }
        id
    }

    fn reparent(&mut self, id: u32, new_parent: u32, new_cost: f64) {
        crate::rrt::reparent(&mut self.parent, &mut self.children, &mut self.cost, id, new_parent, new_cost);
    }
}

/// What one [`car_rrt_star`] run plans and how: a struct, so that call sites name each setting
/// (as [`crate::RrtStarRun`] does for a point).
#[derive(Debug, Clone, Copy)]
pub struct CarRrtRun<'a> {
    pub start: Pose,
    pub goal: Pose,
    pub opts: CarRrtOptions,
    pub sampler: CarSampler<'a>,
    /// A free path from `start` to `goal` that joins the tree first (e.g. Hybrid A*'s).
    pub seed: Option<&'a CarPath>,
}

impl<'a> CarRrtRun<'a> {
    /// Uniform, unseeded RRT* from `start` to `goal` with `opts`.
    pub fn new(start: Pose, goal: Pose, opts: CarRrtOptions) -> Self {
        Self { start, goal, opts, sampler: CarSampler::Uniform, seed: None }
    }

    pub fn sampler(self, sampler: CarSampler<'a>) -> Self {
        Self { sampler, ..self }
    }

    pub fn seed(self, seed: Option<&'a CarPath>) -> Self {
        Self { seed, ..self }
    }
}

/// RRT* (with `informed`, Informed RRT*) for a car, to the iteration cap, the time limit or
/// `stop_at_cost`. The run's `seed` joins the tree first.
pub fn car_rrt_star(checker: &FootprintChecker, run: &CarRrtRun<'_>, rng: &mut impl Rng) -> CarPlanResult {
    car_rrt_star_timed(checker, run, rng, Instant::now())
}

/// [`car_rrt_star`] with its clock started by the caller (so a seed's search time counts).
pub fn car_rrt_star_timed(
    checker: &FootprintChecker,
    run: &CarRrtRun<'_>,
    rng: &mut impl Rng,
    clock: Instant,
) -> CarPlanResult {
    let CarRrtRun { start, goal, ref opts, ref sampler, seed } = *run;
    let car = *checker.car();
    let steer = |a: Pose, b: Pose| car.motion.path(a, b, car.turning_radius);
    let (w, h) = (checker.width() as f64, checker.height() as f64);
    let mut tree = Tree {
        index: BucketIndex::new(w, h, 8.0),
        poses: Vec::new(),
        parent: Vec::new(),
        cost: Vec::new(),
        children: Vec::new(),
    };
    tree.add(start, NO_PARENT, 0.0);
    // γ for SE(2) (d = 3, free volume = free area × 2π), as Karaman and Frazzoli give it.
    let volume = checker.free_cells() as f64 * std::f64::consts::TAU;
    let unit_ball = 4.0 / 3.0 * std::f64::consts::PI;
    let gamma = opts.rewire_factor * 2.0 * (4.0f64 / 3.0).cbrt() * (volume / unit_ball).cbrt();
    let sorted;
    let sampler = match *sampler {
        CarSampler::Region { region, mu } if region.focus() != (start.point(), goal.point()) => {
            sorted = RegionCells::new(region.cells().to_vec(), checker.width(), start.point(), goal.point());
            CarSampler::Region { region: &sorted, mu }
        }
        other => other,
    };
    let mut goal_links: Vec<(u32, f64)> = Vec::new();
    let mut best: Option<(f64, u32)> = None;
    let mut history: Vec<Improvement> = Vec::new();
    let mut ellipse: Option<(Ellipse, usize)> = None;
    let informed_by = |cost: f64| {
        let e = Ellipse::new(start.point(), goal.point(), cost);
        let prefix = match sampler {
            CarSampler::Region { region, .. } => region.prefix_within(cost),
            CarSampler::Uniform => 0,
        };
        (e, prefix)
    };
    let record = |best: &mut Option<(f64, u32)>,
                  goal_links: &[(u32, f64)],
                  tree: &Tree,
                  history: &mut Vec<Improvement>,
                  ellipse: &mut Option<(Ellipse, usize)>,
                  it: u32| {
        let Some(cand) =
            goal_links.iter().map(|&(g, c)| (tree.cost[g as usize] + c, g)).min_by(|a, b| a.0.total_cmp(&b.0))
        else {
            return;
        };
        if best.is_none_or(|(c, _)| cand.0 < c - 1e-9) {
            history.push(Improvement {
                iteration: it,
                nodes: tree.poses.len() as u32,
                seconds: clock.elapsed().as_secs_f64(),
                cost: cand.0,
            });
            if opts.informed {
                *ellipse = Some(informed_by(cand.0));
            }
        }
        *best = Some(cand);
    };
    // The seed joins as a chain, each edge the steering path between its waypoints.
    if let Some(path) = seed {
        let points = path.waypoints();
        let mut prev = 0u32;
        for (i, &p) in points.iter().enumerate().skip(1) {
            let edge = steer(points[i - 1], p);
            if !checker.path_free(&edge) {
                break;
            }
            if i + 1 == points.len() {
                goal_links.push((prev, edge.length()));
            } else {
                prev = tree.add(p, prev, tree.cost[prev as usize] + edge.length());
            }
        }
        record(&mut best, &goal_links, &tree, &mut history, &mut ellipse, 0);
    }
    let direct = steer(start, goal);
    if direct.length() <= opts.range && checker.path_free(&direct) {
        goal_links.push((0, direct.length()));
        record(&mut best, &goal_links, &tree, &mut history, &mut ellipse, 0);
    }
    let mut near = Vec::new();
    let mut iterations = 0;
    for it in 1..=opts.max_iterations {
        if let (Some((c, _)), Some(stop)) = (best, opts.stop_at_cost)
            && c <= stop
        {
            break;
        }
        if it.is_multiple_of(16) && opts.time_limit.is_some_and(|t| clock.elapsed().as_secs_f64() >= t) {
            break;
        }
        iterations = it;
        let goal_sample = rng.random::<f64>() < opts.goal_bias;
        let sample = if goal_sample {
            goal
        } else {
            let p = match (sampler, &ellipse) {
                (CarSampler::Region { region, mu }, Some((e, prefix))) if rng.random::<f64>() >= mu => {
                    draw_region_informed(region, *prefix, e, w, h, rng)
                }
                (_, Some((e, _))) => draw_informed(e, w, h, rng),
                (CarSampler::Region { region, mu }, None) if !region.is_empty() && rng.random::<f64>() >= mu => {
                    region.draw(rng)
                }
                (_, None) => Point::new(rng.random::<f64>() * w, rng.random::<f64>() * h),
            };
            Pose::new(p.x, p.y, rng.random_range(-std::f64::consts::PI..std::f64::consts::PI))
        };
        // Nearest by steering length among the Euclidean-nearest candidates.
        let euclid = tree.index.nearest(sample.point()).expect("the tree has its root");
        let mut nearest = (steer(tree.poses[euclid as usize], sample), euclid);
        tree.index.within_unordered(sample.point(), nearest.0.length().min(opts.range), &mut near);
        for &id in near.iter().take(opts.nearest_candidates as usize) {
            // A candidate whose length cannot undercut the best (with a margin for rounding)
            // cannot win: skip its steering words, the search's main cost.
            let best = nearest.0.length() * (1.0 + 1e-9) + 1e-9;
            if id != euclid && !longer_than(tree.poses[id as usize], sample, car.turning_radius, best) {
                let p = steer(tree.poses[id as usize], sample);
                if p.length() < nearest.0.length() {
                    nearest = (p, id);
                }
            }
        }
        let (to_sample, from) = nearest;
        let reach = to_sample.length().min(opts.range);
        if reach < 1e-6 || !checker.path_prefix_free(&to_sample, reach) {
            continue;
        }
        if goal_sample && reach >= to_sample.length() {
            // The goal itself is reached: a link, not a node (the same pose added again and again
            // would pile up in the nearest-neighbour index).
            if !goal_links.iter().any(|&(g, _)| g == from) {
                goal_links.push((from, reach));
                record(&mut best, &goal_links, &tree, &mut history, &mut ellipse, it);
            }
            continue;
        }
        // path_prefix_free checked this end pose too.
        let new = to_sample.pose_at(reach);
        // A pose already in the tree adds nothing (and the same point again and again would
        // overflow the kd-tree's leaves): repeated goal samples extend the same node the same way.
        let twin = tree.index.nearest(new.point()).expect("the tree has its root");
        let old = tree.poses[twin as usize];
        if old.point().distance_squared(new.point()) < 1e-18 {
            continue;
        }
        let n = tree.poses.len() as f64 + 1.0;
        let radius = (gamma * (n.ln() / n).cbrt()).min(opts.range);
        tree.index.within_unordered(new.point(), radius, &mut near);
        // Choose the parent: the cheapest free neighbour (the nearest is known to be free).
        let mut parent = from;
        let mut parent_cost = tree.cost[from as usize] + reach;
        let mut costs: Vec<(u32, SteerPath)> = Vec::with_capacity(near.len());
        for &nb in &near {
            if nb == from {
                continue;
            }
            let edge = steer(tree.poses[nb as usize], new);
            let c = tree.cost[nb as usize] + edge.length();
            if c < parent_cost && checker.path_free(&edge) {
                parent = nb;
                parent_cost = c;
            }
            costs.push((nb, edge));
        }
        let id = tree.add(new, parent, parent_cost);
        let mut rewired = false;
        for (nb, edge_in) in costs {
            if nb == parent {
                continue;
            }
            // Reeds–Shepp lengths are symmetric; Dubins' are not, so the way out is its own path.
            let edge = match car.motion {
                super::Motion::ReedsShepp => None,
                super::Motion::Dubins => Some(steer(new, tree.poses[nb as usize])),
            };
            let len = edge.as_ref().map_or(edge_in.length(), SteerPath::length);
            let c = parent_cost + len;
            if c < tree.cost[nb as usize] - 1e-12 {
                let edge = edge.unwrap_or_else(|| steer(new, tree.poses[nb as usize]));
                if checker.path_free(&edge) {
                    tree.reparent(nb, id, c);
                    rewired = true;
                }
            }
        }
        let mut linked = false;
        if new.point().distance(goal.point()) <= opts.range {
            let to_goal = steer(new, goal);
            if to_goal.length() <= 2.0 * opts.range && checker.path_free(&to_goal) {
                goal_links.push((id, to_goal.length()));
                linked = true;
            }
        }
        if linked || (rewired && !goal_links.is_empty()) {
            record(&mut best, &goal_links, &tree, &mut history, &mut ellipse, it);
        }
    }
    let path = best.map(|(_, g)| {
        let mut chain = vec![goal];
        let mut id = g;
        while id != NO_PARENT {
            chain.push(tree.poses[id as usize]);
            id = tree.parent[id as usize];
        }
        chain.reverse();
        CarPath { segments: chain.windows(2).map(|w| steer(w[0], w[1])).collect() }
    });
    CarPlanResult {
        cost: path.as_ref().map(CarPath::length),
        path,
        iterations,
        nodes: tree.poses.len() as u32,
        seconds: clock.elapsed().as_secs_f64(),
        history,
    }
}

//! RRT, RRT*, Informed RRT* and their heuristic forms (sampling a region) on a grid.

use crate::collision::CollisionChecker;
use crate::nn::BucketIndex;
use crate::sampling::{Ellipse, RegionCells, draw_informed, draw_region_informed};
use lodestar_world::Point;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::cell::OnceCell;
use std::sync::OnceLock;
use std::time::Instant;

/// Settings shared by every planner.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RrtOptions {
    /// Longest edge the tree grows by, in cells: the RRT step of ground truth (the paper's 5),
    /// or a planner's range (OMPL's rule, [`crate::default_range`], is the usual choice).
    pub step: f64,
    /// Probability of sampling the goal itself.
    pub goal_bias: f64,
    /// A node this close to the goal (with a free segment to it) connects to it.
    pub goal_radius: f64,
    /// Iterations (samples drawn) before giving up.
    pub max_iterations: u32,
}

impl Default for RrtOptions {
    fn default() -> Self {
        Self { step: 5.0, goal_bias: 0.05, goal_radius: 5.0, max_iterations: 20_000 }
    }
}

/// RRT*'s extra settings.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RrtStarOptions {
    /// Scale of the Karaman–Frazzoli rewiring radius `γ·sqrt(ln n / n)`; `None` takes the
    /// smallest γ with the asymptotic-optimality guarantee for the map's free area.
    pub gamma: Option<f64>,
    /// Upper bound of the rewiring radius; `None` caps it at the step (the usual choice).
    pub radius_cap: Option<f64>,
    /// Stop as soon as the best cost is at or below this (e.g. 1.01 × the exact optimum).
    pub stop_at_cost: Option<f64>,
    /// Stop after this many seconds of wall-clock time (with iterations and the target cost,
    /// whichever comes first). Runs with a time limit are not reproducible to the byte.
    #[serde(default)]
    pub time_limit: Option<f64>,
    /// While no path exists, stop after this many seconds instead of `time_limit` (`None`: the
    /// same limit), so a hard query can get its first path after the usual budget.
    #[serde(default)]
    pub unsolved_time_limit: Option<f64>,
    /// Informed RRT*: once a path of cost `c` exists, sample only the ellipse
    /// `{x : |x − s| + |x − g| ≤ c}` (with a region: its cells inside the ellipse).
    #[serde(default)]
    pub informed: bool,
    /// With a region: move samples from the region to uniform (or the ellipse) while the best
    /// cost stalls, so a region around the wrong corridor cannot trap the run (see
    /// [`stalled_uniform_share`]). Off, μ stays fixed (the paper's planner).
    #[serde(default)]
    pub widen_on_stall: bool,
}

/// Where samples come from.
#[derive(Debug, Clone, Copy)]
pub enum Sampler<'a> {
    /// Uniform over the map.
    Uniform,
    /// With probability `mu` uniform (or, informed, from the ellipse), otherwise a uniform point
    /// inside a random cell of the region (informed: a region cell inside the ellipse).
    Region { region: &'a RegionCells, mu: f64 },
    /// Uniform until the region arrives, then as [`Sampler::Region`]: planning while the network
    /// predicts.
    Late { arrival: Arrival<'a>, mu: f64 },
}

/// When a [`Sampler::Late`] region reaches the run.
#[derive(Debug, Clone, Copy)]
pub enum Arrival<'a> {
    /// Before this iteration: a deterministic stand-in for a prediction, for reproducible runs.
    AtIteration(u32, &'a RegionCells),
    /// Once the run's clock passes this many seconds: a prediction of known latency running on
    /// another core (the evaluator's end-to-end method).
    AtSeconds(f64, &'a RegionCells),
    /// Once another thread fills the cell (`lodestar plan --checkpoint`).
    Signal(&'a OnceLock<RegionCells>),
}

impl<'a> Arrival<'a> {
    fn ready(&self, iteration: u32, clock: &Instant) -> Option<&'a RegionCells> {
        match *self {
            Self::AtIteration(at, region) => (iteration >= at).then_some(region),
            Self::AtSeconds(at, region) => (clock.elapsed().as_secs_f64() >= at).then_some(region),
            Self::Signal(cell) => cell.get(),
        }
    }
}

/// Iterations a run must stall before [`RrtStarOptions::widen_on_stall`] first widens.
pub const STALL_MIN_ITERATIONS: u32 = 1000;

/// The share of uniform samples after `since` iterations without progress (a cost 1% below the
/// last progress), when progress was last made at iteration `at`: μ at first, then half of the
/// region's share moves to uniform for every stretch as long as the run before the progress
/// (at least [`STALL_MIN_ITERATIONS`]). The schedule doubles, so a trapped run is uniform within
/// a constant factor of its iterations, and a run that keeps improving keeps its region.
pub fn stalled_uniform_share(mu: f64, at: u32, since: u32) -> f64 {
    match since / at.max(STALL_MIN_ITERATIONS) {
        0 => mu,
        stretches => 1.0 - (1.0 - mu) * 0.5f64.powi(stretches.min(60) as i32),
    }
}

/// The best cost improved at this point of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Improvement {
    pub iteration: u32,
    pub nodes: u32,
    pub seconds: f64,
    pub cost: f64,
}

/// What one planner run did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanResult {
    /// Start to goal, or `None` if the cap was hit first.
    pub path: Option<Vec<Point>>,
    pub cost: Option<f64>,
    pub iterations: u32,
    pub nodes: u32,
    pub seconds: f64,
    /// First solution and every improvement after it.
    pub history: Vec<Improvement>,
    /// Tree edges (parent, child), kept only when asked for (for pictures).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tree: Option<Vec<(Point, Point)>>,
    /// A [`Sampler::Late`] run: the iteration and second its region arrived (`None`: never).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub region_arrived: Option<(u32, f64)>,
}

impl PlanResult {
    pub fn solved(&self) -> bool {
        self.path.is_some()
    }

    /// The first improvement reaching `cost` or below.
    pub fn first_at_or_below(&self, cost: f64) -> Option<&Improvement> {
        self.history.iter().find(|i| i.cost <= cost)
    }
}

/// The search tree: nodes, parents, costs and children (for rewiring).
struct Tree {
    index: BucketIndex,
    parent: Vec<u32>,
    cost: Vec<f64>,
    children: Vec<Vec<u32>>,
    rewirable: bool,
}

const NO_PARENT: u32 = u32::MAX;

impl Tree {
    /// A tree rooted at `root`; `rewirable` keeps child lists (RRT* needs them, RRT does not).
    fn new(checker: &CollisionChecker, root: Point, rewirable: bool) -> Self {
        let index = if rewirable {
            BucketIndex::new(checker.width() as f64, checker.height() as f64, 8.0)
        } else {
            BucketIndex::for_nearest(checker.width() as f64, checker.height() as f64)
        };
        let mut tree = Self { index, parent: Vec::new(), cost: Vec::new(), children: Vec::new(), rewirable };
        tree.reset(root);
        tree
    }

    /// Back to a lone root, keeping memory for the next run.
    fn reset(&mut self, root: Point) {
        self.index.clear();
        self.parent.clear();
        self.cost.clear();
        self.children.clear();
        self.index.insert(root);
        self.parent.push(NO_PARENT);
        self.cost.push(0.0);
        if self.rewirable {
            self.children.push(Vec::new());
        }
    }

    fn add(&mut self, p: Point, parent: u32, cost: f64) -> u32 {
        let id = self.index.insert(p);
        self.parent.push(parent);
        self.cost.push(cost);
        if self.rewirable {
            self.children.push(Vec::new());
            self.children[parent as usize].push(id);
        }
        id
    }

    fn path_to(&self, mut id: u32, goal: Point) -> Vec<Point> {
        let mut path = vec![goal];
        while id != NO_PARENT {
            path.push(self.index.point(id));
            id = self.parent[id as usize];
        }
        path.reverse();
        path
    }

    fn reparent(&mut self, id: u32, new_parent: u32, new_cost: f64) {
        reparent(&mut self.parent, &mut self.children, &mut self.cost, id, new_parent, new_cost);
    }

    fn edges(&self) -> Vec<(Point, Point)> {
        (1..self.parent.len()).map(|i| (self.index.point(self.parent[i]), self.index.point(i as u32))).collect()
    }
}

/// Moves node `id` of a tree (parents, child lists, costs) under `new_parent` at `new_cost`,
/// shifting its subtree's costs by the same amount (RRT*'s rewiring, in 2-D and SE(2)).
pub(crate) fn reparent(
    parent: &mut [u32],
    children: &mut [Vec<u32>],
    cost: &mut [f64],
    id: u32,
    new_parent: u32,
    new_cost: f64,
) {
    let old = parent[id as usize];
    let kids = &mut children[old as usize];
    if let Some(pos) = kids.iter().position(|&k| k == id) {
        kids.swap_remove(pos);
    }
    parent[id as usize] = new_parent;
    children[new_parent as usize].push(id);
    let delta = new_cost - cost[id as usize];
    let mut stack = vec![id];
    while let Some(n) = stack.pop() {
        cost[n as usize] += delta;
        stack.extend_from_slice(&children[n as usize]);
    }
}

/// Whether `a.distance(b) <= r`, taking the square root only where the squares are within
/// rounding of each other: `sqrt` is correctly rounded and monotonic and `sqrt(fl(r·r)) = r`, so
/// the answer is the same.
#[inline]
fn within(a: Point, b: Point, r: f64) -> bool {
    let (d2, r2) = (a.distance_squared(b), r * r);
    d2 <= r2 || (d2 <= r2 * (1.0 + 1e-14) && d2.sqrt() <= r)
}

fn steer(from: Point, to: Point, step: f64) -> Point {
    let d = from.distance(to);
    if d <= step {
        return to;
    }
    let t = step / d;
    Point::new(from.x + (to.x - from.x) * t, from.y + (to.y - from.y) * t)
}

fn uniform(checker: &CollisionChecker, rng: &mut impl Rng) -> Point {
    Point::new(rng.random::<f64>() * checker.width() as f64, rng.random::<f64>() * checker.height() as f64)
}

/// The informed set of the best path so far and how many region cells can meet it.
#[derive(Debug, Clone, Copy)]
struct Informed {
    ellipse: Ellipse,
    prefix: usize,
}

fn draw(
    checker: &CollisionChecker,
    sampler: &Sampler<'_>,
    informed: Option<&Informed>,
    goal: Point,
    goal_bias: f64,
    rng: &mut impl Rng,
) -> Point {
    if rng.random::<f64>() < goal_bias {
        return goal;
    }
    let (w, h) = (checker.width() as f64, checker.height() as f64);
    match (*sampler, informed) {
        (Sampler::Region { region, mu }, Some(i)) if rng.random::<f64>() >= mu => {
            draw_region_informed(region, i.prefix, &i.ellipse, w, h, rng)
        }
        (_, Some(i)) => draw_informed(&i.ellipse, w, h, rng),
        (Sampler::Region { region, mu }, None) if !region.is_empty() && rng.random::<f64>() >= mu => region.draw(rng),
        (_, None) => uniform(checker, rng),
    }
}

/// Memory reused across planner runs on one map (the ground truth runs RRT 50 times per task).
pub struct RrtWorkspace {
    tree: Tree,
}

impl std::fmt::Debug for RrtWorkspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RrtWorkspace").field("nodes", &self.tree.parent.len()).finish()
    }
}

impl RrtWorkspace {
    pub fn new(checker: &CollisionChecker) -> Self {
        Self { tree: Tree::new(checker, Point::default(), false) }
    }
}

/// Plain RRT: returns at the first path found.
pub fn rrt(
    checker: &CollisionChecker,
    start: Point,
    goal: Point,
    opts: &RrtOptions,
    keep_tree: bool,
    rng: &mut impl Rng,
) -> PlanResult {
    rrt_in(&mut RrtWorkspace::new(checker), checker, start, goal, opts, keep_tree, rng)
}

/// [`rrt`] in a reused workspace (which must come from a map of the same size).
pub fn rrt_in(
    workspace: &mut RrtWorkspace,
    checker: &CollisionChecker,
    start: Point,
    goal: Point,
    opts: &RrtOptions,
    keep_tree: bool,
    rng: &mut impl Rng,
) -> PlanResult {
    let clock = Instant::now();
    let tree = &mut workspace.tree;
    tree.reset(start);
    let result = |tree: &Tree, path: Option<Vec<Point>>, iterations: u32, clock: Instant| {
        let cost = path.as_ref().map(|p| lodestar_world::geometry::polyline_length(p));
        let seconds = clock.elapsed().as_secs_f64();
        let nodes = tree.parent.len() as u32;
        PlanResult {
            history: cost
                .map(|cost| vec![Improvement { iteration: iterations, nodes, seconds, cost }])
                .unwrap_or_default(),
            path,
            cost,
            iterations,
            nodes,
            seconds,
            tree: keep_tree.then(|| tree.edges()),
            region_arrived: None,
        }
    };
    if start.distance(goal) <= opts.goal_radius && checker.segment_free(start, goal) {
        return result(tree, Some(vec![start, goal]), 0, clock);
    }
    for it in 1..=opts.max_iterations {
        let sample = draw(checker, &Sampler::Uniform, None, goal, opts.goal_bias, rng);
        let near = tree.index.nearest(sample).expect("tree has its root");
        let from = tree.index.point(near);
        let new = steer(from, sample, opts.step);
        if new == from || !checker.segment_free(from, new) {
            continue;
        }
        // RRT never reads a node's cost (the result measures its path): no square root for it.
        let id = tree.add(new, near, 0.0);
        if within(new, goal, opts.goal_radius) && checker.segment_free(new, goal) {
            return result(tree, Some(tree.path_to(id, goal)), it, clock);
        }
    }
    result(tree, None, opts.max_iterations, clock)
}

/// The smallest Karaman–Frazzoli γ for asymptotic optimality in 2-D: `2·sqrt(1.5·A/π)`.
pub fn kf_gamma(free_area: f64) -> f64 {
    2.0 * (1.5 * free_area / std::f64::consts::PI).sqrt()
}

/// What one [`rrt_star`] run plans and how: a struct, so that call sites name each setting.
#[derive(Debug, Clone, Copy)]
pub struct RrtStarRun<'a> {
    pub start: Point,
    pub goal: Point,
    pub opts: RrtOptions,
    pub star: RrtStarOptions,
    pub sampler: Sampler<'a>,
    /// Keep the tree's edges in the result (for pictures).
    pub keep_tree: bool,
}

impl RrtStarRun<'_> {
    /// Uniform RRT* from `start` to `goal` with the default settings.
    pub fn new(start: Point, goal: Point) -> Self {
        Self {
            start,
            goal,
            opts: RrtOptions::default(),
            star: RrtStarOptions::default(),
            sampler: Sampler::Uniform,
            keep_tree: false,
        }
    }
}

/// RRT* (and, with a [`Sampler::Region`], heuristic RRT*; with `star.informed`, Informed RRT*):
/// runs to the iteration cap, the time limit or `stop_at_cost`, whichever comes first, recording
/// every improvement of the best path.
pub fn rrt_star(checker: &CollisionChecker, run: &RrtStarRun<'_>, rng: &mut impl Rng) -> PlanResult {
    let RrtStarRun { start, goal, ref opts, ref star, ref sampler, keep_tree } = *run;
    let clock = Instant::now();
    let mut tree = Tree::new(checker, start, true);
    let gamma = star.gamma.unwrap_or_else(|| kf_gamma(checker.free_cells() as f64));
    let cap = star.radius_cap.unwrap_or(opts.step);
    // A region sorted for another query cannot bound the ellipse: sort a copy for this one (a
    // late region when it arrives; `OnceCell` lets the run borrow it from then on).
    let resorted = OnceCell::new();
    let focused = |region: &'_ RegionCells| -> bool { !star.informed || region.focus() == (start, goal) };
    let (mut region, mu, mut pending): (Option<&RegionCells>, f64, Option<Arrival<'_>>) = match *sampler {
        Sampler::Uniform => (None, 0.0, None),
        Sampler::Region { region, mu } => (Some(region), mu, None),
        Sampler::Late { arrival, mu } => (None, mu, Some(arrival)),
    };
    if let Some(r) = region.filter(|r| !focused(r)) {
        region = Some(resorted.get_or_init(|| RegionCells::new(r.cells().to_vec(), checker.width(), start, goal)));
    }
    let informed_by = |cost: f64, region: Option<&RegionCells>| Informed {
        ellipse: Ellipse::new(start, goal, cost),
        prefix: region.map_or(0, |r| r.prefix_within(cost)),
    };
    let mut informed: Option<Informed> = None;
    let mut goal_links: Vec<u32> = Vec::new();
    let mut best: Option<(f64, u32)> = None;
    let mut history = Vec::new();
    let mut near = Vec::new();
    let mut region_arrived = None;
    // The last progress (a cost 1% below the one before) for `widen_on_stall`.
    let (mut progress_cost, mut progress_at) = (f64::INFINITY, 0u32);
    if start.distance(goal) <= opts.goal_radius && checker.segment_free(start, goal) {
        goal_links.push(0);
        best = Some((start.distance(goal), 0));
        progress_cost = start.distance(goal);
        history.push(Improvement { iteration: 0, nodes: 1, seconds: 0.0, cost: start.distance(goal) });
        if star.informed {
            informed = Some(informed_by(start.distance(goal), region));
        }
    }
    let mut iterations = 0;
    for it in 1..=opts.max_iterations {
        iterations = it;
        if let (Some((c, _)), Some(stop)) = (best, star.stop_at_cost)
            && c <= stop
        {
            iterations = it - 1;
            break;
        }
        let limit = if best.is_none() { star.unsolved_time_limit.or(star.time_limit) } else { star.time_limit };
        if limit.is_some_and(|t| clock.elapsed().as_secs_f64() >= t) {
            iterations = it - 1;
            break;
        }
        if let Some(r) = pending.and_then(|p| p.ready(it, &clock)) {
            pending = None;
            region_arrived = Some((it, clock.elapsed().as_secs_f64()));
            let r = if focused(r) {
                r
            } else {
                resorted.get_or_init(|| RegionCells::new(r.cells().to_vec(), checker.width(), start, goal))
            };
            region = Some(r);
            if let (Some((c, _)), true) = (best, star.informed) {
                informed = Some(informed_by(c, region));
            }
        }
        let now = match region {
            // (`draw` treats an empty region as uniform.)
            Some(region) => {
                let mu =
                    if star.widen_on_stall { stalled_uniform_share(mu, progress_at, it - progress_at) } else { mu };
                Sampler::Region { region, mu }
            }
            _ => Sampler::Uniform,
        };
        let sample = draw(checker, &now, informed.as_ref(), goal, opts.goal_bias, rng);
        let nearest = tree.index.nearest(sample).expect("tree has its root");
        let from = tree.index.point(nearest);
        let new = steer(from, sample, opts.step);
        if new == from || !checker.segment_free(from, new) {
            continue;
        }
        let n = tree.parent.len() as f64;
        let radius = (gamma * ((n + 1.0).ln() / (n + 1.0)).sqrt()).min(cap);
        tree.index.within_unordered(new, radius, &mut near);
        // Choose the parent: cheapest collision-free neighbour (the nearest is always valid).
        let mut parent = nearest;
        let mut parent_cost = tree.cost[nearest as usize] + from.distance(new);
        for &nb in &near {
            if nb == nearest {
                continue;
            }
            let p = tree.index.point(nb);
            let c = tree.cost[nb as usize] + p.distance(new);
            if c < parent_cost && checker.segment_free(p, new) {
                parent = nb;
                parent_cost = c;
            }
        }
        let id = tree.add(new, parent, parent_cost);
        // Rewire neighbours through the new node where that is cheaper.
        let mut rewired = false;
        for &nb in &near {
            if nb == parent {
                continue;
            }
            let p = tree.index.point(nb);
            let c = parent_cost + new.distance(p);
            if c < tree.cost[nb as usize] && checker.segment_free(new, p) {
                tree.reparent(nb, id, c);
                rewired = true;
            }
        }
        let mut linked = false;
        if new.distance(goal) <= opts.goal_radius && checker.segment_free(new, goal) {
            goal_links.push(id);
            linked = true;
        }
        if linked || (rewired && !goal_links.is_empty()) {
            let cand = goal_links
                .iter()
                .map(|&g| (tree.cost[g as usize] + tree.index.point(g).distance(goal), g))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .expect("non-empty");
            // Costs only fall (rewiring lowers them, links add candidates), so `cand` is the best.
            if best.is_none_or(|(c, _)| cand.0 < c - 1e-12) {
                history.push(Improvement {
                    iteration: it,
                    nodes: tree.parent.len() as u32,
                    seconds: clock.elapsed().as_secs_f64(),
                    cost: cand.0,
                });
                if star.informed {
                    informed = Some(informed_by(cand.0, region));
                }
                if cand.0 < 0.99 * progress_cost {
                    (progress_cost, progress_at) = (cand.0, it);
                }
            }
            best = Some(cand);
        }
    }
    let path = best.map(|(_, g)| tree.path_to(g, goal));
    PlanResult {
        cost: best.map(|(c, _)| c),
        path,
        iterations,
        nodes: tree.parent.len() as u32,
        seconds: clock.elapsed().as_secs_f64(),
        history,
        tree: keep_tree.then(|| tree.edges()),
        region_arrived,
    }
}

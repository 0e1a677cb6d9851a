//! Hybrid A* (Dolgov, Thrun, Montemerlo, Diebel 2008), as Nav2's Smac planner runs it: A* over
//! cells × heading bins whose nodes keep continuous poses, expanded by arcs at the minimum
//! turning radius (and straight), forward and, for Reeds–Shepp, reverse; an analytic expansion
//! (the shortest steering path to the goal, taken when it is free); and the larger of two
//! heuristics, the steering length without obstacles and the point robot's geodesic distance
//! with obstacles. The first path is then shortcut (see [`super::shortcut`]).

use super::footprint::{FootprintChecker, Primitive};
use super::steer::{SteerPath, Turn};
use super::{CarPath, CarPlanResult, ShortcutOptions, shortcut};
use crate::rrt::Improvement;
use lodestar_world::{Grid, Point, Pose};

use serde::{Deserialize, Serialize};
use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};
use std::hash::BuildHasherDefault;
use std::time::Instant;

/// Hybrid A*'s settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HybridAStarOptions {
    /// Heading bins (Smac's default: 72, 5° each).
    pub headings: u32,
    /// Length of each motion primitive, in cells: long enough to leave its cell (> √2).
    pub step: f64,
    /// Weight on the heuristic (1: A*; above 1 trades cost for speed).
    pub heuristic_weight: f64,
    /// Try the analytic expansion every this many expansions (and at every node once the
    /// steering distance to the goal is under 4 turning radii).
    pub analytic_every: u32,
    /// Give up after this many expansions.
    pub max_expansions: u32,
    /// Give up after this many seconds (runs with a time limit are not reproducible to the byte).
    pub time_limit: Option<f64>,
    /// Shortcut the path found; `None` returns it as searched.
    pub shortcut: Option<ShortcutOptions>,
}

impl Default for HybridAStarOptions {
    fn default() -> Self {
        Self {
            headings: 72,
            step: 1.5,
            heuristic_weight: 1.0,
            analytic_every: 10,
            max_expansions: 2_000_000,
            time_limit: None,
            shortcut: Some(ShortcutOptions::default()),
        }
    }
}

/// The geodesic distance to the goal through the cells the car's grown footprint can be centred
/// in (those whose centre is at least its half width from every obstacle cell), by 8-connected
/// Dijkstra from the goal (octile steps, at most 8.2% above the any-angle distance), computed
/// lazily: the search settles cells only until the one asked for is settled, so a query's cost
/// follows the area Hybrid A* explores, not the map's. It knows which doors and gaps the car
/// cannot pass, which the point robot's distance does not; it is not a strict lower bound near
/// walls, which Hybrid A* (not optimal anyway) does not need. Unreachable cells give ∞.
#[derive(Debug)]
pub struct GoalDistance {
    width: usize,
    height: usize,
    blocked: Vec<bool>,
    state: std::cell::RefCell<Dijkstra>,
}

#[derive(Debug)]
struct Dijkstra {
    dist: Vec<f32>,
    settled: Vec<bool>,
    heap: BinaryHeap<Frontier>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Frontier {
    d: f32,
    cell: u32,
}
impl Eq for Frontier {}
impl Ord for Frontier {
    fn cmp(&self, other: &Self) -> Ordering {
        other.d.total_cmp(&self.d).then(other.cell.cmp(&self.cell))
    }
}
impl PartialOrd for Frontier {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl GoalDistance {
    pub fn for_car(grid: &Grid, checker: &FootprintChecker, goal: Point) -> Self {
        let half = checker.car().width / 2.0 + checker.margin();
        let (w, h) = (grid.width() as usize, grid.height() as usize);
        let mut blocked = vec![false; w * h];
        for y in 0..h {
            for x in 0..w {
                let centre = Point::new(x as f64 + 0.5, y as f64 + 0.5);
                blocked[y * w + x] = checker.clearance_at(centre) < half + 0.5;
            }
        }
        let mut state =
            Dijkstra { dist: vec![f32::INFINITY; w * h], settled: vec![false; w * h], heap: BinaryHeap::new() };
        let (gx, gy) = goal.cell();
        if gx >= 0 && gy >= 0 && (gx as usize) < w && (gy as usize) < h {
            let g = gy as usize * w + gx as usize;
            blocked[g] = false;
            state.dist[g] = 0.0;
            state.heap.push(Frontier { d: 0.0, cell: g as u32 });
        }
        Self { width: w, height: h, blocked, state: std::cell::RefCell::new(state) }
    }

    /// The distance from the cell holding `p` to the goal (∞ where none exists).
    pub fn at(&self, p: Point) -> f64 {
        let (x, y) = (p.x.max(0.0) as usize, p.y.max(0.0) as usize);
        if x >= self.width || y >= self.height {
            return f64::INFINITY;
        }
        let target = y * self.width + x;
        let mut s = self.state.borrow_mut();
        let w = self.width as isize;
        while !s.settled[target] {
            let Some(Frontier { d, cell }) = s.heap.pop() else { break };
            let c = cell as usize;
            if s.settled[c] || d > s.dist[c] {
                continue;
            }
            s.settled[c] = true;
            let (cx, cy) = ((c % self.width) as isize, (c / self.width) as isize);
            for (dx, dy, step) in STEPS {
                let (nx, ny) = (cx + dx, cy + dy);
                if nx < 0 || ny < 0 || nx >= w || ny >= self.height as isize {
                    continue;
                }
                let n = (ny * w + nx) as usize;
                // No diagonal step between two blocked cells.
                if self.blocked[n]
                    || (dx != 0
                        && dy != 0
                        && (self.blocked[(cy * w + nx) as usize] || self.blocked[(ny * w + cx) as usize]))
                {
                    continue;
                }
                let nd = d + step;
                if nd < s.dist[n] {
                    s.dist[n] = nd;
                    s.heap.push(Frontier { d: nd, cell: n as u32 });
                }
            }
        }
        if s.settled[target] { s.dist[target] as f64 } else { f64::INFINITY }
    }
}

const STEPS: [(isize, isize, f32); 8] = [
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, std::f32::consts::SQRT_2),
    (1, -1, std::f32::consts::SQRT_2),
    (-1, 1, std::f32::consts::SQRT_2),
    (-1, -1, std::f32::consts::SQRT_2),
];

#[derive(Debug, Clone, Copy)]
struct Node {
    pose: Pose,
    g: f64,
    /// Steering length to the goal without obstacles (computed once, for the heuristic).
    to_goal: f64,
    parent: u32,
    /// The primitive from the parent (unused at the root).
    motion: SteerPath,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Open {
    f: f64,
    g: f64,
    node: u32,
}

impl Eq for Open {}
impl Ord for Open {
    fn cmp(&self, other: &Self) -> Ordering {
        // Smallest f first; among equals the deeper node (larger g), then the older one.
        other.f.total_cmp(&self.f).then(self.g.total_cmp(&other.g)).then(other.node.cmp(&self.node))
    }
}
impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

const NONE: u32 = u32::MAX;
const CLOSED: u32 = 1 << 31;

/// A multiplicative hash for the search's integer keys (SipHash would cost more than a lookup).
#[derive(Debug, Default)]
struct KeyHasher(u64);

impl std::hash::Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }
    fn write_usize(&mut self, v: usize) {
        self.0 = (v as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(29);
    }
}

/// Hybrid A* from `start` to `goal` (both poses must be free with the grown footprint). Stops at
/// the first path (then shortcut), the expansion cap or the time limit. Deterministic without a
/// time limit.
pub fn hybrid_a_star(
    grid: &Grid,
    checker: &FootprintChecker,
    start: Pose,
    goal: Pose,
    opts: &HybridAStarOptions,
) -> CarPlanResult {
    let clock = Instant::now();
    let goal_distance = GoalDistance::for_car(grid, checker, goal.point());
    hybrid_a_star_with(checker, &goal_distance, start, goal, opts, clock)
}

/// [`hybrid_a_star`] with the goal's distance field already computed (`clock` counts from
/// whenever the caller started timing).
pub fn hybrid_a_star_with(
    checker: &FootprintChecker,
    goal_distance: &GoalDistance,
    start: Pose,
    goal: Pose,
    opts: &HybridAStarOptions,
    clock: Instant,
) -> CarPlanResult {
    hybrid_a_star_within(checker, goal_distance, start, goal, opts, clock, None)
}

/// How far a search confined to a 64² region may leave it, in cells: a 4×2 car's half diagonal,
/// rounded up (the region is drawn for the reference point; the footprint reaches past it).
pub const REGION_GROW: u32 = 3;

/// A row-major set of map cells a search may enter: a region, grown so the car has room.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchArea {
    width: u32,
    cells: Vec<bool>,
}

impl SearchArea {
    /// The cells within `grow` cells (Chebyshev) of `cells` (indices `y * width + x`) on a
    /// `width × height` map, and those of `start` and `goal`.
    pub fn grown(cells: &[u32], width: u32, height: u32, grow: u32, start: Point, goal: Point) -> Self {
        let (w, h) = (width as usize, height as usize);
        let mut seed = vec![false; w * h];
        for &c in cells {
            if (c as usize) < seed.len() {
                seed[c as usize] = true;
            }
        }
        for p in [start, goal] {
            let (x, y) = p.cell();
            if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                seed[y as usize * w + x as usize] = true;
            }
        }
        // Separable dilation: rows, then columns.
        let g = grow as usize;
        let mut rows = vec![false; w * h];
        for y in 0..h {
            let mut last: Option<usize> = None;
            for x in 0..w {
                if seed[y * w + x] {
                    last = Some(x);
                }
                let near_left = last.is_some_and(|l| x - l <= g);
                let near_right = (x..(x + g + 1).min(w)).any(|xx| seed[y * w + xx]);
                rows[y * w + x] = near_left || near_right;
            }
        }
        let mut out = vec![false; w * h];
        for x in 0..w {
            for y in 0..h {
                let lo = y.saturating_sub(g);
                let hi = (y + g + 1).min(h);
                out[y * w + x] = (lo..hi).any(|yy| rows[yy * w + x]);
            }
        }
        Self { width, cells: out }
    }

    #[inline]
    fn contains(&self, p: Point) -> bool {
        let w = self.width as usize;
        let (x, y) = (p.x.max(0.0) as usize, p.y.max(0.0) as usize);
        x < w && self.cells.get(y * w + x).copied().unwrap_or(false)
    }

    /// How many cells the area holds.
    pub fn len(&self) -> usize {
        self.cells.iter().filter(|&&c| c).count()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// [`hybrid_a_star_with`], expanding only nodes whose pose lies in `area` when one is given (a
/// search confined to a region: it fails where the region misses the way).
pub fn hybrid_a_star_within(
    checker: &FootprintChecker,
    goal_distance: &GoalDistance,
    start: Pose,
    goal: Pose,
    opts: &HybridAStarOptions,
    clock: Instant,
    area: Option<&SearchArea>,
) -> CarPlanResult {
    let car = *checker.car();
    let (w, h) = (checker.width() as usize, checker.height() as usize);
    let bins = opts.headings.max(1) as usize;
    let bin_width = std::f64::consts::TAU / bins as f64;
    let key = |p: Pose| -> usize {
        let (x, y) = ((p.x as usize).min(w - 1), (p.y as usize).min(h - 1));
        let b = ((p.theta + std::f64::consts::PI) / bin_width) as usize % bins;
        (y * w + x) * bins + b
    };
    // (heuristic, steering length): the steering length also decides when to try the analytic
    // expansion, so it is kept with the node rather than computed again.
    let heuristic = |p: Pose| {
        let steering = car.motion.distance(p, goal, car.turning_radius);
        let geodesic = goal_distance.at(p.point());
        (if geodesic.is_finite() { steering.max(geodesic) } else { steering }, steering)
    };
    // Discrete state → node id + 1 (top bit: closed). A hash map, not a dense array over every
    // cell and heading: a search touches a small part of them, and a 12 MB array costs more in
    // page faults than the search itself.
    let mut slot: HashMap<usize, u32, BuildHasherDefault<KeyHasher>> = HashMap::default();
    let mut nodes: Vec<Node> = Vec::new();
    let mut open = BinaryHeap::new();
    let root_motion = SteerPath::single(start, car.turning_radius, Turn::Straight, 0.0);
    let (h0, to_goal0) = heuristic(start);
    nodes.push(Node { pose: start, g: 0.0, to_goal: to_goal0, parent: NONE, motion: root_motion });
    slot.insert(key(start), 1);
    open.push(Open { f: opts.heuristic_weight * h0, g: 0.0, node: 0 });
    // Each motion's poses relative to its start, once: an expansion places them.
    let primitives = Primitive::lattice(checker, opts.step);
    let mut expansions = 0u32;
    let mut found: Option<(u32, SteerPath)> = None;
    let out_of_time = |expansions: u32| {
        expansions.is_multiple_of(64) && opts.time_limit.is_some_and(|t| clock.elapsed().as_secs_f64() >= t)
    };
    if checker.pose_free_grown(start) && checker.pose_free_grown(goal) {
        while let Some(Open { node, .. }) = open.pop() {
            let n = nodes[node as usize];
            let k = key(n.pose);
            match slot.get_mut(&k) {
                Some(v) if *v == node + 1 => *v |= CLOSED,
                _ => continue,
            }
            expansions += 1;
            if expansions > opts.max_expansions || out_of_time(expansions) {
                break;
            }
            if expansions == 1
                || expansions.is_multiple_of(opts.analytic_every.max(1))
                || n.to_goal < 4.0 * car.turning_radius
            {
                let to_goal = car.motion.path(n.pose, goal, car.turning_radius);
                if checker.path_free(&to_goal) {
                    found = Some((node, to_goal));
                    break;
                }
            }
            let turned = n.pose.theta.sin_cos();
            for primitive in &primitives {
                let end = primitive.end_from(n.pose, turned);
                let k = key(end);
                let g = n.g + opts.step;
                if let Some(&existing) = slot.get(&k)
                    && (existing & CLOSED != 0 || nodes[existing as usize - 1].g <= g)
                {
                    continue;
                }
                if area.is_some_and(|a| !a.contains(end.point())) || !checker.primitive_free(n.pose, turned, primitive)
                {
                    continue;
                }
                let (hv, to_goal) = heuristic(end);
                let id = nodes.len() as u32;
                nodes.push(Node { pose: end, g, to_goal, parent: node, motion: primitive.motion_from(n.pose) });
                slot.insert(k, id + 1);
                open.push(Open { f: g + opts.heuristic_weight * hv, g, node: id });
            }
        }
    }
    let mut history = Vec::new();
    let path = found.map(|(mut id, last)| {
        let mut segments = vec![last];
        while nodes[id as usize].parent != NONE {
            segments.push(nodes[id as usize].motion);
            id = nodes[id as usize].parent;
        }
        segments.reverse();
        segments.retain(|s| s.length() > 0.0);
        let searched = CarPath { segments };
        history.push(Improvement {
            iteration: expansions,
            nodes: nodes.len() as u32,
            seconds: clock.elapsed().as_secs_f64(),
            cost: searched.length(),
        });
        match opts.shortcut {
            Some(sc) => {
                let mut rng = lodestar_world::rng::stream(0, &[expansions as u64]);
                let short = shortcut(checker, &searched, &sc, &mut rng);
                if short.length() < searched.length() - 1e-9 {
                    history.push(Improvement {
                        iteration: expansions,
                        nodes: nodes.len() as u32,
                        seconds: clock.elapsed().as_secs_f64(),
                        cost: short.length(),
                    });
                }
                short
            }
            None => searched,
        }
    });
    CarPlanResult {
        cost: path.as_ref().map(CarPath::length),
        path,
        iterations: expansions,
        nodes: nodes.len() as u32,
        seconds: clock.elapsed().as_secs_f64(),
        history,
    }
}

/// What one [`anytime_hybrid_a_star`] run searches: a struct, so that call sites name each
/// setting.
#[derive(Debug, Clone, Copy)]
pub struct AnytimeHybrid<'a> {
    pub start: Pose,
    pub goal: Pose,
    pub opts: HybridAStarOptions,
    /// The heuristic weights, searched in this order.
    pub weights: &'a [f64],
    /// Where every search is confined when given; if the first (fastest) search finds no path
    /// there, the searches go on over the whole map.
    pub area: Option<&'a SearchArea>,
}

impl<'a> AnytimeHybrid<'a> {
    /// [`ANYTIME_WEIGHTS`] over the whole map.
    pub fn new(start: Pose, goal: Pose, opts: HybridAStarOptions) -> Self {
        Self { start, goal, opts, weights: &ANYTIME_WEIGHTS, area: None }
    }

    pub fn weights(self, weights: &'a [f64]) -> Self {
        Self { weights, ..self }
    }

    pub fn area(self, area: Option<&'a SearchArea>) -> Self {
        Self { area, ..self }
    }
}

/// Hybrid A* as an anytime planner: searches with falling heuristic weights (each an ordinary
/// Hybrid A* run, sharing one goal-distance field), keeping the best shortcut path, until the
/// weights run out or the time limit. The first weight gives a fast first path, the last (1) a
/// near-optimal one for the lattice.
pub fn anytime_hybrid_a_star(
    grid: &Grid,
    checker: &FootprintChecker,
    run: &AnytimeHybrid<'_>,
    clock: Instant,
) -> CarPlanResult {
    let AnytimeHybrid { start, goal, ref opts, weights, mut area } = *run;
    let goal_distance = GoalDistance::for_car(grid, checker, goal.point());
    let mut best: Option<CarPlanResult> = None;
    let (mut iterations, mut nodes) = (0, 0);
    let mut history: Vec<Improvement> = Vec::new();
    for &w in weights {
        if opts.time_limit.is_some_and(|t| clock.elapsed().as_secs_f64() >= t) {
            break;
        }
        let weighted = HybridAStarOptions { heuristic_weight: w, ..*opts };
        let mut run = hybrid_a_star_within(checker, &goal_distance, start, goal, &weighted, clock, area);
        if area.is_some() && best.is_none() && !run.solved() {
            // The area misses the way: search the whole map from here on.
            area = None;
            let rest = hybrid_a_star_within(checker, &goal_distance, start, goal, &weighted, clock, None);
            iterations += run.iterations;
            nodes += run.nodes;
            run = rest;
        }
        iterations += run.iterations;
        nodes += run.nodes;
        for i in &run.history {
            if history.last().is_none_or(|l| i.cost < l.cost - 1e-9) {
                history.push(Improvement { iteration: iterations, nodes, ..*i });
            }
        }
        if run.cost.is_some_and(|c| best.as_ref().and_then(|b| b.cost).is_none_or(|b| c < b)) {
            best = Some(run);
        }
    }
    let path = best.and_then(|b| b.path);
    CarPlanResult {
        cost: path.as_ref().map(CarPath::length),
        path,
        iterations,
        nodes,
        seconds: clock.elapsed().as_secs_f64(),
        history,
    }
}

/// The weights [`anytime_hybrid_a_star`] runs by default: a fast first path, then tighter ones.
pub const ANYTIME_WEIGHTS: [f64; 3] = [1.5, 1.2, 1.0];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::car::{Car, MOTION_RESOLUTION};

    #[test]
    fn an_area_grows_by_whole_cells_and_holds_both_ends() {
        let area = SearchArea::grown(&[5 * 10 + 5], 10, 10, 1, Point::new(0.5, 0.5), Point::new(9.5, 9.5));
        // The 3×3 block around (5, 5), and the two end cells grown too.
        assert_eq!(area.len(), 9 + 4 + 4);
        assert!(area.contains(Point::new(4.1, 6.9)) && !area.contains(Point::new(3.9, 5.5)));
        assert!(area.contains(Point::new(1.5, 1.5)) && area.contains(Point::new(8.2, 8.2)));
    }

    #[test]
    fn a_confined_search_stays_in_its_area_and_the_anytime_form_falls_back_when_it_misses() {
        // A wall across the map with a gap at the top: the way goes up and around.
        let mut grid = Grid::new(80, 80);
        for y in 0..60 {
            grid.set(40, y, true);
            grid.set(41, y, true);
        }
        let checker = FootprintChecker::new(&grid, Car::default(), MOTION_RESOLUTION).unwrap();
        let (start, goal) = (Pose::new(20.5, 10.5, 0.0), Pose::new(60.5, 10.5, 0.0));
        let goal_distance = GoalDistance::for_car(&grid, &checker, goal.point());
        let opts = HybridAStarOptions { heuristic_weight: 1.5, shortcut: None, ..Default::default() };
        let clock = Instant::now();
        // An area along the straight line misses the gap.
        let line: Vec<u32> = (10..70).map(|x| 10 * 80 + x).collect();
        let blocked = SearchArea::grown(&line, 80, 80, 3, start.point(), goal.point());
        let confined = hybrid_a_star_within(&checker, &goal_distance, start, goal, &opts, clock, Some(&blocked));
        assert!(!confined.solved(), "the area holds no way round the wall");
        let run = anytime_hybrid_a_star(
            &grid,
            &checker,
            &AnytimeHybrid::new(start, goal, opts).weights(&[1.5]).area(Some(&blocked)),
            clock,
        );
        assert!(run.solved(), "the anytime form searches the whole map once the area fails");
        // The whole map as the area is the unconfined search.
        let all: Vec<u32> = (0..80 * 80).collect();
        let whole = SearchArea::grown(&all, 80, 80, 0, start.point(), goal.point());
        let a = hybrid_a_star_within(&checker, &goal_distance, start, goal, &opts, clock, Some(&whole));
        let b = hybrid_a_star_with(&checker, &goal_distance, start, goal, &opts, clock);
        assert_eq!(a.cost, b.cost);
        assert!(a.path.unwrap().poses(0.5).iter().all(|p| whole.contains(p.point())));
    }
}

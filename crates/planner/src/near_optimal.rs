//! The near-optimal band of a task: the cells a path from start to goal can pass through at a cost
//! of at most (1 + δ)·c*, from two geodesic distance fields over the free space (TransPath's
//! path-probability target, as a set). The fields are computed by fast marching: an any-angle,
//! Euclidean distance, not a sum of 4- or 8-connected steps (whose error, up to 8% for
//! 8-connected steps, would exceed δ = 0.05).
//!
//! First-order fast marching overestimates distances a little (axis and diagonal stencils
//! together: at most 1.8% on an open map, measured). The
//! band is therefore taken against the fields' own shortest cost, min over cells of
//! `d_s + d_g`, so its error cancels to first order; `tests` measure the fields against the exact
//! optimum.

use crate::optimal::Open;
use lodestar_world::{Grid, Point, RegionMask};
use std::collections::BinaryHeap;

/// The map with a one-cell obstacle border, so neighbour lookups need no bounds checks.
struct Padded {
    /// Padded width (map width + 2).
    pw: usize,
    w: usize,
    h: usize,
    blocked: Vec<bool>,
}

impl Padded {
    fn new(grid: &Grid) -> Self {
        let (w, h) = (grid.width() as usize, grid.height() as usize);
        let pw = w + 2;
        let mut blocked = vec![true; pw * (h + 2)];
        for y in 0..h {
            for x in 0..w {
                blocked[(y + 1) * pw + x + 1] = grid.is_obstacle(x as i64, y as i64);
            }
        }
        Self { pw, w, h, blocked }
    }

    /// The padded index of a free map cell, if `p` lies in one.
    fn cell_of(&self, p: Point) -> Option<usize> {
        let (x, y) = p.cell();
        let inside = x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h;
        let i = inside.then(|| (y as usize + 1) * self.pw + x as usize + 1)?;
        (!self.blocked[i]).then_some(i)
    }

    fn centre(&self, i: usize) -> Point {
        Point::new((i % self.pw) as f64 - 0.5, (i / self.pw) as f64 - 0.5)
    }

    /// A padded field as a row-major map field.
    fn unpad(&self, field: &[f64]) -> Vec<f64> {
        (0..self.h).flat_map(|y| field[(y + 1) * self.pw + 1..][..self.w].iter().copied()).collect()
    }
}

/// One fast-marching front: tentative and final distances from a source.
struct Front {
    dist: Vec<f64>,
    known: Vec<bool>,
    heap: BinaryHeap<Open>,
}

impl Front {
    /// The source cell and its free 4-neighbours start from their exact straight-line distance.
    fn new(map: &Padded, source: Point) -> Self {
        let n = map.blocked.len();
        let mut front = Self { dist: vec![f64::INFINITY; n], known: vec![false; n], heap: BinaryHeap::new() };
        if let Some(s) = map.cell_of(source) {
            for i in [s, s - 1, s + 1, s - map.pw, s + map.pw] {
                if !map.blocked[i] {
                    front.dist[i] = map.centre(i).distance(source);
                    front.heap.push(Open { f: front.dist[i], node: i as u32 });
                }
            }
        }
        front
    }

    /// The smallest tentative distance not yet final (∞ when the front is exhausted).
    fn top(&mut self) -> f64 {
        while let Some(o) = self.heap.peek() {
            let i = o.node as usize;
            if self.known[i] || o.f > self.dist[i] {
                self.heap.pop();
            } else {
                return o.f;
            }
        }
        f64::INFINITY
    }

    /// Makes the nearest tentative cell final and, when `expand(cell, distance)` allows,
    /// updates its neighbours; returns the cell.
    fn step(&mut self, map: &Padded, expand: impl Fn(usize, f64) -> bool) -> Option<usize> {
        self.top();
        let Open { f: d, node } = self.heap.pop()?;
        let i = node as usize;
        self.known[i] = true;
        if !expand(i, d) {
            return Some(i);
        }
        let pw = map.pw as isize;
        for off in [-1, 1, -pw, pw, -pw - 1, pw + 1, pw - 1, -pw + 1] {
            let n = (i as isize + off) as usize;
            if map.blocked[n] || self.known[n] {
                continue;
            }
            let t = self.solve(map, n);
            if t < self.dist[n] {
                self.dist[n] = t;
                self.heap.push(Open { f: t, node: n as u32 });
            }
        }
        Some(i)
    }

    /// The upwind solution of |∇T| = 1 at cell `i` from its final neighbours: the smaller of
    /// the axis stencil's and the diagonal stencil's (spacing √2), which together cut
    /// first-order marching's worst overestimate on an open map from 4.1% (along the diagonals)
    /// to 1.8%. A diagonal neighbour counts only when the step to it does not squeeze between
    /// two obstacle cells, as no path may.
    fn solve(&self, map: &Padded, i: usize) -> f64 {
        let pw = map.pw as isize;
        let at = |dx: isize, dy: isize| {
            let n = (i as isize + dx + dy * pw) as usize;
            let squeezed = dx != 0
                && dy != 0
                && map.blocked[(i as isize + dx) as usize]
                && map.blocked[(i as isize + dy * pw) as usize];
            if self.known[n] && !squeezed { self.dist[n] } else { f64::INFINITY }
        };
        let quadratic = |a: f64, b: f64, step: f64| {
            if !a.is_finite() || !b.is_finite() || (a - b).abs() >= step {
                a.min(b) + step
            } else {
                (a + b + (2.0 * step * step - (a - b) * (a - b)).sqrt()) / 2.0
            }
        };
        let axes = quadratic(at(-1, 0).min(at(1, 0)), at(0, -1).min(at(0, 1)), 1.0);
        let diagonals = quadratic(at(-1, -1).min(at(1, 1)), at(-1, 1).min(at(1, -1)), std::f64::consts::SQRT_2);
        axes.min(diagonals)
    }
}

/// Distances from a point to every free cell's centre through the free space (`f64::INFINITY`
/// for obstacle cells and cells not connected to it), row-major.
pub fn distance_field(grid: &Grid, source: Point) -> Vec<f64> {
    let map = Padded::new(grid);
    let mut front = Front::new(&map, source);
    while front.step(&map, |_, _| true).is_some() {}
    map.unpad(&front.dist)
}

/// A task's near-optimal band at map resolution, and the fields' own optimal cost.
#[derive(Debug, Clone)]
pub struct NearOptimalBand {
    /// Row-major: whether the cell lies on some path of cost ≤ (1 + δ) × `cost`.
    pub cells: Vec<bool>,
    /// min over cells of `d_s + d_g`: the fields' estimate of c* (∞ if start and goal are apart).
    pub cost: f64,
}

impl NearOptimalBand {
    /// The band as a `size × size` region image: a pixel is in when any of its cells is.
    pub fn region(&self, grid: &Grid, size: u32) -> RegionMask {
        RegionMask::from_map_cells(grid.width(), grid.height(), &self.cells, size)
    }
}

/// [`near_optimal_band_within`] for many tasks of one map on the rayon pool, in task order;
/// `upper[i]` (if any) is the cost of a known path of task `i`.
pub fn near_optimal_bands(
    grid: &Grid,
    tasks: &[(Point, Point)],
    upper: &[Option<f64>],
    delta: f64,
) -> Vec<NearOptimalBand> {
    use rayon::prelude::*;
    tasks
        .par_iter()
        .enumerate()
        .map(|(i, &(s, g))| near_optimal_band_within(grid, s, g, delta, upper.get(i).copied().flatten()))
        .collect()
}

/// Fast marching's overestimate is below this share of a distance (1.8% measured on an open
/// map); the pruning bound leaves this much room so no band cell is cut off.
pub(crate) const MARCHING_SLACK: f64 = 0.05;

/// The cells through which a start–goal path costs at most (1 + δ)·c*.
pub fn near_optimal_band(grid: &Grid, start: Point, goal: Point, delta: f64) -> NearOptimalBand {
    near_optimal_band_within(grid, start, goal, delta, None)
}

/// [`near_optimal_band`], given the cost `upper` of some collision-free start–goal path if one
/// is known (ground truth has 50: [`crate::shortcut_cost`] of the shortest). The band's cells
/// are the same either way (tested against two full fields); the bound only saves work. The
/// fields' own cost (`cost`) can differ in its last digits (about 1e-10 relative, on 3 of 600
/// tasks checked at δ = 0.02 and 0.05), since pruning changes which final neighbours a cell's
/// updates see.
///
/// The two fronts march towards each other until they meet, which bounds c* from above; each
/// then goes on only through cells `x` with `d(x) + |x − other end| ≤ (1 + δ)·bound` (with
/// slack for marching's error): no cell beyond can be in the band, since the other field is at
/// least the straight-line distance. On a 201×201 map that leaves a third to a half of the work
/// of two full fields. With `upper`, the fronts prune that way from the first step (marching's
/// c* is within its error of the true one, so `upper` plus the slack bounds it too), and meet
/// inside the ellipse instead of growing two disks of radius c*/2 first.
pub fn near_optimal_band_within(
    grid: &Grid,
    start: Point,
    goal: Point,
    delta: f64,
    upper: Option<f64>,
) -> NearOptimalBand {
    let map = Padded::new(grid);
    let mut from_start = Front::new(&map, start);
    let mut from_goal = Front::new(&map, goal);
    let mut bound = upper.filter(|u| u.is_finite()).map_or(f64::INFINITY, |u| u * (1.0 + MARCHING_SLACK));
    let limit_of = |bound: f64| (1.0 + delta) * bound * (1.0 + MARCHING_SLACK);
    loop {
        let (ts, tg) = (from_start.top(), from_goal.top());
        if ts + tg >= bound || (ts.is_infinite() && tg.is_infinite()) {
            break;
        }
        let limit = limit_of(bound);
        let (this, other, end) =
            if ts <= tg { (&mut from_start, &from_goal, goal) } else { (&mut from_goal, &from_start, start) };
        if let Some(i) = this.step(&map, |i, d| d + map.centre(i).distance(end) <= limit)
            && other.known[i]
        {
            bound = bound.min(this.dist[i] + other.dist[i]);
        }
    }
    let limit = limit_of(bound);
    for (front, end) in [(&mut from_start, goal), (&mut from_goal, start)] {
        while front.step(&map, |i, d| d + map.centre(i).distance(end) <= limit).is_some() {}
    }
    let through: Vec<f64> =
        map.unpad(&from_start.dist).iter().zip(map.unpad(&from_goal.dist)).map(|(a, b)| a + b).collect();
    let cost = through.iter().copied().fold(f64::INFINITY, f64::min);
    let limit = (1.0 + delta) * cost;
    NearOptimalBand { cells: through.iter().map(|&t| t.is_finite() && t <= limit).collect(), cost }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CollisionChecker, optimal_path};
    use lodestar_world::rng::stream;
    use lodestar_world::{MapFamily, TaskOptions, sample_tasks};

    #[test]
    fn on_an_open_map_the_field_is_nearly_euclidean() {
        let g = Grid::new(201, 201);
        let s = Point::new(10.5, 20.5);
        let d = distance_field(&g, s);
        let mut worst = 0.0f64;
        for y in (0..201).step_by(7) {
            for x in (0..201).step_by(7) {
                let c = Point::new(x as f64 + 0.5, y as f64 + 0.5);
                let exact = c.distance(s);
                if exact > 20.0 {
                    worst = worst.max(d[y * 201 + x] / exact - 1.0);
                }
            }
        }
        assert!(worst < 0.02, "marching overestimates by {worst}");
    }

    /// The band from two complete fields, as the first version computed it.
    fn full_band(grid: &Grid, start: Point, goal: Point, delta: f64) -> Vec<bool> {
        let (a, b) = (distance_field(grid, start), distance_field(grid, goal));
        let through: Vec<f64> = a.iter().zip(&b).map(|(a, b)| a + b).collect();
        let cost = through.iter().copied().fold(f64::INFINITY, f64::min);
        through.iter().map(|&t| t.is_finite() && t <= (1.0 + delta) * cost).collect()
    }

    #[test]
    fn the_pruned_band_equals_the_band_of_two_full_fields_with_or_without_a_known_path() {
        for family in MapFamily::ALL {
            let grid = family.generate(201, 201, &mut stream(32, &[family as u64]));
            let checker = CollisionChecker::new(&grid);
            let opts = TaskOptions { min_tasks: 4, max_tasks: 4, ..TaskOptions::default() };
            for t in sample_tasks(&grid, &opts, &mut stream(32, &[family as u64, 1])).unwrap() {
                // A known path as tight as the optimum itself (the hardest case for the pruning:
                // marching's own c* lies above it) and a loose one.
                let exact = optimal_path(&checker, t.start, t.goal).unwrap().unwrap().cost;
                for delta in [0.01, 0.02, 0.05, 0.2] {
                    let full = full_band(&grid, t.start, t.goal, delta);
                    for upper in [None, Some(exact), Some(1.5 * exact)] {
                        let pruned = near_optimal_band_within(&grid, t.start, t.goal, delta, upper);
                        let differ = pruned.cells.iter().zip(&full).filter(|(a, b)| a != b).count();
                        assert_eq!(differ, 0, "{family}, δ = {delta}, known path {upper:?}: {differ} cells differ");
                    }
                }
            }
        }
    }

    #[test]
    fn apart_start_and_goal_give_an_empty_band() {
        let mut grid = Grid::new(40, 40);
        for y in 0..40 {
            grid.set(20, y, true);
        }
        let band = near_optimal_band(&grid, Point::new(5.5, 5.5), Point::new(35.5, 5.5), 0.05);
        assert!(band.cost.is_infinite());
        assert!(band.cells.iter().all(|b| !b));
    }

    #[test]
    fn the_band_follows_the_exact_optimum_on_every_family() {
        let mut errors = Vec::new();
        for family in MapFamily::ALL {
            let grid = family.generate(201, 201, &mut stream(31, &[family as u64]));
            let checker = CollisionChecker::new(&grid);
            let opts = TaskOptions { min_tasks: 4, max_tasks: 4, ..TaskOptions::default() };
            for t in sample_tasks(&grid, &opts, &mut stream(31, &[family as u64, 1])).unwrap() {
                let exact = optimal_path(&checker, t.start, t.goal).unwrap().unwrap();
                let band = near_optimal_band(&grid, t.start, t.goal, 0.05);
                errors.push(band.cost / exact.cost - 1.0);
                // The exact optimal path's cells are (nearly all) in the band.
                let (mut on, mut total) = (0, 0);
                for w in exact.path.windows(2) {
                    let n = (w[0].distance(w[1]) * 2.0).ceil() as usize;
                    for k in 0..=n {
                        let p = Point::new(
                            w[0].x + (w[1].x - w[0].x) * k as f64 / n as f64,
                            w[0].y + (w[1].y - w[0].y) * k as f64 / n as f64,
                        );
                        let (x, y) = p.cell();
                        if x >= 0
                            && y >= 0
                            && (x as u32) < grid.width()
                            && (y as u32) < grid.height()
                            && !grid.is_obstacle(x, y)
                        {
                            total += 1;
                            on += band.cells[y as usize * 201 + x as usize] as usize;
                        }
                    }
                }
                assert!(on as f64 >= 0.95 * total as f64, "{family}: {on}/{total} optimal-path cells in the band");
                let share = band.cells.iter().filter(|b| **b).count() as f64 / grid.free_cell_count() as f64;
                assert!(share < 0.6, "{family}: the band covers {share} of the free space");
            }
        }
        let worst = errors.iter().copied().fold(0.0f64, |a, e| a.max(e.abs()));
        let mean = errors.iter().sum::<f64>() / errors.len() as f64;
        eprintln!("fields' c* against the exact optimum, 20 tasks: mean {mean:+.4}, worst {worst:.4}");
        // Measured: fast marching's c* is within this of the exact optimum on every family.
        assert!(worst < 0.03, "worst relative error of the fields' c*: {worst} ({errors:?})");
    }
}

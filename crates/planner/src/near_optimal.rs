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

/// Distances from a point to every free cell's centre through the free space (`f64::INFINITY`
/// for obstacle cells and cells not connected to it), row-major.
pub fn distance_field(grid: &Grid, source: Point) -> Vec<f64> {
    let (w, h) = (grid.width() as usize, grid.height() as usize);
    let mut dist = vec![f64::INFINITY; w * h];
    let mut known = vec![false; w * h];
    let mut heap = BinaryHeap::new();
    let (sx, sy) = source.cell();
    if sx < 0 || sy < 0 || sx as usize >= w || sy as usize >= h || grid.is_obstacle(sx, sy) {
        return dist;
    }
    let centre = |i: usize| Point::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
    // The source cell and its free 4-neighbours start from their exact straight-line distance.
    let s = sy as usize * w + sx as usize;
    let mut seed = |i: usize, heap: &mut BinaryHeap<Open>| {
        dist[i] = centre(i).distance(source);
        heap.push(Open { f: dist[i], node: i as u32 });
    };
    seed(s, &mut heap);
    for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
        let (x, y) = (sx + dx, sy + dy);
        if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h && !grid.is_obstacle(x, y) {
            seed(y as usize * w + x as usize, &mut heap);
        }
    }
    while let Some(Open { f: d, node: i }) = heap.pop() {
        let i = i as usize;
        if known[i] || d > dist[i] {
            continue;
        }
        known[i] = true;
        let (x, y) = ((i % w) as i64, (i / w) as i64);
        for (dx, dy) in NEIGHBOURS {
            let (nx, ny) = (x + dx, y + dy);
            if nx < 0 || ny < 0 || nx as usize >= w || ny as usize >= h || grid.is_obstacle(nx, ny) {
                continue;
            }
            let n = ny as usize * w + nx as usize;
            if known[n] {
                continue;
            }
            let t = solve(grid, &dist, &known, w, h, nx as usize, ny as usize);
            if t < dist[n] {
                dist[n] = t;
                heap.push(Open { f: t, node: n as u32 });
            }
        }
    }
    dist
}

const NEIGHBOURS: [(i64, i64); 8] = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, 1), (-1, 1), (1, -1)];

/// The upwind solution of |∇T| = 1 at (x, y) from its known neighbours: the smaller of the
/// axis stencil's and the diagonal stencil's (spacing √2), which together cut first-order
/// marching's worst overestimate on an open map from 4.1% (along the diagonals) to 1.8%. A diagonal
/// neighbour counts only when the step to it does not squeeze between two obstacle cells, as no
/// path may.
fn solve(grid: &Grid, dist: &[f64], known: &[bool], w: usize, h: usize, x: usize, y: usize) -> f64 {
    let at = |dx: i64, dy: i64| {
        let (nx, ny) = (x as i64 + dx, y as i64 + dy);
        if nx < 0 || ny < 0 || nx as usize >= w || ny as usize >= h {
            return f64::INFINITY;
        }
        let i = ny as usize * w + nx as usize;
        let squeezed = dx != 0 && dy != 0 && grid.is_obstacle(nx, y as i64) && grid.is_obstacle(x as i64, ny);
        if known[i] && !squeezed { dist[i] } else { f64::INFINITY }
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
        let (w, h) = (grid.width() as u64, grid.height() as u64);
        let s = size as u64;
        let mut bits = vec![false; (s * s) as usize];
        for (i, _) in self.cells.iter().enumerate().filter(|(_, b)| **b) {
            let (x, y) = (i as u64 % w, i as u64 / w);
            bits[((y * s / h) * s + x * s / w) as usize] = true;
        }
        RegionMask::from_bits(size, bits).expect("size² bits")
    }
}

/// The cells through which a start–goal path costs at most (1 + δ)·c*.
pub fn near_optimal_band(grid: &Grid, start: Point, goal: Point, delta: f64) -> NearOptimalBand {
    let from_start = distance_field(grid, start);
    let from_goal = distance_field(grid, goal);
    let through: Vec<f64> = from_start.iter().zip(&from_goal).map(|(a, b)| a + b).collect();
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

//! Where RRT* samples come from: the map, a region of cells, and Informed RRT*'s ellipse
//! (Gammell, Srinivasa, Barfoot 2014), alone or intersected with a region.
//!
//! Every draw is O(1) expected: the ellipse is sampled directly (a point of the unit disk,
//! stretched and rotated), and a region's cells are kept sorted by a lower bound of their
//! `|x − s| + |x − g|`, so the cells that can meet the ellipse of cost `c` are a prefix found by
//! one binary search per improvement, not a scan per draw.

use lodestar_world::Point;
use rand::Rng;
use std::f64::consts::{PI, SQRT_2};

/// The OMPL rule for the default edge length (`range`): a fifth of the space's maximum extent,
/// which for a box is its diagonal (56.85 cells on a 201×201 map).
pub fn default_range(width: u32, height: u32) -> f64 {
    0.2 * (width as f64).hypot(height as f64)
}

/// A region to sample from: free cells at map resolution (`y * width + x`), sorted for
/// informed sampling around one start and goal.
#[derive(Debug, Clone)]
pub struct RegionCells {
    width: u32,
    start: Point,
    goal: Point,
    cells: Vec<u32>,
    /// `keys[i]` ≤ `|x − s| + |x − g|` for every point `x` of `cells[i]`; ascending.
    keys: Vec<f64>,
}

impl RegionCells {
    /// Sorts `cells` (indices `y * width + x`) by how short a start–goal path through them can
    /// be. Ties keep index order, so the layout (and every draw) is deterministic.
    pub fn new(cells: Vec<u32>, width: u32, start: Point, goal: Point) -> Self {
        let key = |c: u32| {
            let centre = Point::new((c % width) as f64 + 0.5, (c / width) as f64 + 0.5);
            // Each distance moves by at most half the cell's diagonal inside the cell.
            centre.distance(start) + centre.distance(goal) - SQRT_2
        };
        let mut keyed: Vec<(f64, u32)> = cells.into_iter().map(|c| (key(c), c)).collect();
        // (key, cell) is a total order, so the unstable sort gives the stable one's layout,
        // sooner: on a full-size MovingAI map this sort is most of a prediction's post-processing.
        keyed.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let (keys, cells) = keyed.into_iter().unzip();
        Self { width, start, goal, cells, keys }
    }

    pub fn len(&self) -> usize {
        self.cells.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// The cells, nearest to the start–goal segment first.
    pub fn cells(&self) -> &[u32] {
        &self.cells
    }

    /// The start and goal the cells were sorted for.
    pub fn focus(&self) -> (Point, Point) {
        (self.start, self.goal)
    }

    /// How many leading cells can hold a point of the ellipse of cost `cost`.
    pub fn prefix_within(&self, cost: f64) -> usize {
        self.keys.partition_point(|&k| k <= cost)
    }

    /// A uniform point inside one of the first `prefix` cells.
    fn point_in(&self, prefix: usize, rng: &mut impl Rng) -> Point {
        let c = self.cells[rng.random_range(0..prefix)];
        Point::new((c % self.width) as f64 + rng.random::<f64>(), (c / self.width) as f64 + rng.random::<f64>())
    }

    /// A uniform point of the whole region.
    pub fn draw(&self, rng: &mut impl Rng) -> Point {
        self.point_in(self.cells.len(), rng)
    }
}

/// The informed set of a solution of cost `c`: `{x : |x − s| + |x − g| ≤ c}`.
#[derive(Debug, Clone, Copy)]
pub struct Ellipse {
    start: Point,
    goal: Point,
    cost: f64,
    centre: Point,
    cos: f64,
    sin: f64,
    semi_major: f64,
    semi_minor: f64,
}

impl Ellipse {
    pub fn new(start: Point, goal: Point, cost: f64) -> Self {
        let c_min = start.distance(goal);
        let cost = cost.max(c_min);
        let (dx, dy) = (goal.x - start.x, goal.y - start.y);
        let (cos, sin) = if c_min > 0.0 { (dx / c_min, dy / c_min) } else { (1.0, 0.0) };
        Self {
            start,
            goal,
            cost,
            centre: Point::new((start.x + goal.x) / 2.0, (start.y + goal.y) / 2.0),
            cos,
            sin,
            semi_major: cost / 2.0,
            semi_minor: (cost * cost - c_min * c_min).max(0.0).sqrt() / 2.0,
        }
    }

    pub fn cost(&self) -> f64 {
        self.cost
    }

    pub fn area(&self) -> f64 {
        PI * self.semi_major * self.semi_minor
    }

    /// Membership, with 1e-9 of slack: a degenerate ellipse (a straight optimal path) is a
    /// segment whose own points would otherwise fail by rounding.
    pub fn contains(&self, p: Point) -> bool {
        p.distance(self.start) + p.distance(self.goal) <= self.cost + 1e-9
    }

    /// A uniform point of the ellipse (not clipped to any map).
    pub fn draw(&self, rng: &mut impl Rng) -> Point {
        let r = rng.random::<f64>().sqrt();
        let theta = 2.0 * PI * rng.random::<f64>();
        let (u, v) = (self.semi_major * r * theta.cos(), self.semi_minor * r * theta.sin());
        Point::new(self.centre.x + u * self.cos - v * self.sin, self.centre.y + u * self.sin + v * self.cos)
    }
}

/// Draws of a uniform point of `ellipse ∩ [0, w) × [0, h)`: directly from the ellipse while it is
/// smaller than the map, by rejection from the map once it is larger (OMPL's choice too). After
/// 64 rejections (an ellipse that barely meets the map) the last map point is returned.
pub fn draw_informed(ellipse: &Ellipse, width: f64, height: f64, rng: &mut impl Rng) -> Point {
    let on_map = |p: Point| p.x >= 0.0 && p.y >= 0.0 && p.x < width && p.y < height;
    let from_ellipse = ellipse.area() < width * height;
    let mut last = Point::new(rng.random::<f64>() * width, rng.random::<f64>() * height);
    for _ in 0..64 {
        if from_ellipse {
            let p = ellipse.draw(rng);
            if on_map(p) {
                return p;
            }
        } else {
            if ellipse.contains(last) {
                return last;
            }
            last = Point::new(rng.random::<f64>() * width, rng.random::<f64>() * height);
        }
    }
    last
}

/// Heuristic Informed RRT*'s draw: a region point inside the ellipse (the first `prefix` cells
/// can hold one), or, after 8 misses or with no such cell, a point of the ellipse itself.
pub fn draw_region_informed(
    region: &RegionCells,
    prefix: usize,
    ellipse: &Ellipse,
    width: f64,
    height: f64,
    rng: &mut impl Rng,
) -> Point {
    if prefix > 0 {
        for _ in 0..8 {
            let p = region.point_in(prefix, rng);
            if ellipse.contains(p) {
                return p;
            }
        }
    }
    draw_informed(ellipse, width, height, rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lodestar_world::rng::stream;

    #[test]
    fn ellipse_draws_are_inside_and_fill_it() {
        let (s, g) = (Point::new(20.0, 30.0), Point::new(150.0, 90.0));
        let e = Ellipse::new(s, g, 1.1 * s.distance(g));
        let mut rng = stream(1, &[]);
        let mut sides = [0usize; 4];
        for _ in 0..20_000 {
            let p = e.draw(&mut rng);
            assert!(p.distance(s) + p.distance(g) <= e.cost() + 1e-9, "{p:?} outside");
            // Quadrants around the centre, in the ellipse's own frame: a uniform draw fills each.
            let (dx, dy) = (p.x - 85.0, p.y - 60.0);
            let (u, v) = (dx * e.cos + dy * e.sin, -dx * e.sin + dy * e.cos);
            sides[(u > 0.0) as usize * 2 + (v > 0.0) as usize] += 1;
        }
        for n in sides {
            assert!((4_500..5_500).contains(&n), "quadrant counts {sides:?}");
        }
    }

    #[test]
    fn informed_draws_stay_on_the_map_even_when_the_ellipse_is_larger() {
        let (s, g) = (Point::new(2.0, 2.0), Point::new(60.0, 5.0));
        let mut rng = stream(2, &[]);
        for cost in [60.0, 80.0, 500.0] {
            let e = Ellipse::new(s, g, cost);
            for _ in 0..2000 {
                let p = draw_informed(&e, 64.0, 64.0, &mut rng);
                assert!(p.x >= 0.0 && p.y >= 0.0 && p.x < 64.0 && p.y < 64.0);
                assert!(e.contains(p), "{p:?} outside the ellipse of cost {cost}");
            }
        }
    }

    #[test]
    fn the_region_prefix_holds_every_cell_that_meets_the_ellipse() {
        let width = 50;
        let cells: Vec<u32> = (0..width * 40).collect();
        let (s, g) = (Point::new(5.5, 5.5), Point::new(44.5, 30.5));
        let region = RegionCells::new(cells, width, s, g);
        for cost in [s.distance(g), 50.0, 60.0, 80.0] {
            let e = Ellipse::new(s, g, cost);
            let prefix = region.prefix_within(e.cost());
            for (i, &c) in region.cells().iter().enumerate().skip(prefix) {
                // A cell past the prefix has no corner or centre inside the ellipse.
                let (x, y) = ((c % width) as f64, (c / width) as f64);
                for p in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.5, 0.5)] {
                    assert!(!e.contains(Point::new(x + p.0, y + p.1)), "cell {i} ({x}, {y}) meets the ellipse");
                }
            }
            let mut rng = stream(3, &[]);
            for _ in 0..500 {
                assert!(e.contains(draw_region_informed(&region, prefix, &e, 50.0, 40.0, &mut rng)));
            }
        }
    }

    #[test]
    fn a_region_outside_the_ellipse_falls_back_to_the_ellipse() {
        let width = 100;
        // One far corner cell only.
        let region = RegionCells::new(vec![99 * width + 99], width, Point::new(10.5, 10.5), Point::new(30.5, 10.5));
        let e = Ellipse::new(Point::new(10.5, 10.5), Point::new(30.5, 10.5), 22.0);
        let prefix = region.prefix_within(e.cost());
        assert_eq!(prefix, 0);
        let mut rng = stream(4, &[]);
        for _ in 0..200 {
            assert!(e.contains(draw_region_informed(&region, prefix, &e, 100.0, 100.0, &mut rng)));
        }
    }

    #[test]
    fn the_default_range_is_ompls() {
        assert!((default_range(201, 201) - 56.85).abs() < 0.01);
    }
}

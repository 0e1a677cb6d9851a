//! Footprint collision checking for a car, at a pose and along a curve.
//!
//! A pose is checked exactly: the rectangle is rasterised row by row (its x-extent in each strip
//! of cells) and each row's cells are summed in O(1) from per-row prefix sums; a clearance map
//! (Euclidean distance from each cell to the nearest obstacle) answers most poses with one
//! lookup. A motion is checked conservatively: poses every `resolution` along it, each with the
//! rectangle grown by how far any footprint point can move in half that distance
//! (`resolution / 2 · (1 + outer_radius / turning_radius)`), so the union of the grown rectangles
//! covers the whole swept area. A motion it accepts never overlaps an obstacle cell.

use super::robot::{Car, RobotError};
use super::steer::{LocalPose, Motion, SteerPath, Turn};
use lodestar_world::{Grid, Point, Pose};

/// A lattice search's motion (one arc or line of a fixed signed length) with its poses known
/// relative to its start: its end and the poses [`FootprintChecker::path_free`] checks, in that
/// order. Placing them at a start takes one sine and cosine, where the motion's own
/// [`SteerPath::pose_at`] takes a few per pose; the poses are bit for bit the same.
#[derive(Debug, Clone)]
pub struct Primitive {
    turn: Turn,
    length: f64,
    radius: f64,
    end: LocalPose,
    checks: Vec<LocalPose>,
}

impl Primitive {
    /// The motion `SteerPath::single(_, checker's radius, turn, length)`, checked at the
    /// checker's resolution.
    pub fn new(checker: &FootprintChecker, turn: Turn, length: f64) -> Self {
        let radius = checker.car.turning_radius;
        let path = SteerPath::single(Pose::new(0.0, 0.0, 0.0), radius, turn, length);
        // As path_prefix_free walks it: the end first, then from the start.
        let l = path.length();
        let n = (l / checker.resolution).ceil().max(1.0) as usize;
        let checks =
            std::iter::once(path.local_at(l)).chain((0..n).map(|i| path.local_at(l * i as f64 / n as f64))).collect();
        Self { turn, length, radius, end: path.local_at(path.length()), checks }
    }

    /// A lattice search's motions from any pose: left, straight and right arcs of signed length
    /// `step`, forward and (for Reeds–Shepp) reverse, in that order.
    pub fn lattice(checker: &FootprintChecker, step: f64) -> Vec<Primitive> {
        let directions: &[f64] = match checker.car.motion {
            Motion::Dubins => &[1.0],
            Motion::ReedsShepp => &[1.0, -1.0],
        };
        directions
            .iter()
            .flat_map(|&dir| [Turn::Left, Turn::Straight, Turn::Right].map(|turn| (dir, turn)))
            .map(|(dir, turn)| Primitive::new(checker, turn, dir * step))
            .collect()
    }

    /// Where the motion from `start` ends ([`SteerPath::end`]); `turned` is
    /// `start.theta.sin_cos()`, computed once for all the primitives from a start.
    #[inline]
    pub fn end_from(&self, start: Pose, turned: (f64, f64)) -> Pose {
        self.end.place_turned(start, turned)
    }

    /// The motion from `start`.
    pub fn motion_from(&self, start: Pose) -> SteerPath {
        SteerPath::single(start, self.radius, self.turn, self.length)
    }
}

/// Checks a car's footprint against a grid.
#[derive(Debug, Clone)]
pub struct FootprintChecker {
    car: Car,
    width: u32,
    height: u32,
    /// `row_prefix[y * (width + 1) + x]`: obstacle cells in row y left of column x.
    row_prefix: Vec<u32>,
    /// Distance between each cell's centre and the nearest obstacle cell's centre (the map's
    /// outside counts as obstacle), row-major.
    clearance: Vec<f32>,
    free_cells: u64,
    resolution: f64,
    margin: f64,
    /// A pose whose cell has at least this clearance is free with the grown rectangle.
    free_clearance: f64,
}

/// The default spacing of checked poses along a motion, in cells (OMPL's usual 0.5 cells).
pub const MOTION_RESOLUTION: f64 = 0.5;

impl FootprintChecker {
    /// A checker for `car` on `grid`, checking motions every `resolution` cells.
    pub fn new(grid: &Grid, car: Car, resolution: f64) -> Result<Self, RobotError> {
        car.validate_for(grid.width(), grid.height())?;
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(RobotError::NotPositive { field: "resolution", value: resolution });
        }
        let (w, h) = (grid.width() as usize, grid.height() as usize);
        let mut row_prefix = vec![0u32; (w + 1) * h];
        for y in 0..h {
            for x in 0..w {
                row_prefix[y * (w + 1) + x + 1] =
                    row_prefix[y * (w + 1) + x] + grid.is_obstacle(x as i64, y as i64) as u32;
            }
        }
        let margin = resolution / 2.0 * (1.0 + car.outer_radius() / car.turning_radius);
        // A point in a cell is within √2/2 of its centre, and an obstacle cell's points within √2/2
        // of its centre: clearance − √2 bounds the distance from the pose to any obstacle point.
        let free_clearance = car.outer_radius() + margin + std::f64::consts::SQRT_2;
        Ok(Self {
            car,
            width: grid.width(),
            height: grid.height(),
            row_prefix,
            clearance: clearance_map(grid),
            free_cells: grid.free_cell_count() as u64,
            resolution,
            margin,
            free_clearance,
        })
    }

    pub fn car(&self) -> &Car {
        &self.car
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// Free cells of the map: its free area in cells².
    pub fn free_cells(&self) -> u64 {
        self.free_cells
    }

    /// How much each checked pose's rectangle is grown along a motion.
    pub fn margin(&self) -> f64 {
        self.margin
    }

    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// The clearance of the cell holding `p` (0 off the map).
    #[inline]
    pub fn clearance_at(&self, p: Point) -> f64 {
        if p.x < 0.0 || p.y < 0.0 || p.x >= self.width as f64 || p.y >= self.height as f64 {
            return 0.0;
        }
        self.clearance[p.y as usize * self.width as usize + p.x as usize] as f64
    }

    /// Whether the footprint at `pose`, exactly, stays on the map and off every obstacle cell.
    pub fn pose_free(&self, pose: Pose) -> bool {
        self.rectangle_free(pose, 0.0)
    }

    /// Whether a motion may start or end at `pose`: its grown rectangle is free.
    #[inline]
    pub fn pose_free_grown(&self, pose: Pose) -> bool {
        if self.clearance_at(pose.point()) > self.free_clearance {
            return true;
        }
        self.rectangle_free(pose, self.margin)
    }

    /// Whether the whole motion along `path` is free (conservatively).
    pub fn path_free(&self, path: &SteerPath) -> bool {
        self.path_prefix_free(path, path.length())
    }

    /// Whether `primitive` is free from `start` (`turned`: `start.theta.sin_cos()`):
    /// [`FootprintChecker::path_free`] of its motion there, with the same poses in the same order.
    pub fn primitive_free(&self, start: Pose, turned: (f64, f64), primitive: &Primitive) -> bool {
        primitive.checks.iter().all(|local| self.pose_free_grown(local.place_turned(start, turned)))
    }

    /// Whether the motion along the first `length` of `path` is free (conservatively).
    pub fn path_prefix_free(&self, path: &SteerPath, length: f64) -> bool {
        let n = (length / self.resolution).ceil().max(1.0) as usize;
        // Ends first, then the middle: a blocked motion is usually blocked at its far end.
        if !self.pose_free_grown(path.pose_at(length)) {
            return false;
        }
        (0..n).all(|i| self.pose_free_grown(path.pose_at(length * i as f64 / n as f64)))
    }

    /// Whether the rectangle grown by `margin` at `pose` is free, by rows of cells.
    fn rectangle_free(&self, pose: Pose, margin: f64) -> bool {
        let corners = self.car.corners(pose, margin);
        let (w, h) = (self.width as f64, self.height as f64);
        if corners.iter().any(|c| c.x < 0.0 || c.y < 0.0 || c.x > w || c.y > h) {
            return false;
        }
        let stride = self.width as usize + 1;
        self.rows(&corners).all(|(row, c0, c1)| {
            let base = row * stride;
            self.row_prefix[base + c1] == self.row_prefix[base + c0]
        })
    }

    /// Calls `cell(x, y)` for every map cell the footprint at `pose` overlaps (the cells
    /// [`FootprintChecker::pose_free`] checks), clipped to the map.
    pub fn for_each_cell(&self, pose: Pose, mut cell: impl FnMut(u32, u32)) {
        let corners = self.car.corners(pose, 0.0);
        for (row, c0, c1) in self.rows(&corners) {
            for x in c0..c1.min(self.width as usize) {
                cell(x as u32, row as u32);
            }
        }
    }

    /// The rows of cells a convex quadrilateral overlaps, each as `(row, first column, end
    /// column)`, the rows clipped to the map (the columns are where the quadrilateral is on it).
    fn rows(&self, corners: &[Point; 4]) -> impl Iterator<Item = (usize, usize, usize)> + '_ {
        let ymin = corners.iter().map(|c| c.y).fold(f64::INFINITY, f64::min);
        let ymax = corners.iter().map(|c| c.y).fold(f64::NEG_INFINITY, f64::max);
        let (row0, row1) = (ymin.floor() as i64, (ymax.ceil() as i64 - 1).min(self.height as i64 - 1));
        let corners = *corners;
        (row0.max(0)..=row1).filter_map(move |row| {
            let (y0, y1) = (row as f64, row as f64 + 1.0);
            let (xlo, xhi) = strip_extent(&corners, y0, y1)?;
            let c0 = (xlo.floor() as i64).max(0) as usize;
            // A rectangle that ends exactly on a cell's left edge does not overlap that cell.
            let c1 = ((xhi.ceil() as i64).min(self.width as i64)).max(c0 as i64 + 1) as usize;
            Some((row as usize, c0, c1))
        })
    }
}

/// The x-extent of a convex polygon within the strip `y0 ≤ y ≤ y1`, if it meets the strip.
#[inline]
fn strip_extent(poly: &[Point; 4], y0: f64, y1: f64) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..4 {
        let (a, b) = (poly[i], poly[(i + 1) % 4]);
        let (ya, yb) = (a.y.min(b.y), a.y.max(b.y));
        if yb < y0 || ya > y1 {
            continue;
        }
        if b.y == a.y {
            lo = lo.min(a.x.min(b.x));
            hi = hi.max(a.x.max(b.x));
            continue;
        }
        // Clip the edge to the strip and take the clipped ends' x.
        for y in [ya.max(y0), yb.min(y1)] {
            let x = a.x + (b.x - a.x) * (y - a.y) / (b.y - a.y);
            lo = lo.min(x);
            hi = hi.max(x);
        }
    }
    (lo <= hi).then_some((lo, hi))
}

/// Euclidean distance from each cell's centre to the nearest obstacle cell's centre, counting the
/// ring of cells around the map as obstacles (Felzenszwalb and Huttenlocher's exact transform).
fn clearance_map(grid: &Grid) -> Vec<f32> {
    let (w, h) = (grid.width() as usize + 2, grid.height() as usize + 2);
    const INF: f64 = 1e20;
    let mut f = vec![0.0f64; w * h];
    for y in 0..h {
        for x in 0..w {
            let inside = x >= 1 && y >= 1 && x < w - 1 && y < h - 1;
            let free = inside && !grid.is_obstacle(x as i64 - 1, y as i64 - 1);
            f[y * w + x] = if free { INF } else { 0.0 };
        }
    }
    let mut line = vec![0.0; w.max(h)];
    let mut out = vec![0.0; w.max(h)];
    for x in 0..w {
        for y in 0..h {
            line[y] = f[y * w + x];
        }
        edt_1d(&line[..h], &mut out[..h]);
        for y in 0..h {
            f[y * w + x] = out[y];
        }
    }
    for y in 0..h {
        line[..w].copy_from_slice(&f[y * w..(y + 1) * w]);
        edt_1d(&line[..w], &mut out[..w]);
        f[y * w..(y + 1) * w].copy_from_slice(&out[..w]);
    }
    let (gw, gh) = (grid.width() as usize, grid.height() as usize);
    (0..gh).flat_map(|y| (0..gw).map(move |x| (y, x))).map(|(y, x)| f[(y + 1) * w + x + 1].sqrt() as f32).collect()
}

/// The 1-D squared distance transform of `f` (lower envelope of parabolas).
fn edt_1d(f: &[f64], d: &mut [f64]) {
    let n = f.len();
    let mut v = vec![0usize; n];
    let mut z = vec![0.0f64; n + 1];
    let mut k = 0usize;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q as f64 - p as f64));
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0: the new parabola replaces the first.
                v[0] = q;
                z[0] = f64::NEG_INFINITY;
                z[1] = f64::INFINITY;
                break;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
            break;
        }
    }
    k = 0;
    for (q, out) in d.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        *out = (q as f64 - p as f64).powi(2) + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clearance_is_the_distance_to_the_nearest_obstacle() {
        let mut grid = Grid::new(9, 9);
        grid.set(4, 4, true);
        let c = clearance_map(&grid);
        assert_eq!(c[4 * 9 + 4], 0.0);
        assert_eq!(c[4 * 9 + 2], 2.0);
        // Cell (0, 0) is one cell from the outside ring.
        assert_eq!(c[0], 1.0);
        assert!((c[2 * 9 + 2] - 8f32.sqrt()).abs() < 1e-6 || c[2 * 9 + 2] == 3.0);
    }

    #[test]
    fn a_rectangle_touching_an_obstacle_edge_is_free_and_one_overlapping_is_not() {
        let mut grid = Grid::new(20, 20);
        grid.set(12, 10, true);
        let checker = FootprintChecker::new(&grid, Car::default(), 0.5).unwrap();
        // Centred at (10, 10.5), heading +x: spans x ∈ [8, 12], touching cell 12's left edge.
        assert!(checker.pose_free(Pose::new(10.0, 10.5, 0.0)));
        assert!(!checker.pose_free(Pose::new(10.01, 10.5, 0.0)));
        // Turned 90°, it spans y ∈ [8.5, 12.5] and x ∈ [9, 11]: free.
        assert!(checker.pose_free(Pose::new(10.0, 10.5, std::f64::consts::FRAC_PI_2)));
        // Off the map is blocked.
        assert!(!checker.pose_free(Pose::new(1.0, 10.0, 0.0)));
    }
}

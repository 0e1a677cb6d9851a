//! Points and the exact cell traversal of a segment.

use serde::{Deserialize, Serialize};
use std::cmp::Ordering;

/// A continuous point in cell units: `(x, y)` lies in cell `(floor x, floor y)`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
}

impl Point {
    pub const fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }

    #[inline]
    pub fn distance(self, other: Point) -> f64 {
        self.distance_squared(other).sqrt()
    }

    #[inline]
    pub fn distance_squared(self, other: Point) -> f64 {
        let (dx, dy) = (self.x - other.x, self.y - other.y);
        dx * dx + dy * dy
    }

    /// The cell holding the point.
    #[inline]
    pub fn cell(self) -> (i64, i64) {
        (self.x.floor() as i64, self.y.floor() as i64)
    }

    /// The same point with both coordinates multiplied by `s`.
    pub fn scaled(self, sx: f64, sy: f64) -> Self {
        Self::new(self.x * sx, self.y * sy)
    }
}

/// A pose `(x, y, θ)`: a point in cell units and a heading in radians, counter-clockwise from +x
/// (the map's column direction), normalised to (−π, π].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose {
    /// A pose with its heading normalised to (−π, π].
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta: normalize_angle(theta) }
    }

    pub fn point(self) -> Point {
        Point::new(self.x, self.y)
    }

    /// Parses `x,y,θ` (θ in radians), as the CLI takes a pose; `None` unless three finite numbers.
    pub fn parse(text: &str) -> Option<Self> {
        let v: Vec<f64> = text.split(',').map(|t| t.trim().parse::<f64>()).collect::<Result<_, _>>().ok()?;
        match v[..] {
            [x, y, theta] if v.iter().all(|c| c.is_finite()) => Some(Self::new(x, y, theta)),
            _ => None,
        }
    }
}

impl std::fmt::Display for Pose {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{},{},{}", self.x, self.y, self.theta)
    }
}

/// An angle in (−π, π].
#[inline]
pub fn normalize_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut v = a % TAU;
    if v <= -PI {
        v += TAU;
    } else if v > PI {
        v -= TAU;
    }
    v
}

/// Total length of a polyline.
pub fn polyline_length(points: &[Point]) -> f64 {
    points.windows(2).map(|w| w[0].distance(w[1])).sum()
}

/// Calls `visit(x, y)` for every cell whose open interior the segment `a`–`b` passes through,
/// column by column, and stops early when `visit` returns `false` (the result is then `false`).
///
/// This is exact, not sampled: every crossed cell is visited and no cell the segment merely
/// touches at an edge or corner is. The comparisons against cell boundaries are written as signs
/// of products of the inputs, so they are exact for inputs on the grid's lattice (cell corners,
/// cell centres) and for every input with few mantissa bits. A segment of zero length visits the
/// cell that holds it. A segment that lies on a grid line visits nothing; callers that care about
/// grid lines and corners (collision checking does) handle them with [`lattice_contacts`].
pub fn for_each_crossed_cell(a: Point, b: Point, mut visit: impl FnMut(i64, i64) -> bool) -> bool {
    let (a, b) = if a.x <= b.x { (a, b) } else { (b, a) };
    if a == b {
        let (cx, cy) = a.cell();
        let on_line = a.x == a.x.floor() || a.y == a.y.floor();
        return on_line || visit(cx, cy);
    }
    let dx = b.x - a.x;
    let dy = b.y - a.y;
    if dx == 0.0 {
        // Vertical: inside one column unless it runs along a grid line.
        if a.x == a.x.floor() {
            return true;
        }
        let cx = a.x.floor() as i64;
        let (lo, hi) = if a.y < b.y { (a.y, b.y) } else { (b.y, a.y) };
        for cy in open_range_cells(lo, hi) {
            if !visit(cx, cy) {
                return false;
            }
        }
        return true;
    }
    // y - j at x, scaled by dx > 0: exact sign for lattice inputs.
    let side = |x: f64, j: f64| -> Ordering {
        let v = (a.y - j) * dx + (x - a.x) * dy;
        v.partial_cmp(&0.0).unwrap_or(Ordering::Equal)
    };
    let first_col = a.x.floor() as i64;
    let last_col = (b.x.ceil() as i64 - 1).max(first_col);
    for cx in first_col..=last_col {
        let xa = (cx as f64).max(a.x);
        let xb = ((cx + 1) as f64).min(b.x);
        if xa >= xb {
            continue;
        }
        let ya = a.y + (xa - a.x) * dy / dx;
        let yb = a.y + (xb - a.x) * dy / dx;
        let (lo, hi) = if ya < yb { (ya, yb) } else { (yb, ya) };
        // Candidates widened by one on each side, then decided exactly.
        let j0 = lo.floor() as i64 - 1;
        let j1 = hi.ceil() as i64 + 1;
        for cy in j0..=j1 {
            let (jf, jf1) = (cy as f64, (cy + 1) as f64);
            // The open interval of y over the open x-interval meets (cy, cy+1) iff
            // max(y) > cy and min(y) < cy + 1, with y sampled at both ends (y is monotone).
            let above_floor = side(xa, jf) == Ordering::Greater || side(xb, jf) == Ordering::Greater;
            let below_ceil = side(xa, jf1) == Ordering::Less || side(xb, jf1) == Ordering::Less;
            if dy == 0.0 {
                // Horizontal: strictly between the row's lines.
                if !(a.y > jf && a.y < jf1) {
                    continue;
                }
            } else if !(above_floor && below_ceil) {
                continue;
            }
            if !visit(cx, cy) {
                return false;
            }
        }
    }
    true
}

/// Integer cells `j` with `(j, j+1)` meeting the open interval `(lo, hi)`; for `lo == hi`
/// the cell holding the point (none when it is on a grid line).
fn open_range_cells(lo: f64, hi: f64) -> std::ops::Range<i64> {
    if lo == hi {
        if lo == lo.floor() {
            return 0..0;
        }
        let j = lo.floor() as i64;
        return j..j + 1;
    }
    let j0 = lo.floor() as i64;
    let j1 = hi.ceil() as i64;
    j0..j1
}

/// Where a segment touches the lattice of cell boundaries without entering a cell interior:
/// the lattice vertices on it, and, for a segment along a grid line, the unit edges it runs along.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LatticeContact {
    /// The segment contains the vertex `(x, y)` (the corner shared by cells x-1..x, y-1..y).
    Vertex(i64, i64),
    /// The segment runs along the vertical unit edge from `(x, y)` to `(x, y+1)`.
    VerticalEdge(i64, i64),
    /// The segment runs along the horizontal unit edge from `(x, y)` to `(x+1, y)`.
    HorizontalEdge(i64, i64),
}

/// Calls `visit` for every [`LatticeContact`] of the segment; stops early on `false`.
pub fn lattice_contacts(a: Point, b: Point, mut visit: impl FnMut(LatticeContact) -> bool) -> bool {
    let (a, b) = if a.x < b.x || (a.x == b.x && a.y <= b.y) { (a, b) } else { (b, a) };
    let dx = b.x - a.x;
    let dy = b.y - a.y;
    let is_int = |v: f64| v == v.floor();
    if dx == 0.0 {
        if !is_int(a.x) {
            return true;
        }
        let x = a.x as i64;
        let (lo, hi) = (a.y, b.y);
        for y in lo.ceil() as i64..=hi.floor() as i64 {
            if !visit(LatticeContact::Vertex(x, y)) {
                return false;
            }
        }
        for y in open_range_cells(lo, hi) {
            if lo < hi && !visit(LatticeContact::VerticalEdge(x, y)) {
                return false;
            }
        }
        return true;
    }
    if dy == 0.0 && is_int(a.y) {
        let y = a.y as i64;
        for x in a.x.ceil() as i64..=b.x.floor() as i64 {
            if !visit(LatticeContact::Vertex(x, y)) {
                return false;
            }
        }
        for x in open_range_cells(a.x, b.x) {
            if !visit(LatticeContact::HorizontalEdge(x, y)) {
                return false;
            }
        }
        return true;
    }
    // General position: vertices are integer x where y is an integer too.
    for x in a.x.ceil() as i64..=b.x.floor() as i64 {
        let xf = x as f64;
        let y = a.y + (xf - a.x) * dy / dx;
        let j = y.round();
        if (a.y - j) * dx + (xf - a.x) * dy == 0.0 && !visit(LatticeContact::Vertex(x, j as i64)) {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells(a: (f64, f64), b: (f64, f64)) -> Vec<(i64, i64)> {
        let mut v = Vec::new();
        for_each_crossed_cell(Point::new(a.0, a.1), Point::new(b.0, b.1), |x, y| {
            v.push((x, y));
            true
        });
        v.sort();
        v
    }

    #[test]
    fn diagonal_through_corners_crosses_only_diagonal_cells() {
        assert_eq!(cells((0.0, 0.0), (3.0, 3.0)), vec![(0, 0), (1, 1), (2, 2)]);
    }

    #[test]
    fn segment_on_grid_line_crosses_nothing() {
        assert!(cells((0.0, 1.0), (5.0, 1.0)).is_empty());
        assert!(cells((2.0, 0.0), (2.0, 4.0)).is_empty());
    }

    #[test]
    fn shallow_segment_crosses_expected_cells() {
        assert_eq!(cells((0.5, 0.5), (2.5, 1.5)), vec![(0, 0), (1, 0), (1, 1), (2, 1)]);
    }

    #[test]
    fn vertices_on_general_segment() {
        let mut v = Vec::new();
        lattice_contacts(Point::new(0.0, 0.0), Point::new(2.0, 4.0), |c| {
            v.push(c);
            true
        });
        assert_eq!(v, vec![LatticeContact::Vertex(0, 0), LatticeContact::Vertex(1, 2), LatticeContact::Vertex(2, 4)]);
    }
}

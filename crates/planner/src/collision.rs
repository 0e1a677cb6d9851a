//! Exact segment-against-grid collision checking.

use lodestar_world::Grid;
use lodestar_world::Point;
use lodestar_world::geometry::{LatticeContact, for_each_crossed_cell, lattice_contacts};

/// Checks points and segments against a grid, exactly.
///
/// A segment collides when it passes through the interior of an obstacle cell, runs along an
/// edge with obstacles on both sides, or passes through a cell corner that two diagonal
/// obstacle cells (or three obstacle cells) meet at: no path squeezes between diagonal
/// obstacles. Touching an obstacle's boundary from free space is allowed, which is what lets the
/// visibility graph's optimum be reached exactly. Off the map counts as obstacle.
#[derive(Debug, Clone)]
pub struct CollisionChecker {
    width: u32,
    height: u32,
    /// Obstacles with a one-cell border of obstacle around the map, so lookups need no bounds test.
    padded: Vec<u8>,
    /// Summed-area table of `padded`, one row and column larger, for the empty-box fast path.
    integral: Vec<u32>,
    free_cells: u64,
}

impl CollisionChecker {
    pub fn new(grid: &Grid) -> Self {
        let (w, h) = (grid.width() as usize + 2, grid.height() as usize + 2);
        let mut padded = vec![1u8; w * h];
        for y in 0..grid.height() as usize {
            for x in 0..grid.width() as usize {
                padded[(y + 1) * w + x + 1] = grid.is_obstacle(x as i64, y as i64) as u8;
            }
        }
        let iw = w + 1;
        let mut integral = vec![0u32; iw * (h + 1)];
        for y in 0..h {
            let mut row = 0u32;
            for x in 0..w {
                row += padded[y * w + x] as u32;
                integral[(y + 1) * iw + x + 1] = integral[y * iw + x + 1] + row;
            }
        }
        let free_cells = grid.free_cell_count() as u64;
        Self { width: grid.width(), height: grid.height(), padded, integral, free_cells }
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

    /// Whether cell (x, y) is an obstacle (anything off the map is).
    #[inline]
    pub fn is_obstacle(&self, x: i64, y: i64) -> bool {
        if x < -1 || y < -1 || x > self.width as i64 || y > self.height as i64 {
            return true;
        }
        self.padded[(y + 1) as usize * (self.width as usize + 2) + (x + 1) as usize] != 0
    }

    /// Whether the point is on the map and inside a free cell.
    pub fn point_free(&self, p: Point) -> bool {
        p.x >= 0.0
            && p.y >= 0.0
            && p.x < self.width as f64
            && p.y < self.height as f64
            && !self.is_obstacle(p.x as i64, p.y as i64)
            && self.vertex_ok_if_on_lattice(p)
    }

    fn vertex_ok_if_on_lattice(&self, p: Point) -> bool {
        lattice_contacts(p, p, |c| self.contact_ok(c))
    }

    /// Obstacles in cells `[x0, x1] × [y0, y1]` (inclusive, clipped to the padded map).
    #[inline]
    fn obstacles_in(&self, x0: i64, y0: i64, x1: i64, y1: i64) -> u32 {
        let pw = self.width as i64 + 2;
        let ph = self.height as i64 + 2;
        let (x0, y0) = ((x0 + 1).clamp(0, pw), (y0 + 1).clamp(0, ph));
        let (x1, y1) = ((x1 + 2).clamp(0, pw), (y1 + 2).clamp(0, ph));
        let iw = pw as usize + 1;
        let at = |x: i64, y: i64| self.integral[y as usize * iw + x as usize];
        at(x1, y1) + at(x0, y0) - at(x0, y1) - at(x1, y0)
    }

    /// Whether the segment `a`–`b` is collision-free (see the type's rules).
    #[inline]
    pub fn segment_free(&self, a: Point, b: Point) -> bool {
        let off = |v: f64, hi: u32| !(0.0..=hi as f64).contains(&v);
        if off(a.x, self.width) || off(b.x, self.width) || off(a.y, self.height) || off(b.y, self.height) {
            return false;
        }
        // Fast path: no obstacle in the box of cells (and their corner neighbours) the segment spans.
        // Coordinates are non-negative here, so truncation is floor (and avoids a libm call).
        let (x0, x1) = (a.x.min(b.x) as i64 - 1, a.x.max(b.x) as i64);
        let (y0, y1) = (a.y.min(b.y) as i64 - 1, a.y.max(b.y) as i64);
        if self.obstacles_in(x0, y0, x1, y1) == 0 {
            return true;
        }
        if let Some(free) = self.walk_general_position(a, b) {
            return free;
        }
        for_each_crossed_cell(a, b, |x, y| !self.is_obstacle(x, y)) && lattice_contacts(a, b, |c| self.contact_ok(c))
    }

    /// Amanatides–Woo cell walk for a segment in general position: no endpoint on a grid line and
    /// no pass within 1e-9 of a cell corner. Such a segment touches no lattice vertex or edge, so
    /// the crossed cells decide alone. `None` hands the segment to the exact lattice-aware path.
    #[inline]
    fn walk_general_position(&self, a: Point, b: Point) -> Option<bool> {
        let on_line = |v: f64| v == (v as i64) as f64; // v ≥ 0 here
        if on_line(a.x) || on_line(a.y) || on_line(b.x) || on_line(b.y) {
            return None;
        }
        let (cx, cy) = (a.x as i64, a.y as i64);
        let (ex, ey) = (b.x as i64, b.y as i64);
        let pw = self.width as i64 + 2;
        let mut idx = (cy + 1) * pw + cx + 1;
        if self.padded[idx as usize] != 0 {
            return Some(false);
        }
        let (dx, dy) = (b.x - a.x, b.y - a.y);
        let (step_x, step_y) = (if dx > 0.0 { 1 } else { -1 }, if dy > 0.0 { pw } else { -pw });
        let t_dx = if dx != 0.0 { 1.0 / dx.abs() } else { f64::INFINITY };
        let t_dy = if dy != 0.0 { 1.0 / dy.abs() } else { f64::INFINITY };
        let mut t_x = if dx > 0.0 { (cx as f64 + 1.0 - a.x) * t_dx } else { (a.x - cx as f64) * t_dx };
        let mut t_y = if dy > 0.0 { (cy as f64 + 1.0 - a.y) * t_dy } else { (a.y - cy as f64) * t_dy };
        let crossings = (ex - cx).abs() + (ey - cy).abs();
        for _ in 0..crossings {
            if (t_x - t_y).abs() < 1e-9 {
                return None;
            }
            if t_x < t_y {
                idx += step_x;
                t_x += t_dx;
            } else {
                idx += step_y;
                t_y += t_dy;
            }
            if self.padded[idx as usize] != 0 {
                return Some(false);
            }
        }
        Some(true)
    }

    fn contact_ok(&self, c: LatticeContact) -> bool {
        match c {
            LatticeContact::Vertex(x, y) => {
                let (bl, br) = (self.is_obstacle(x - 1, y - 1), self.is_obstacle(x, y - 1));
                let (tl, tr) = (self.is_obstacle(x - 1, y), self.is_obstacle(x, y));
                let n = bl as u8 + br as u8 + tl as u8 + tr as u8;
                !(n >= 3 || (n == 2 && ((bl && tr) || (br && tl))))
            }
            LatticeContact::VerticalEdge(x, y) => !(self.is_obstacle(x - 1, y) && self.is_obstacle(x, y)),
            LatticeContact::HorizontalEdge(x, y) => !(self.is_obstacle(x, y - 1) && self.is_obstacle(x, y)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(rows: &[&str]) -> Grid {
        // rows[0] is y = 0.
        let h = rows.len() as u32;
        let w = rows[0].len() as u32;
        let cells = rows.iter().flat_map(|r| r.chars().map(|c| c == '#')).collect();
        Grid::from_cells(w, h, cells).unwrap()
    }

    #[test]
    fn diagonal_squeeze_is_blocked() {
        let c = CollisionChecker::new(&grid(&[".#", "#."]));
        assert!(!c.segment_free(Point::new(0.5, 0.5), Point::new(1.5, 1.5)));
        let open = CollisionChecker::new(&grid(&[".#", ".."]));
        assert!(open.segment_free(Point::new(0.5, 0.5), Point::new(1.5, 1.5)));
    }

    #[test]
    fn grazing_a_wall_is_free_but_a_seam_is_not() {
        // A wall in row 1; a segment along its lower edge y = 1 is free.
        let c = CollisionChecker::new(&grid(&["...", "###", "..."]));
        assert!(c.segment_free(Point::new(0.5, 1.0), Point::new(2.5, 1.0)));
        assert!(!c.segment_free(Point::new(0.5, 0.5), Point::new(0.5, 2.5)));
        // The seam between two obstacle rows is not free space.
        let seam = CollisionChecker::new(&grid(&["...", "###", "###", "..."]));
        assert!(!seam.segment_free(Point::new(0.5, 2.0), Point::new(2.5, 2.0)));
    }

    #[test]
    fn off_map_collides() {
        let c = CollisionChecker::new(&grid(&["..", ".."]));
        assert!(!c.segment_free(Point::new(0.5, 0.5), Point::new(2.5, 0.5)));
        assert!(c.segment_free(Point::new(0.5, 0.5), Point::new(1.5, 1.5)));
        // The map's corner is a concave corner of the outside obstacle.
        assert!(!c.segment_free(Point::new(0.0, 0.0), Point::new(2.0, 2.0)));
    }
}

//! Rasterising maps, points and regions to the model's images (DESIGN: Model images).

use crate::geometry::{Point, Pose, for_each_crossed_cell};
use crate::grid::Grid;
use crate::io::{ResizeRule, resize};

/// Side of the model's square images.
pub const MODEL_SIZE: u32 = 64;

/// RGB colours of the point and region images (as in the paper).
pub const START_RGB: [u8; 3] = [255, 0, 0];
pub const GOAL_RGB: [u8; 3] = [0, 0, 255];
pub const REGION_RGB: [u8; 3] = [0, 255, 0];

/// A square boolean mask at some resolution: the promising region.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RegionMask {
    size: u32,
    bits: Vec<bool>,
}

impl RegionMask {
    pub fn empty(size: u32) -> Self {
        Self { size, bits: vec![false; size as usize * size as usize] }
    }

    /// A `size × size` mask of a row-major set of map cells (`width × height` of them): a
    /// pixel is in when any of its cells is. The inverse direction of [`RegionMask::to_map_cells`].
    pub fn from_map_cells(width: u32, height: u32, cells: &[bool], size: u32) -> Self {
        let (w, h, s) = (width as u64, height as u64, size as u64);
        let mut bits = vec![false; (s * s) as usize];
        for (i, _) in cells.iter().enumerate().filter(|(_, b)| **b) {
            let (x, y) = (i as u64 % w, i as u64 / w);
            bits[((y * s / h) * s + x * s / w) as usize] = true;
        }
        Self { size, bits }
    }

    /// From row-major bits; `None` if the length is not `size²`.
    pub fn from_bits(size: u32, bits: Vec<bool>) -> Option<Self> {
        (bits.len() == size as usize * size as usize).then_some(Self { size, bits })
    }

    pub fn size(&self) -> u32 {
        self.size
    }

    pub fn bits(&self) -> &[bool] {
        &self.bits
    }

    #[inline]
    pub fn get(&self, x: u32, y: u32) -> bool {
        self.bits[(y * self.size + x) as usize]
    }

    pub fn set(&mut self, x: i64, y: i64) {
        if x >= 0 && y >= 0 && (x as u32) < self.size && (y as u32) < self.size {
            self.bits[(y as u32 * self.size + x as u32) as usize] = true;
        }
    }

    pub fn count(&self) -> usize {
        self.bits.iter().filter(|&&b| b).count()
    }

    /// Draws polylines given in map cells (`map_w × map_h`) into a `size × size` mask:
    /// every mask cell a segment crosses, widened to a square of side `line_width`.
    pub fn from_polylines(polylines: &[Vec<Point>], map_w: u32, map_h: u32, size: u32, line_width: u32) -> Self {
        let mut m = Self::empty(size);
        let (sx, sy) = (size as f64 / map_w as f64, size as f64 / map_h as f64);
        let lo = -((line_width.max(1) as i64 - 1) / 2);
        let hi = lo + line_width.max(1) as i64 - 1;
        let mark = |m: &mut Self, x: i64, y: i64| {
            for dy in lo..=hi {
                for dx in lo..=hi {
                    m.set(x + dx, y + dy);
                }
            }
        };
        for line in polylines {
            for p in line {
                let (cx, cy) = p.scaled(sx, sy).cell();
                mark(&mut m, cx, cy);
            }
            for w in line.windows(2) {
                for_each_crossed_cell(w[0].scaled(sx, sy), w[1].scaled(sx, sy), |x, y| {
                    mark(&mut m, x, y);
                    true
                });
            }
        }
        m
    }

    /// The mask at map resolution, restricted to the map's free cells: what a heuristic planner
    /// samples from. Map cell (x, y) is in the region if the mask cell over it is.
    pub fn to_map_cells(&self, grid: &Grid) -> Vec<bool> {
        let (w, h) = (grid.width(), grid.height());
        // The mask column over each map column, computed once rather than per cell.
        let columns: Vec<usize> = (0..w).map(|x| (x as u64 * self.size as u64 / w as u64) as usize).collect();
        let obstacle = grid.cells();
        let mut out = vec![false; w as usize * h as usize];
        for (y, row) in out.chunks_exact_mut(w as usize).enumerate() {
            let my = (y as u64 * self.size as u64 / h as u64) as usize;
            let bits = &self.bits[my * self.size as usize..][..self.size as usize];
            let blocked_row = &obstacle[y * w as usize..][..w as usize];
            for ((cell, &mx), &blocked) in row.iter_mut().zip(&columns).zip(blocked_row) {
                *cell = bits[mx] && !blocked;
            }
        }
        out
    }

    /// Row-major indices of the free map cells in the region ([`RegionMask::to_map_cells`]'s
    /// true cells): what a heuristic planner samples from.
    pub fn free_cells(&self, grid: &Grid) -> Vec<u32> {
        // Walks only the map columns under the mask's set pixels (a region is a small part of a
        // full-size map), in row-major order: the same cells as filtering `to_map_cells`.
        let (w, h, size) = (grid.width() as u64, grid.height() as u64, self.size as u64);
        // Map columns x with x·size/w = mx are first_column[mx]..first_column[mx + 1].
        let first_column: Vec<usize> = (0..=size).map(|mx| (mx * w).div_ceil(size).min(w) as usize).collect();
        let obstacle = grid.cells();
        let mut out = Vec::new();
        for y in 0..h as usize {
            let my = (y as u64 * size / h) as usize;
            let bits = &self.bits[my * size as usize..][..size as usize];
            let row = y * w as usize;
            for (mx, _) in bits.iter().enumerate().filter(|(_, b)| **b) {
                for x in first_column[mx]..first_column[mx + 1] {
                    if !obstacle[row + x] {
                        out.push((row + x) as u32);
                    }
                }
            }
        }
        out
    }

    /// Intersection over union with another mask of the same size (1.0 when both are empty).
    pub fn iou(&self, other: &Self) -> f64 {
        let (inter, union) = self.overlap(other);
        if union == 0 { 1.0 } else { inter as f64 / union as f64 }
    }

    /// Dice coefficient with another mask of the same size (1.0 when both are empty).
    pub fn dice(&self, other: &Self) -> f64 {
        let (inter, _) = self.overlap(other);
        let total = self.count() + other.count();
        if total == 0 { 1.0 } else { 2.0 * inter as f64 / total as f64 }
    }

    fn overlap(&self, other: &Self) -> (usize, usize) {
        assert_eq!(self.size, other.size, "masks of different sizes");
        let inter = self.bits.iter().zip(&other.bits).filter(|(a, b)| **a && **b).count();
        let union = self.bits.iter().zip(&other.bits).filter(|(a, b)| **a || **b).count();
        (inter, union)
    }

    /// Reads a region from a 3×size×size model image in [-1, 1]: a pixel is in the region when
    /// its red and blue are below `threshold` on average (green on white).
    pub fn from_model_image(chw: &[f32], size: u32, threshold: f32) -> Self {
        let n = (size * size) as usize;
        let bits = (0..n).map(|i| (chw[i] + chw[2 * n + i]) * 0.5 < threshold).collect();
        Self { size, bits }
    }
}

/// A 3×size×size image, channel-major, values in [-1, 1].
pub type ModelImage = Vec<f32>;

fn to_unit(v: u8) -> f32 {
    v as f32 / 127.5 - 1.0
}

fn white(size: u32) -> ModelImage {
    vec![1.0; 3 * (size * size) as usize]
}

fn paint(img: &mut ModelImage, size: u32, x: u32, y: u32, rgb: [u8; 3]) {
    let n = (size * size) as usize;
    let i = (y * size + x) as usize;
    for (c, &v) in rgb.iter().enumerate() {
        img[c * n + i] = to_unit(v);
    }
}

/// The map image: obstacles black, free white. A model pixel is an obstacle if any map cell it
/// covers is (conservative, so thin walls survive the downscale).
pub fn map_image(grid: &Grid, size: u32) -> ModelImage {
    let small = resize(grid, size, size, ResizeRule::AnyObstacle);
    let mut img = white(size);
    for y in 0..size {
        for x in 0..size {
            if small.is_obstacle(x as i64, y as i64) {
                paint(&mut img, size, x, y, [0, 0, 0]);
            }
        }
    }
    img
}

/// The point image: white, with a start disc in red and a goal disc in blue of `radius` pixels
/// (pixels within that integer distance of the point's pixel).
pub fn points_image(start: Point, goal: Point, map_w: u32, map_h: u32, size: u32, radius: u32) -> ModelImage {
    let mut img = white(size);
    let (sx, sy) = (size as f64 / map_w as f64, size as f64 / map_h as f64);
    for (p, rgb) in [(start, START_RGB), (goal, GOAL_RGB)] {
        let (cx, cy) = p.scaled(sx, sy).cell();
        let r = radius as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                let (x, y) = (cx + dx, cy + dy);
                if dx * dx + dy * dy <= r * r && x >= 0 && y >= 0 && x < size as i64 && y < size as i64 {
                    paint(&mut img, size, x as u32, y as u32, rgb);
                }
            }
        }
    }
    img
}

/// How many pixels a pose's heading mark reaches beyond its disc.
pub const HEADING_MARK: i64 = 3;

/// The pose image: [`points_image`]'s discs, each with a mark along its heading, one pixel wide,
/// from the disc's pixel out to `radius + HEADING_MARK` pixels, in the disc's colour at half
/// strength (so the net can tell the mark from the disc, and which end the pose is). The mark's
/// pixels are offsets from the centre pixel rounded half away from zero, so a symmetry of the
/// square applied to the image equals the image of the symmetric poses: the 8 augmentations
/// turn headings with the map.
pub fn poses_image(start: Pose, goal: Pose, map_w: u32, map_h: u32, size: u32, radius: u32) -> ModelImage {
    let mut img = white(size);
    let (sx, sy) = (size as f64 / map_w as f64, size as f64 / map_h as f64);
    let half = |rgb: [u8; 3]| rgb.map(|c| ((c as u16 + 255) / 2) as u8);
    let inside = |x: i64, y: i64| x >= 0 && y >= 0 && x < size as i64 && y < size as i64;
    for (pose, rgb) in [(start, START_RGB), (goal, GOAL_RGB)] {
        let (cx, cy) = pose.point().scaled(sx, sy).cell();
        let (dx, dy) = (pose.theta.cos(), pose.theta.sin());
        for k in 1..=(radius as i64 + HEADING_MARK) {
            let (x, y) = (cx + (k as f64 * dx).round() as i64, cy + (k as f64 * dy).round() as i64);
            if inside(x, y) {
                paint(&mut img, size, x as u32, y as u32, half(rgb));
            }
        }
    }
    // The discs last, so a mark never hides a pose.
    let discs = points_image(start.point(), goal.point(), map_w, map_h, size, radius);
    let n = (size * size) as usize;
    for i in 0..n {
        if (0..3).any(|c| discs[c * n + i] != 1.0) {
            for c in 0..3 {
                img[c * n + i] = discs[c * n + i];
            }
        }
    }
    img
}

/// The region image: white, region green.
/// One of the 8 symmetries of the square, applied to every channel of a `size × size` image:
/// bit 2 transposes, then bit 0 mirrors x and bit 1 mirrors y (0 is the identity). The model sees
/// only images, so a map, its points and its region transformed alike are another valid sample.
pub fn square_symmetry(img: &[f32], size: u32, symmetry: u8) -> ModelImage {
    let s = size as usize;
    if symmetry & 7 == 0 {
        return img.to_vec();
    }
    let mut out = vec![0.0; img.len()];
    for (src, dst) in img.chunks_exact(s * s).zip(out.chunks_exact_mut(s * s)) {
        for y in 0..s {
            for x in 0..s {
                let (mut tx, mut ty) = if symmetry & 4 != 0 { (y, x) } else { (x, y) };
                if symmetry & 1 != 0 {
                    tx = s - 1 - tx;
                }
                if symmetry & 2 != 0 {
                    ty = s - 1 - ty;
                }
                dst[ty * s + tx] = src[y * s + x];
            }
        }
    }
    out
}

pub fn region_image(region: &RegionMask) -> ModelImage {
    let size = region.size();
    let mut img = white(size);
    for y in 0..size {
        for x in 0..size {
            if region.get(x, y) {
                paint(&mut img, size, x, y, REGION_RGB);
            }
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_cells_are_the_free_map_cells_under_the_mask_in_row_major_order() {
        use rand::Rng;
        let mut rng = crate::rng::stream(3, &[]);
        // Maps smaller, equal to and larger than the mask, and sides the mask does not divide.
        for (w, h) in [(30, 50), (64, 64), (201, 201), (517, 300), (65, 1)] {
            let mut grid = Grid::new(w, h);
            for y in 0..h {
                for x in 0..w {
                    grid.set(x, y, rng.random_bool(0.3));
                }
            }
            let bits = (0..64 * 64).map(|_| rng.random_bool(0.2)).collect();
            let mask = RegionMask::from_bits(64, bits).unwrap();
            let by_filter: Vec<u32> =
                mask.to_map_cells(&grid).iter().enumerate().filter(|(_, b)| **b).map(|(i, _)| i as u32).collect();
            assert_eq!(mask.free_cells(&grid), by_filter, "{w}×{h}");
        }
    }

    #[test]
    fn the_eight_symmetries_are_distinct_pixel_permutations_and_compose_back() {
        let size = 5u32;
        // Two channels of distinct values: any two different symmetries give different images.
        let img: Vec<f32> = (0..2 * 25).map(|v| v as f32).collect();
        let turned: Vec<ModelImage> = (0..8).map(|k| square_symmetry(&img, size, k)).collect();
        assert_eq!(turned[0], img);
        for (k, t) in turned.iter().enumerate() {
            let mut sorted = t.clone();
            sorted.sort_by(f32::total_cmp);
            assert_eq!(sorted, img, "symmetry {k} is not a permutation");
            assert!(t[..25].iter().all(|v| *v < 25.0), "symmetry {k} mixes channels");
            for later in &turned[k + 1..] {
                assert_ne!(t, later);
            }
        }
        // Mirrors are their own inverse; the transpose then both mirrors (a half turn about the
        // anti-diagonal) is too; two quarter turns (transpose + one mirror) make a half turn.
        for k in [1u8, 2, 3, 4, 7] {
            assert_eq!(square_symmetry(&turned[k as usize], size, k), img, "symmetry {k}");
        }
        let quarter = |i: &[f32]| square_symmetry(i, size, 5);
        assert_eq!(quarter(&quarter(&img)), turned[3]);
    }

    #[test]
    fn region_round_trips_through_model_image() {
        let line = vec![vec![Point::new(10.0, 10.0), Point::new(190.0, 150.0)]];
        let m = RegionMask::from_polylines(&line, 201, 201, 64, 1);
        assert!(m.count() > 50);
        let back = RegionMask::from_model_image(&region_image(&m), 64, 0.0);
        assert_eq!(back, m);
        assert_eq!(m.iou(&m), 1.0);
        assert_eq!(m.dice(&RegionMask::empty(64)), 0.0);
    }

    #[test]
    fn a_symmetry_of_the_pose_image_is_the_image_of_the_symmetric_poses() {
        use std::f64::consts::PI;
        // Poses at pixel centres of a 64² map (one cell a pixel), at headings that are not
        // multiples of π/4 too.
        let turn = |p: Pose, s: u8| {
            let (mut x, mut y, mut t) = (p.x, p.y, p.theta);
            if s & 4 != 0 {
                (x, y, t) = (y, x, PI / 2.0 - t);
            }
            if s & 1 != 0 {
                (x, t) = (64.0 - x, PI - t);
            }
            if s & 2 != 0 {
                (y, t) = (64.0 - y, -t);
            }
            Pose::new(x, y, t)
        };
        for (start, goal) in [
            (Pose::new(10.5, 20.5, 0.3), Pose::new(50.5, 40.5, -2.0)),
            (Pose::new(3.5, 60.5, PI), Pose::new(32.5, 31.5, PI / 4.0)),
            (Pose::new(1.5, 1.5, -PI / 2.0), Pose::new(62.5, 5.5, 1.1)),
        ] {
            let img = poses_image(start, goal, 64, 64, 64, 1);
            for s in 0..8 {
                let want = poses_image(turn(start, s), turn(goal, s), 64, 64, 64, 1);
                assert_eq!(square_symmetry(&img, 64, s), want, "symmetry {s} of {start} → {goal}");
            }
        }
    }

    #[test]
    fn a_pose_mark_points_along_the_heading_in_half_strength() {
        let img =
            poses_image(Pose::new(10.5, 10.5, 0.0), Pose::new(50.5, 50.5, std::f64::consts::FRAC_PI_2), 64, 64, 64, 1);
        let n = 64 * 64;
        let rgb = |x: usize, y: usize| [img[y * 64 + x], img[n + y * 64 + x], img[2 * n + y * 64 + x]];
        let half = to_unit(127);
        assert_eq!(rgb(10, 10), [1.0, -1.0, -1.0]); // the start's disc
        assert_eq!(rgb(11, 10), [1.0, -1.0, -1.0]); // its radius-1 disc covers the mark's first pixel
        assert_eq!(rgb(14, 10), [1.0, half, half]); // the mark's end: 1 + 3 pixels along +x
        assert_eq!(rgb(15, 10), [1.0, 1.0, 1.0]);
        assert_eq!(rgb(9, 10), [1.0, -1.0, -1.0]);
        assert_eq!(rgb(8, 10), [1.0, 1.0, 1.0]); // nothing behind the start
        assert_eq!(rgb(50, 54), [half, half, 1.0]); // the goal's mark along +y
    }

    #[test]
    fn points_have_paper_colours() {
        let img = points_image(Point::new(0.5, 0.5), Point::new(200.5, 200.5), 201, 201, 64, 1);
        let n = 64 * 64;
        assert_eq!([img[0], img[n], img[2 * n]], [1.0, -1.0, -1.0]); // red start at (0,0)
        let g = 63 * 64 + 63;
        assert_eq!([img[g], img[n + g], img[2 * n + g]], [-1.0, -1.0, 1.0]); // blue goal
    }
}

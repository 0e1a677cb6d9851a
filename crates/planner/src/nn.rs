//! Nearest-neighbour index for tree nodes on a bounded 2-D map.

use lodestar_world::Point;

/// The tree's nearest-neighbour and radius index.
///
/// Measured on RRT trees (the `nearest` benchmark and the ground-truth benchmark): a vectorised
/// linear scan answers nearest queries while the tree is small (most ground-truth runs end below
/// a few hundred nodes); past that, `kiddo`'s kd-tree, or in RRT's index 8×8 coarse cells with
/// the bounding boxes of their points (see [`BucketIndex::for_nearest`]). Radius queries
/// (RRT*'s neighbourhood, at most a step wide) use a bucket grid, which is cheapest for small
/// radii; RRT's index, which is asked none, skips its upkeep.
///
/// Nearest is exact under a rule fixed by the tree's size, which the ground truth's bytes depend
/// on: up to `LINEAR_SCAN_MAX` points, the lowest index of the least f32 squared distance;
/// past it, the least f64 squared distance (the cells take the lowest index among exact ties;
/// the kd-tree breaks them its own way).
#[derive(Debug, Clone)]
pub struct BucketIndex {
    inv_bucket: f64,
    nx: i64,
    ny: i64,
    /// First point of each bucket, then a chain through `next`: no allocation per insert.
    /// Empty in an index for nearest queries alone (RRT's), which skips the chains' upkeep.
    head: Vec<u32>,
    next: Vec<u32>,
    points: Vec<Point>,
    xs: Vec<f32>,
    ys: Vec<f32>,
    /// The coarse cells that answer nearest queries once the tree outgrows the linear scan, in
    /// an index [`for_nearest`](Self::for_nearest) (RRT's) only.
    cells: Option<Cells>,
    /// Built when the tree outgrows the linear scan, or the cells where there are cells.
    kd: Option<kiddo::KdTree<f64, 2>>,
}

/// Up to this many points a linear scan answers nearest queries, by the least f32 squared
/// distance; past it, the cells or the kd-tree, by the least f64 squared distance. The ground
/// truth's bytes depend on this rule.
const LINEAR_SCAN_MAX: usize = 256;
/// Past this many points the kd-tree answers nearest queries (the cells grow full).
const CELLS_MAX: usize = 4096;
const NONE: u32 = u32::MAX;

impl BucketIndex {
    /// An empty index over `[0, width] × [0, height]` with square buckets of side `bucket`.
    pub fn new(width: f64, height: f64, bucket: f64) -> Self {
        let nx = (width / bucket).floor() as i64 + 1;
        let ny = (height / bucket).floor() as i64 + 1;
        Self {
            inv_bucket: 1.0 / bucket,
            nx,
            ny,
            head: vec![NONE; (nx * ny) as usize],
            next: Vec::new(),
            points: Vec::new(),
            xs: Vec::new(),
            ys: Vec::new(),
            cells: None,
            kd: None,
        }
    }

    /// An empty index for a tree that only asks for nearest points (RRT's): inserts skip the
    /// buckets (a radius query, should one come, scans every point), and past the scan, coarse
    /// cells answer nearest queries up to `CELLS_MAX` points. Those beat the kd-tree on RRT's
    /// trees, whose samples mostly land far from them (the ground truth 1.16× faster), but not
    /// on uniform points (the `nearest` benchmark), so the general index keeps the kd-tree.
    pub fn for_nearest(width: f64, height: f64) -> Self {
        Self { nx: 0, ny: 0, head: Vec::new(), cells: Some(Cells::new(width, height)), ..Self::new(0.0, 0.0, 1.0) }
    }

    /// Empties the index, keeping its memory.
    pub fn clear(&mut self) {
        self.head.fill(NONE);
        self.next.clear();
        self.points.clear();
        self.xs.clear();
        self.ys.clear();
        if let Some(cells) = &mut self.cells {
            cells.clear();
        }
        self.kd = None;
    }

    /// Calls `f` for each point id in bucket (x, y).
    #[inline]
    fn for_bucket(&self, x: i64, y: i64, mut f: impl FnMut(u32)) {
        let mut id = self.head[(y * self.nx + x) as usize];
        while id != NONE {
            f(id);
            id = self.next[id as usize];
        }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    #[inline]
    fn bucket_of(&self, p: Point) -> (i64, i64) {
        (((p.x * self.inv_bucket) as i64).clamp(0, self.nx - 1), ((p.y * self.inv_bucket) as i64).clamp(0, self.ny - 1))
    }

    /// Adds a point; its id is the insertion order.
    pub fn insert(&mut self, p: Point) -> u32 {
        let id = self.points.len() as u32;
        if !self.head.is_empty() {
            let (bx, by) = self.bucket_of(p);
            let b = (by * self.nx + bx) as usize;
            self.next.push(self.head[b]);
            self.head[b] = id;
        }
        self.points.push(p);
        self.xs.push(p.x as f32);
        self.ys.push(p.y as f32);
        let kd_past = match &mut self.cells {
            Some(cells) => {
                cells.insert(id, p);
                CELLS_MAX
            }
            None => LINEAR_SCAN_MAX,
        };
        if let Some(kd) = &mut self.kd {
            kd.add(&[p.x, p.y], id as u64);
        } else if self.points.len() > kd_past {
            let mut kd = kiddo::KdTree::with_capacity(2 * kd_past);
            for (i, q) in self.points.iter().enumerate() {
                kd.add(&[q.x, q.y], i as u64);
            }
            self.kd = Some(kd);
        }
        id
    }

    /// The id of the nearest point, or `None` when empty.
    pub fn nearest(&self, q: Point) -> Option<u32> {
        if self.points.is_empty() {
            return None;
        }
        match (&self.kd, &self.cells) {
            (Some(kd), _) => Some(kd.nearest_one::<kiddo::SquaredEuclidean>(&[q.x, q.y]).item as u32),
            (None, Some(cells)) if self.points.len() > LINEAR_SCAN_MAX => Some(nearest_in_cells(cells, q)),
            (None, _) => Some(argmin_distance(&self.xs, &self.ys, q.x as f32, q.y as f32)),
        }
    }

    /// Ids of all points within `radius` of `q` (inclusive), in increasing id order.
    pub fn within(&self, q: Point, radius: f64, out: &mut Vec<u32>) {
        self.within_unordered(q, radius, out);
        out.sort_unstable();
    }

    /// Ids of all points within `radius` of `q` (inclusive), in a fixed order that depends only
    /// on the points and their insertion order (buckets row by row, newest first in a bucket;
    /// ascending ids in an index [`for_nearest`](Self::for_nearest)): deterministic without a
    /// sort. Buckets whose box lies wholly outside the disc are skipped.
    pub fn within_unordered(&self, q: Point, radius: f64, out: &mut Vec<u32>) {
        out.clear();
        let r2 = radius * radius;
        if self.head.is_empty() {
            let near = self.points.iter().enumerate().filter(|(_, p)| p.distance_squared(q) <= r2);
            out.extend(near.map(|(i, _)| i as u32));
            return;
        }
        let (x0, y0) = self.bucket_of(Point::new(q.x - radius, q.y - radius));
        let (x1, y1) = self.bucket_of(Point::new(q.x + radius, q.y + radius));
        let side = 1.0 / self.inv_bucket;
        // Squared distance from q to the band [lo, lo + side) along one axis.
        let gap2 = |v: f64, lo: f64| {
            let d = if v < lo {
                lo - v
            } else if v > lo + side {
                v - lo - side
            } else {
                0.0
            };
            d * d
        };
        for y in y0..=y1 {
            let dy2 = gap2(q.y, y as f64 * side);
            if dy2 > r2 {
                continue;
            }
            for x in x0..=x1 {
                if dy2 + gap2(q.x, x as f64 * side) > r2 {
                    continue;
                }
                self.for_bucket(x, y, |id| {
                    if self.points[id as usize].distance_squared(q) <= r2 {
                        out.push(id);
                    }
                });
            }
        }
    }

    pub fn point(&self, id: u32) -> Point {
        self.points[id as usize]
    }
}

/// Index of the nearest point to (qx, qy) (the lowest index among equals), in one pass of
/// lane-wise minima with their indices, which the compiler vectorises (compiled for AVX-512 and
/// AVX2 too, chosen at run time). The three loops per chunk keep the lane state in registers:
/// written as one loop with a conditional update, LLVM kept the minima on the stack behind masked
/// stores, which AMD cores execute slowly (1.9× slower on the ground truth's queries).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn argmin_distance(xs: &[f32], ys: &[f32], qx: f32, qy: f32) -> u32 {
    const LANES: usize = 16;
    let mut lane_min = [f32::INFINITY; LANES];
    let mut lane_idx = [0u32; LANES];
    let (xc, yc) = (xs.chunks_exact(LANES), ys.chunks_exact(LANES));
    let tail = xc.remainder().len();
    for (c, (cx, cy)) in xc.zip(yc).enumerate() {
        let base = (c * LANES) as u32;
        let mut d = [0f32; LANES];
        for l in 0..LANES {
            let (dx, dy) = (cx[l] - qx, cy[l] - qy);
            d[l] = dx * dx + dy * dy;
        }
        for l in 0..LANES {
            lane_idx[l] = if d[l] < lane_min[l] { base + l as u32 } else { lane_idx[l] };
        }
        // The same as the strict `<` update above: distances are never NaN, and equal values
        // keep the lane's (identical) minimum.
        for l in 0..LANES {
            lane_min[l] = lane_min[l].min(d[l]);
        }
    }
    // The lowest index among the lanes holding the least distance, without a branch per lane
    // (those mispredicted on small trees).
    let least = lane_min.iter().fold(f32::INFINITY, |m, &v| if v < m { v } else { m });
    let index = (0..LANES).map(|l| if lane_min[l] == least { lane_idx[l] } else { u32::MAX }).fold(u32::MAX, u32::min);
    let mut best = (least, index);
    for i in xs.len() - tail..xs.len() {
        let (dx, dy) = (xs[i] - qx, ys[i] - qy);
        let v = dx * dx + dy * dy;
        if v < best.0 {
            best = (v, i as u32);
        }
    }
    if best.1 == u32::MAX { 0 } else { best.1 }
}

/// Cells per side of the coarse grid for nearest queries: 64 cells, one bit each in a mask.
/// Measured on the ground truth: 8 beat 12 and 16, whose passes over the boxes cost more than
/// their shorter cells save.
const CELLS_PER_SIDE: usize = 8;
const CELLS: usize = CELLS_PER_SIDE * CELLS_PER_SIDE;

/// The nearest point by the least f64 squared distance (the lowest id among equals), without a
/// full scan: each of 8×8 cells keeps its points and their bounding box, and only the cells whose
/// box lies no farther than the best point found so far are scanned. On the ground truth's RRT
/// trees a query scans 0.2 cells beside the first on average.
///
/// The boxes are kept in f32, so that one pass over them takes 8 AVX2 operations; a box's f32
/// distance bounds its points' f64 distances from below up to f32 rounding, which
/// [`slack`](Self::slack) covers.
#[derive(Debug, Clone)]
struct Cells {
    inv_side: f64,
    /// Eight times a bound on the rounding of a point's coordinate to f32: `2^-24` of the
    /// largest magnitude inserted.
    rounding: f64,
    lo_x: [f32; CELLS],
    lo_y: [f32; CELLS],
    hi_x: [f32; CELLS],
    hi_y: [f32; CELLS],
    members: Vec<Members>,
}

/// One cell's points in insertion order (so ascending ids).
#[derive(Debug, Clone, Default)]
struct Members {
    ids: Vec<u32>,
    xs: Vec<f64>,
    ys: Vec<f64>,
}

impl Cells {
    fn new(width: f64, height: f64) -> Self {
        let larger = width.max(height).max(1.0);
        // A hair wider than the map, so that a point on its far edge falls in the last cell.
        let side = larger * (1.0 + 1e-9) / CELLS_PER_SIDE as f64;
        Self {
            inv_side: 1.0 / side,
            rounding: 0.0,
            // Empty boxes: every query is infinitely far from them.
            lo_x: [f32::INFINITY; CELLS],
            lo_y: [f32::INFINITY; CELLS],
            hi_x: [f32::NEG_INFINITY; CELLS],
            hi_y: [f32::NEG_INFINITY; CELLS],
            members: vec![Members::default(); CELLS],
        }
    }

    /// Empties the cells, keeping their memory.
    fn clear(&mut self) {
        self.rounding = 0.0;
        self.lo_x = [f32::INFINITY; CELLS];
        self.lo_y = [f32::INFINITY; CELLS];
        self.hi_x = [f32::NEG_INFINITY; CELLS];
        self.hi_y = [f32::NEG_INFINITY; CELLS];
        for m in &mut self.members {
            m.ids.clear();
            m.xs.clear();
            m.ys.clear();
        }
    }

    fn insert(&mut self, id: u32, p: Point) {
        let cell = |v: f64| ((v * self.inv_side) as i64).clamp(0, CELLS_PER_SIDE as i64 - 1) as usize;
        let c = cell(p.y) * CELLS_PER_SIDE + cell(p.x);
        let (x, y) = (p.x as f32, p.y as f32);
        self.rounding = self.rounding.max(rounding_of(p));
        self.lo_x[c] = self.lo_x[c].min(x);
        self.lo_y[c] = self.lo_y[c].min(y);
        self.hi_x[c] = self.hi_x[c].max(x);
        self.hi_y[c] = self.hi_y[c].max(y);
        let m = &mut self.members[c];
        m.ids.push(id);
        m.xs.push(p.x);
        m.ys.push(p.y);
    }

    /// How far below a point's f64 squared distance `d` its box's f32 distance can round, where
    /// `rounding` covers the points and the query: rounding moves each coordinate by at most
    /// `rounding / 8`, so |dx| + |dy| by half of it, and the square by at most about
    /// `rounding·sqrt(2d)/2`; the bound is more than twice that, plus 4 times f32's relative
    /// rounding of `d`.
    #[inline]
    fn slack(d: f64, rounding: f64) -> f64 {
        d * 1e-6 + rounding * (d.sqrt() + rounding + 1.0)
    }

    /// Offers cell `c`'s nearest point to `q` to `best`: lane-wise minima without a branch per
    /// point (those mispredict), the first position among equals (ids ascend in a cell).
    #[inline(always)]
    fn scan(&self, c: usize, q: Point, best: &mut (f64, u32)) {
        const LANES: usize = 4;
        let m = &self.members[c];
        let mut lane_min = [f64::INFINITY; LANES];
        let mut lane_pos = [u32::MAX; LANES];
        let (xc, yc) = (m.xs.chunks_exact(LANES), m.ys.chunks_exact(LANES));
        let end = m.xs.len() - xc.remainder().len();
        for (k, (cx, cy)) in xc.zip(yc).enumerate() {
            let mut d = [0f64; LANES];
            for l in 0..LANES {
                let (dx, dy) = (cx[l] - q.x, cy[l] - q.y);
                d[l] = dx * dx + dy * dy;
            }
            for l in 0..LANES {
                lane_pos[l] = if d[l] < lane_min[l] { (k * LANES + l) as u32 } else { lane_pos[l] };
            }
            for l in 0..LANES {
                lane_min[l] = if d[l] < lane_min[l] { d[l] } else { lane_min[l] };
            }
        }
        let least = lane_min.iter().fold(f64::INFINITY, |a, &v| if v < a { v } else { a });
        let pos =
            (0..LANES).map(|l| if lane_min[l] == least { lane_pos[l] } else { u32::MAX }).fold(u32::MAX, u32::min);
        let mut cell_best = (least, pos);
        for i in end..m.xs.len() {
            let (dx, dy) = (m.xs[i] - q.x, m.ys[i] - q.y);
            let d = dx * dx + dy * dy;
            if d < cell_best.0 {
                cell_best = (d, i as u32);
            }
        }
        if cell_best.1 != u32::MAX {
            let (d, id) = (cell_best.0, m.ids[cell_best.1 as usize]);
            if d < best.0 || (d == best.0 && id < best.1) {
                *best = (d, id);
            }
        }
    }

    /// The nearest point to `q`; the cells are not empty.
    #[inline(always)]
    fn nearest(&self, q: Point) -> u32 {
        let (qx, qy) = (q.x as f32, q.y as f32);
        let rounding = self.rounding.max(rounding_of(q));
        let mut box_distance = [0f32; CELLS];
        let sides = self.lo_x.iter().zip(&self.hi_x).zip(self.lo_y.iter().zip(&self.hi_y));
        for (out, ((lo_x, hi_x), (lo_y, hi_y))) in box_distance.iter_mut().zip(sides) {
            let dx = (lo_x - qx).max(qx - hi_x).max(0.0);
            let dy = (lo_y - qy).max(qy - hi_y).max(0.0);
            *out = dx * dx + dy * dy;
        }
        let least = box_distance.iter().fold(f32::INFINITY, |m, &d| m.min(d));
        let first = box_distance.iter().position(|&d| d == least).unwrap_or(0);
        let mut best = (f64::INFINITY, NONE);
        self.scan(first, q, &mut best);
        // The other cells whose boxes are near enough, as a mask (a test per box mispredicts),
        // each rechecked as the best falls.
        let bound = (best.0 + Self::slack(best.0, rounding)) as f32;
        let mut bits = 0u64;
        for (c, &d) in box_distance.iter().enumerate() {
            bits |= ((d <= bound) as u64) << c;
        }
        bits &= !(1 << first);
        while bits != 0 {
            let c = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            if box_distance[c] as f64 <= best.0 + Self::slack(best.0, rounding) {
                self.scan(c, q, &mut best);
            }
        }
        best.1
    }
}

/// Eight times a bound on how far rounding `p`'s coordinates to f32 moves them.
#[inline]
fn rounding_of(p: Point) -> f64 {
    8.0 * p.x.abs().max(p.y.abs()) * f64::powi(2.0, -24)
}

#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2+fma"))]
fn nearest_in_cells(cells: &Cells, q: Point) -> u32 {
    cells.nearest(q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// An index on an 8-wide map (cells about 1 wide) holding `LINEAR_SCAN_MAX` points in its far
    /// corner cell, so that the next insert puts nearest queries on the cells.
    fn past_the_scan() -> BucketIndex {
        let mut index = BucketIndex::for_nearest(8.0, 8.0);
        for k in 0..LINEAR_SCAN_MAX {
            index.insert(Point::new(7.5 + k as f64 * 1e-3, 7.5));
        }
        index
    }

    /// A point whose f64 distance wins by less than f32 rounding, in a cell scanned after the
    /// cell of the runner-up: without the slack the winner's box would round past the bound
    /// and be skipped. The configuration is searched for, so that the test cannot pass vacuously.
    #[test]
    fn the_cells_slack_covers_f32_rounding_across_cells() {
        let d32 = |p: Point, q: Point| {
            let (dx, dy) = (p.x as f32 - q.x as f32, p.y as f32 - q.y as f32);
            dx * dx + dy * dy
        };
        let q = Point::new(0.9, 0.5);
        let delta = 2f64.powi(-28);
        // A left of q in cell 0, B right of q in cell 1 (cells about 1 wide on an 8-wide map).
        let (a, b) = (0..64u32)
            .flat_map(|i| (0..64u32).map(move |j| (i, j)))
            .map(|(i, j)| (Point::new(0.7 - i as f64 * delta, 0.5), Point::new(1.1 + j as f64 * delta, 0.5)))
            .find(|&(a, b)| {
                let (da, db) = (a.distance_squared(q), b.distance_squared(q));
                db < da && d32(a, q) < d32(b, q) && d32(b, q) > da as f32
            })
            .expect("a near tie that f32 ranks the other way");
        let mut index = past_the_scan();
        let (ia, ib) = (index.insert(a), index.insert(b));
        assert_ne!(ia, ib);
        assert_eq!(index.nearest(q), Some(ib));
    }

    /// Two points at exactly the same distance in neighbouring cells: the lower id wins, though
    /// the other cell is scanned after it.
    #[test]
    fn the_cells_break_exact_ties_by_the_lowest_id() {
        let mut index = past_the_scan();
        let q = Point::new(1.0, 0.5);
        let (left, right) = (Point::new(0.75, 0.5), Point::new(1.25, 0.5));
        assert_eq!(left.distance_squared(q), right.distance_squared(q));
        let first = index.insert(left);
        index.insert(right);
        assert_eq!(index.nearest(q), Some(first));
        // And the same with the lower id in the cell scanned second.
        let mut index = past_the_scan();
        let first = index.insert(right);
        index.insert(left);
        assert_eq!(index.nearest(q), Some(first));
    }

    proptest! {
        #[test]
        fn nearest_and_within_match_brute_force(
            pts in prop::collection::vec((0.0f64..201.0, 0.0f64..201.0), 1..1000),
            q in (0.0f64..201.0, 0.0f64..201.0),
            radius in 0.0f64..30.0,
        ) {
          for mut idx in [BucketIndex::new(201.0, 201.0, 8.0), BucketIndex::for_nearest(201.0, 201.0)] {
            for &(x, y) in &pts { idx.insert(Point::new(x, y)); }
            let q = Point::new(q.0, q.1);
            let brute = pts.iter()
                .map(|&(x, y)| Point::new(x, y).distance(q))
                .fold(f64::INFINITY, f64::min);
            let got = idx.point(idx.nearest(q).unwrap()).distance(q);
            prop_assert!((got - brute).abs() <= 1e-3, "nearest at {} but best is {}", got, brute);
            let mut got = Vec::new();
            idx.within_unordered(q, radius, &mut got);
            let mut unordered = got.clone();
            unordered.sort_unstable();
            idx.within(q, radius, &mut got);
            prop_assert_eq!(&unordered, &got);
            let want: Vec<u32> = pts.iter().enumerate()
                .filter(|(_, (x, y))| Point::new(*x, *y).distance_squared(q) <= radius * radius)
                .map(|(i, _)| i as u32).collect();
            prop_assert_eq!(got, want);
          }
        }

        /// The vectorised scan picks exactly what a plain scalar scan picks: the lowest index of
        /// the smallest f32 distance (the ground truth's bytes depend on it). Coordinates on a
        /// coarse lattice make ties common.
        #[test]
        fn the_scan_picks_the_lowest_index_of_the_smallest_f32_distance(
            pts in prop::collection::vec((0u8..40, 0u8..40), 1..300),
            q in (0.0f32..40.0, 0.0f32..40.0),
        ) {
            let xs: Vec<f32> = pts.iter().map(|p| p.0 as f32 * 0.5).collect();
            let ys: Vec<f32> = pts.iter().map(|p| p.1 as f32 * 0.5).collect();
            let mut want = (f32::INFINITY, 0u32);
            for i in 0..xs.len() {
                let (dx, dy) = (xs[i] - q.0, ys[i] - q.1);
                let d = dx * dx + dy * dy;
                if d < want.0 { want = (d, i as u32); }
            }
            prop_assert_eq!(argmin_distance(&xs, &ys, q.0, q.1), want.1);
        }

        /// Whatever answers (scan, cells or kd-tree), nearest is what a plain scan under the
        /// size's rule answers, ties and near ties included (the kd-tree's exact ties aside). Jitters below f32's resolution at
        /// the points' coordinates make many distances equal in f32, or ordered one way in f32
        /// and the other in f64, and points and queries on a lattice of quarters make exact f64
        /// ties; on the small map the lattice spans 4×4 of the 8×8 cells, so near ties cross
        /// cell boundaries. Queries reach past the points.
        #[test]
        fn nearest_picks_the_lowest_index_of_the_least_distance_under_the_sizes_rule(
            pts in prop::collection::vec((0u32..16, 0u32..16, 0u32..8, 0u32..8), 1..1200),
            q in (0u32..24, 0u32..24, 0u32..8, 0u32..8),
        ) {
            for (side, origin, jitter_unit) in [(201.0, 100.0, 3.0 * 2f64.powi(-20)), (8.0, 0.0, 3.0 * 2f64.powi(-25))] {
                let fine = |v: u32, jitter: u32| origin + v as f64 * 0.25 + jitter as f64 * jitter_unit;
                let points: Vec<Point> =
                    pts.iter().map(|&(x, y, jx, jy)| Point::new(fine(x, jx), fine(y, jy))).collect();
                let q = Point::new(fine(q.0, q.2), fine(q.1, q.3));
                for mut index in [BucketIndex::new(side, side, 8.0), BucketIndex::for_nearest(side, side)] {
                    for &p in &points { index.insert(p); }
                    let mut want = (f64::INFINITY, 0u32);
                    for (i, p) in points.iter().enumerate() {
                        let d = if points.len() <= LINEAR_SCAN_MAX {
                            let (dx, dy) = (p.x as f32 - q.x as f32, p.y as f32 - q.y as f32);
                            (dx * dx + dy * dy) as f64
                        } else {
                            p.distance_squared(q)
                        };
                        if d < want.0 { want = (d, i as u32); }
                    }
                    let got = index.nearest(q).unwrap();
                    if index.kd.is_some() {
                        // The kd-tree breaks exact ties its own way.
                        prop_assert_eq!(index.point(got).distance_squared(q), want.0);
                    } else {
                        prop_assert_eq!(got, want.1);
                    }
                }
            }
        }

        /// The cells' answer on random trees spread over the map (with empty cells between them)
        /// matches a plain f64 scan.
        #[test]
        fn the_cells_match_a_plain_f64_scan(
            pts in prop::collection::vec((0.0f64..60.0, 0.0f64..201.0), 257..1500),
            queries in prop::collection::vec((0.0f64..201.0, 0.0f64..201.0), 1..20),
        ) {
            let mut index = BucketIndex::for_nearest(201.0, 201.0);
            for &(x, y) in &pts { index.insert(Point::new(x, y)); }
            for (qx, qy) in queries {
                let q = Point::new(qx, qy);
                let mut want = (f64::INFINITY, 0u32);
                for (i, &(x, y)) in pts.iter().enumerate() {
                    let d = Point::new(x, y).distance_squared(q);
                    if d < want.0 { want = (d, i as u32); }
                }
                prop_assert_eq!(index.nearest(q), Some(want.1));
            }
        }
    }
}

//! Nearest-neighbour index for tree nodes on a bounded 2-D map.

use lodestar_world::Point;

/// The tree's nearest-neighbour and radius index.
///
/// Measured on RRT trees (the `nearest` benchmark and the ground-truth benchmark): a vectorised
/// linear scan wins while the tree is small (most ground-truth runs end below a few hundred
/// nodes); past that, `kiddo`'s kd-tree answers nearest queries, because uniform samples land far
/// from a young tree and a bucket grid then walks many empty buckets. Radius queries (RRT*'s
/// neighbourhood, at most a step wide) use a bucket grid, which is cheapest for small radii.
/// Queries are exact up to f32 rounding of the scan's distances.
#[derive(Debug, Clone)]
pub struct BucketIndex {
    inv_bucket: f64,
    nx: i64,
    ny: i64,
    /// First point of each bucket, then a chain through `next`: no allocation per insert.
    head: Vec<u32>,
    next: Vec<u32>,
    /// Buckets holding at least one point, in the order they were first used.
    occupied: Vec<u32>,
    points: Vec<Point>,
    xs: Vec<f32>,
    ys: Vec<f32>,
    /// Built when the tree outgrows the linear scan.
    kd: Option<kiddo::KdTree<f64, 2>>,
    /// Bucket bounding box of the points (inclusive): rings outside it are skipped.
    bbox: (i64, i64, i64, i64),
}

/// Below this many points a linear scan beats walking buckets.
const LINEAR_SCAN_MAX: usize = 256;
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
            occupied: Vec::new(),
            points: Vec::new(),
            xs: Vec::new(),
            ys: Vec::new(),
            kd: None,
            bbox: (i64::MAX, i64::MAX, i64::MIN, i64::MIN),
        }
    }

    /// Empties the index, keeping its memory.
    pub fn clear(&mut self) {
        self.head.fill(NONE);
        self.next.clear();
        self.occupied.clear();
        self.points.clear();
        self.xs.clear();
        self.ys.clear();
        self.kd = None;
        self.bbox = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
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
        let (bx, by) = self.bucket_of(p);
        let b = (by * self.nx + bx) as usize;
        if self.head[b] == NONE {
            self.occupied.push(b as u32);
        }
        self.next.push(self.head[b]);
        self.head[b] = id;
        self.points.push(p);
        self.xs.push(p.x as f32);
        self.ys.push(p.y as f32);
        if let Some(kd) = &mut self.kd {
            kd.add(&[p.x, p.y], id as u64);
        } else if self.points.len() > LINEAR_SCAN_MAX {
            let mut kd = kiddo::KdTree::with_capacity(4 * LINEAR_SCAN_MAX);
            for (i, q) in self.points.iter().enumerate() {
                kd.add(&[q.x, q.y], i as u64);
            }
            self.kd = Some(kd);
        }
        let b = &mut self.bbox;
        *b = (b.0.min(bx), b.1.min(by), b.2.max(bx), b.3.max(by));
        id
    }

    /// The id of the nearest point, or `None` when empty.
    pub fn nearest(&self, q: Point) -> Option<u32> {
        if self.points.is_empty() {
            return None;
        }
        match &self.kd {
            Some(kd) => Some(kd.nearest_one::<kiddo::SquaredEuclidean>(&[q.x, q.y]).item as u32),
            None => Some(argmin_distance(&self.xs, &self.ys, q.x as f32, q.y as f32)),
        }
    }

    /// Ids of all points within `radius` of `q` (inclusive), in increasing id order.
    pub fn within(&self, q: Point, radius: f64, out: &mut Vec<u32>) {
        self.within_unordered(q, radius, out);
        out.sort_unstable();
    }

    /// Ids of all points within `radius` of `q` (inclusive), in a fixed order that depends only
    /// on the points and their insertion order (buckets row by row, newest first in a bucket):
    /// deterministic without a sort. Buckets whose box lies wholly outside the disc are skipped.
    pub fn within_unordered(&self, q: Point, radius: f64, out: &mut Vec<u32>) {
        out.clear();
        let r2 = radius * radius;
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
    let mut best = (f32::INFINITY, u32::MAX);
    for l in 0..LANES {
        if lane_min[l] < best.0 || (lane_min[l] == best.0 && lane_idx[l] < best.1) {
            best = (lane_min[l], lane_idx[l]);
        }
    }
    for i in xs.len() - tail..xs.len() {
        let (dx, dy) = (xs[i] - qx, ys[i] - qy);
        let v = dx * dx + dy * dy;
        if v < best.0 {
            best = (v, i as u32);
        }
    }
    if best.1 == u32::MAX { 0 } else { best.1 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn nearest_and_within_match_brute_force(
            pts in prop::collection::vec((0.0f64..201.0, 0.0f64..201.0), 1..1000),
            q in (0.0f64..201.0, 0.0f64..201.0),
            radius in 0.0f64..30.0,
        ) {
            let mut idx = BucketIndex::new(201.0, 201.0, 8.0);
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
    }
}

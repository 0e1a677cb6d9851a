//! The exact shortest path of a task: a visibility graph over obstacle corners, searched by A*.

use crate::collision::CollisionChecker;
use lodestar_world::Point;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// The shortest collision-free path and its length.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimum {
    pub cost: f64,
    pub path: Vec<Point>,
}

/// A convex obstacle corner: a lattice vertex with exactly one obstacle cell around it.
#[derive(Debug, Clone, Copy)]
struct Corner {
    p: Point,
    /// Direction of the obstacle cell from the vertex, each ±1.
    sx: f64,
    sy: f64,
}

impl Corner {
    /// Whether the line through the corner with direction `d` stays out of the obstacle locally:
    /// a shortest path only ever bends around a corner along such a tangent.
    fn tangent(&self, d: Point) -> bool {
        (d.x * self.sx) * (d.y * self.sy) <= 0.0
    }
}

fn corners(checker: &CollisionChecker) -> Vec<Corner> {
    let (w, h) = (checker.width() as i64, checker.height() as i64);
    let mut out = Vec::new();
    for y in 0..=h {
        for x in 0..=w {
            let around = [
                (checker.is_obstacle(x - 1, y - 1), -1.0, -1.0),
                (checker.is_obstacle(x, y - 1), 1.0, -1.0),
                (checker.is_obstacle(x - 1, y), -1.0, 1.0),
                (checker.is_obstacle(x, y), 1.0, 1.0),
            ];
            let mut it = around.iter().filter(|a| a.0);
            if let (Some(&(_, sx, sy)), None) = (it.next(), it.next()) {
                out.push(Corner { p: Point::new(x as f64, y as f64), sx, sy });
            }
        }
    }
    out
}

/// A min-heap entry of `BinaryHeap`: the lowest `f` first, ties by the lowest node (the
/// visibility graph's A* and the fast-marching fields share it).
#[derive(PartialEq)]
pub(crate) struct Open {
    pub(crate) f: f64,
    pub(crate) node: u32,
}
impl Eq for Open {}
impl PartialOrd for Open {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Open {
    fn cmp(&self, o: &Self) -> Ordering {
        o.f.total_cmp(&self.f).then_with(|| o.node.cmp(&self.node))
    }
}

/// Work units the search may spend before it gives up ([`optimal_path`]'s budget): a few
/// seconds here (the hardest MovingAI queries need about one). A unit is one node pair examined, a segment test [`SEGMENT_WORK_PER_CELL`] per
/// cell it may cross. A 201×201 map needs well under 1% of it; a large map with tens of
/// thousands of convex corners could otherwise run for hours.
pub const OPTIMUM_WORK: u64 = 4_000_000_000;

/// Work units per cell a segment test may cross (a cell step costs about this many node pairs).
pub const SEGMENT_WORK_PER_CELL: u64 = 8;

/// The work budget of a planning query (`lodestar plan --planner exact`, the evaluator's exact
/// baseline): about 20 ms here. A query that needs more falls back to a sampling planner.
pub const QUERY_WORK: u64 = 6_000_000;

/// The search would take more than its budget.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the exact optimum needs more than {limit} visibility tests on this map ({corners} convex corners)")]
pub struct OptimumTooCostly {
    pub corners: usize,
    pub limit: u64,
}

impl lodestar_world::Classify for OptimumTooCostly {
    /// The map is too hard for the budget, not wrong: another planner answers it.
    fn kind(&self) -> lodestar_world::ErrorKind {
        lodestar_world::ErrorKind::Failed
    }
}

/// Work units per probe of [`probed_blocked`] (a cell lookup at a scattered address).
pub const PROBE_WORK: u64 = 4;

/// Levels of [`probed_blocked`]'s probes: the points at 1/2, then 1/4 and 3/4, … 15/16.
const PROBE_LEVELS: u32 = 4;

/// Whether a probe point of the segment `a`–`b` lies strictly inside an obstacle cell, which
/// proves a collision (a point on a cell's boundary proves nothing and is skipped), and the
/// probes spent. `false` leaves the segment to the exact test.
fn probed_blocked(checker: &CollisionChecker, a: Point, b: Point) -> (bool, u64) {
    let mut probes = 0;
    // About one probe per two cells at most: a short segment's walk is cheaper than probes.
    let cells = (b.x - a.x).abs() + (b.y - a.y).abs();
    let levels = PROBE_LEVELS.min(cells.max(1.0).log2() as u32);
    for level in 1..=levels {
        let parts = 1u32 << level;
        for k in (1..parts).step_by(2) {
            probes += 1;
            let t = k as f64 / parts as f64;
            let (x, y) = (a.x + (b.x - a.x) * t, a.y + (b.y - a.y) * t);
            if x.fract() != 0.0 && y.fract() != 0.0 && checker.is_obstacle(x.floor() as i64, y.floor() as i64) {
                return (true, probes);
            }
        }
    }
    (false, probes)
}

/// The exact optimum from `start` to `goal`, `Ok(None)` when no path exists, or an error when
/// the search exceeds [`OPTIMUM_WORK`].
pub fn optimal_path(
    checker: &CollisionChecker,
    start: Point,
    goal: Point,
) -> Result<Option<Optimum>, OptimumTooCostly> {
    optimal_path_within(checker, start, goal, OPTIMUM_WORK)
}

/// The exact optimum with a budget of `max_work` node pairs examined.
///
/// Shortest paths among polygonal obstacles bend only at convex corners, so the visibility graph
/// over the start, the goal and the convex corners holds an optimal path. Edges are tested lazily
/// (only when they would improve a node) and only between mutual tangents, which keeps the
/// search fast on cluttered maps.
pub fn optimal_path_within(
    checker: &CollisionChecker,
    start: Point,
    goal: Point,
    max_work: u64,
) -> Result<Option<Optimum>, OptimumTooCostly> {
    if !checker.point_free(start) || !checker.point_free(goal) {
        return Ok(None);
    }
    let mut nodes: Vec<(Point, Option<Corner>)> = vec![(start, None), (goal, None)];
    nodes.extend(corners(checker).into_iter().map(|c| (c.p, Some(c))));
    let n = nodes.len();
    let mut g = vec![f64::INFINITY; n];
    let mut parent = vec![u32::MAX; n];
    let mut closed = vec![false; n];
    let mut open = BinaryHeap::new();
    g[0] = 0.0;
    open.push(Open { f: start.distance(goal), node: 0 });
    let mut work = 0u64;
    while let Some(Open { node: u, .. }) = open.pop() {
        let u = u as usize;
        if closed[u] {
            continue;
        }
        closed[u] = true;
        if work > max_work {
            return Err(OptimumTooCostly { corners: n - 2, limit: max_work });
        }
        if u == 1 {
            let mut path = vec![goal];
            let mut at = 1usize;
            while parent[at] != u32::MAX {
                at = parent[at] as usize;
                path.push(nodes[at].0);
            }
            path.reverse();
            return Ok(Some(Optimum { cost: g[1], path }));
        }
        let (pu, cu) = nodes[u];
        work += n as u64;
        for v in 1..n {
            if closed[v] {
                continue;
            }
            let (pv, cv) = nodes[v];
            let tentative = g[u] + pu.distance(pv);
            // Through v costs at least this: no better than the goal's path so far, or v's own.
            if tentative >= g[v] || tentative + pv.distance(goal) >= g[1] {
                continue;
            }
            let d = Point::new(pv.x - pu.x, pv.y - pu.y);
            if cu.is_some_and(|c| !c.tangent(d)) || cv.is_some_and(|c| !c.tangent(d)) {
                continue;
            }
            // Most corner pairs of a large map do not see each other: a few probes prove that
            // cheaply; the rest walk the cells they cross, counted so the budget bounds time.
            let (blocked, probes) = probed_blocked(checker, pu, pv);
            work += PROBE_WORK * probes;
            if blocked {
                continue;
            }
            work += SEGMENT_WORK_PER_CELL * (d.x.abs() + d.y.abs() + 1.0) as u64;
            if checker.segment_free(pu, pv) {
                g[v] = tentative;
                parent[v] = u as u32;
                open.push(Open { f: tentative + pv.distance(goal), node: v as u32 });
            }
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use lodestar_world::Grid;

    #[test]
    fn open_map_is_straight_line() {
        let c = CollisionChecker::new(&Grid::new(50, 50));
        let o = optimal_path(&c, Point::new(1.5, 1.5), Point::new(40.5, 30.5)).unwrap().unwrap();
        assert!((o.cost - Point::new(1.5, 1.5).distance(Point::new(40.5, 30.5))).abs() < 1e-9);
        assert_eq!(o.path.len(), 2);
    }

    #[test]
    fn wall_forces_bend_at_its_corner() {
        // A wall x in [10, 12), y in [0, 40) on a 50×50 map; the path bends at (12, 40) or (10, 40).
        let mut g = Grid::new(50, 50);
        g.fill_rect(10, 0, 12, 40, true);
        let c = CollisionChecker::new(&g);
        let (s, t) = (Point::new(5.0, 5.0), Point::new(20.0, 5.0));
        let o = optimal_path(&c, s, t).unwrap().unwrap();
        let want = s.distance(Point::new(10.0, 40.0)) + 2.0 + Point::new(12.0, 40.0).distance(t);
        assert!((o.cost - want).abs() < 1e-9, "{} vs {want}", o.cost);
    }

    #[test]
    fn unreachable_is_none() {
        let mut g = Grid::new(20, 20);
        g.fill_rect(10, 0, 11, 20, true);
        let c = CollisionChecker::new(&g);
        assert!(optimal_path(&c, Point::new(2.5, 2.5), Point::new(15.5, 2.5)).unwrap().is_none());
    }

    #[test]
    fn a_map_of_many_corners_stops_at_the_budget() {
        // Every other cell of every other row an obstacle: 4 convex corners each (fewer on the
        // map's edge, which is obstacle too), about 40,000 in all.
        let mut g = Grid::new(200, 200);
        for y in (1..200).step_by(2) {
            for x in (1..200).step_by(2) {
                g.set(x, y, true);
            }
        }
        let c = CollisionChecker::new(&g);
        let e = optimal_path_within(&c, Point::new(0.5, 0.5), Point::new(198.5, 198.5), 1_000_000).unwrap_err();
        assert_eq!(e, OptimumTooCostly { corners: 39_601, limit: 1_000_000 });
        assert!(e.to_string().contains("39601 convex corners"), "{e}");
    }
}

//! Post-processing that keeps a predicted region useful to a planner: join start and goal
//! through the fewest free cells outside the region, and drop the parts a path from the start
//! cannot reach. Deterministic (a 0-1 breadth-first search with a fixed neighbour order), and
//! documented in the README's "Inference" section; the evaluator reports connectivity with and
//! without it.

use crate::{Grid, Point, RegionMask};
use std::collections::VecDeque;

/// How a predicted region is post-processed before a planner samples it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Repair {
    /// The thresholded prediction as it is.
    #[default]
    None,
    /// [`connect_region`]: bridge start and goal, keep their component.
    Connect,
}

impl Repair {
    pub fn apply(self, region: &RegionMask, grid: &Grid, start: Point, goal: Point) -> RegionMask {
        match self {
            Self::None => region.clone(),
            Self::Connect => connect_region(region, grid, start, goal),
        }
    }
}

/// The region with a bridge of the fewest free cells outside it that joins the start's cell to
/// the goal's (4-connected, through free cells, which is how the collision rules connect free
/// space), widened to the bridge pixels' 3×3 neighbourhoods, less every part that does not touch
/// that joined component. A region that already
/// joins them only loses its stray parts; start and goal in different components of the map
/// leave the region as it is.
pub fn connect_region(region: &RegionMask, grid: &Grid, start: Point, goal: Point) -> RegionMask {
    let (w, h) = (grid.width() as usize, grid.height() as usize);
    let cell = |p: Point| {
        let (x, y) = p.cell();
        let inside = x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h;
        inside.then(|| y as usize * w + x as usize).filter(|&i| !grid.is_obstacle((i % w) as i64, (i / w) as i64))
    };
    let (Some(s), Some(g)) = (cell(start), cell(goal)) else {
        return region.clone();
    };
    let mut inside = region.to_map_cells(grid);
    inside[s] = true;
    inside[g] = true;
    let obstacle = grid.cells();
    let neighbours = |i: usize| {
        let (x, y) = (i % w, i / w);
        [(x > 0).then(|| i - 1), (x + 1 < w).then(|| i + 1), (y > 0).then(|| i - w), (y + 1 < h).then(|| i + w)]
            .into_iter()
            .flatten()
            .filter(|&n| !obstacle[n])
    };
    // 0-1 BFS from the start: entering a region cell costs 0, any other free cell 1.
    let mut cost = vec![u32::MAX; w * h];
    let mut parent = vec![u32::MAX; w * h];
    let mut queue = VecDeque::from([s]);
    cost[s] = 0;
    while let Some(i) = queue.pop_front() {
        if i == g {
            break;
        }
        for n in neighbours(i) {
            let c = cost[i] + !inside[n] as u32;
            if c < cost[n] {
                cost[n] = c;
                parent[n] = i as u32;
                if inside[n] { queue.push_front(n) } else { queue.push_back(n) }
            }
        }
    }
    if cost[g] == u32::MAX {
        return region.clone();
    }
    let mut bridge = Vec::new();
    let mut i = g;
    while i != s {
        if !inside[i] {
            bridge.push(i);
        }
        inside[i] = true;
        i = parent[i] as usize;
    }
    // Keep the component of the start (which now holds the goal).
    let mut kept = vec![false; w * h];
    let mut stack = vec![s];
    kept[s] = true;
    while let Some(i) = stack.pop() {
        for n in neighbours(i) {
            if inside[n] && !kept[n] {
                kept[n] = true;
                stack.push(n);
            }
        }
    }
    let size = region.size() as usize;
    let mut bits = RegionMask::from_map_cells(grid.width(), grid.height(), &kept, region.size()).bits().to_vec();
    let pixel = |i: usize| ((i % w) * size / w, (i / w) * size / h);
    // The bridge is one cell wide; its pixels and their 8 neighbours make it a passage a
    // sampling planner finds (a one-cell channel costs RRT thousands of rejected extensions).
    for &i in &bridge {
        let (x, y) = pixel(i);
        for ny in y.saturating_sub(1)..(y + 2).min(size) {
            for nx in x.saturating_sub(1)..(x + 2).min(size) {
                bits[ny * size + nx] = true;
            }
        }
    }
    RegionMask::from_bits(region.size(), bits).expect("size² bits")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whether start and goal are 4-connected through the region's free cells.
    fn joined(region: &RegionMask, grid: &Grid, s: Point, g: Point) -> bool {
        let w = grid.width() as usize;
        let mut inside = region.to_map_cells(grid);
        let idx = |p: Point| p.cell().1 as usize * w + p.cell().0 as usize;
        inside[idx(s)] = true;
        inside[idx(g)] = true;
        let mut seen = vec![false; inside.len()];
        let mut stack = vec![idx(s)];
        seen[idx(s)] = true;
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            for (nx, ny) in [(x.wrapping_sub(1), y), (x + 1, y), (x, y.wrapping_sub(1)), (x, y + 1)] {
                if nx < w && ny < grid.height() as usize && inside[ny * w + nx] && !seen[ny * w + nx] {
                    seen[ny * w + nx] = true;
                    stack.push(ny * w + nx);
                }
            }
        }
        seen[idx(g)]
    }

    #[test]
    fn a_broken_region_is_bridged_and_its_strays_dropped() {
        let mut grid = Grid::new(64, 64);
        for y in 10..54 {
            grid.set(32, y, true);
        }
        let (s, g) = (Point::new(5.5, 30.5), Point::new(58.5, 30.5));
        // Two pieces of a straight band with a gap at the wall, and a stray blob in a corner.
        let mut bits = vec![false; 64 * 64];
        for x in (2..28).chain(37..62) {
            for y in 28..33 {
                bits[y * 64 + x] = true;
            }
        }
        for y in 58..62 {
            for x in 2..6 {
                bits[y * 64 + x] = true;
            }
        }
        let broken = RegionMask::from_bits(64, bits).unwrap();
        assert!(!joined(&broken, &grid, s, g));
        let fixed = connect_region(&broken, &grid, s, g);
        assert!(joined(&fixed, &grid, s, g));
        assert!(!fixed.get(3, 60), "the stray blob is dropped");
        // The bridge goes round the wall's end: a few dozen pixels (widened), not a flood.
        let added = fixed.count() as i64 - broken.count() as i64;
        assert!(added > 0 && added < 240, "{added} pixels added");
        // Deterministic; a joined region stays joined and gains nothing.
        assert!(connect_region(&broken, &grid, s, g) == fixed);
        let again = connect_region(&fixed, &grid, s, g);
        assert!(joined(&again, &grid, s, g) && again.count() <= fixed.count());
    }

    #[test]
    fn apart_start_and_goal_leave_the_region_as_it_is() {
        let mut grid = Grid::new(32, 32);
        for y in 0..32 {
            grid.set(16, y, true);
        }
        let r = RegionMask::from_bits(32, (0..32 * 32).map(|i| i % 5 == 0).collect()).unwrap();
        assert_eq!(connect_region(&r, &grid, Point::new(3.5, 3.5), Point::new(28.5, 3.5)), r);
    }
}

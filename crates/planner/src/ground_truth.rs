//! Ground truth for one task: the union of many independent RRT paths.

use crate::collision::CollisionChecker;
use crate::rrt::{RrtOptions, RrtWorkspace, rrt_in};
use lodestar_world::rng::stream;
use lodestar_world::{Point, RegionMask};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How the ground-truth region of a task is made.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundTruthOptions {
    /// Independent RRT runs per task (the paper: 50).
    pub runs: u32,
    pub rrt: RrtOptions,
}

impl Default for GroundTruthOptions {
    fn default() -> Self {
        Self { runs: 50, rrt: RrtOptions::default() }
    }
}

/// The successful paths of a task's runs.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    pub polylines: Vec<Vec<Point>>,
    pub runs: u32,
    pub failures: u32,
}

impl GroundTruth {
    /// The region at `size × size`: every cell a path crosses.
    pub fn region(&self, map_w: u32, map_h: u32, size: u32, line_width: u32) -> RegionMask {
        RegionMask::from_polylines(&self.polylines, map_w, map_h, size, line_width)
    }

    /// The cost of the shortest path, shortcut ([`shortcut_cost`]): an upper bound of the
    /// optimum, usually within a few percent of it (`None` when every run failed).
    pub fn upper_bound(&self, checker: &CollisionChecker) -> Option<f64> {
        let length = |p: &Vec<Point>| p.windows(2).map(|w| w[0].distance(w[1])).sum::<f64>();
        let shortest = self.polylines.iter().min_by(|a, b| length(a).total_cmp(&length(b)))?;
        Some(shortcut_cost(checker, shortest))
    }
}

/// The length of a collision-free polyline after a greedy shortcut: from each kept point, go
/// straight to the last point of the run of later points it sees. One segment check per point,
/// and never longer than the polyline (each skipped stretch is replaced by its chord).
pub fn shortcut_cost(checker: &CollisionChecker, path: &[Point]) -> f64 {
    let Some(&first) = path.first() else { return 0.0 };
    let (mut cost, mut anchor, mut last) = (0.0, first, first);
    for &p in &path[1..] {
        if !checker.segment_free(anchor, p) {
            // `last` sees `p`: they are consecutive points of the free polyline.
            cost += anchor.distance(last);
            anchor = last;
        }
        last = p;
    }
    cost + anchor.distance(last)
}

/// Runs `opts.runs` RRTs for one task; run `r` draws from `stream(seed, [stream_path…, r])`, so
/// the result depends only on its coordinates.
pub fn ground_truth(
    checker: &CollisionChecker,
    start: Point,
    goal: Point,
    opts: &GroundTruthOptions,
    seed: u64,
    stream_path: &[u64],
) -> GroundTruth {
    let mut path = stream_path.to_vec();
    path.push(0);
    let mut polylines = Vec::with_capacity(opts.runs as usize);
    let mut workspace = RrtWorkspace::new(checker);
    for r in 0..opts.runs {
        *path.last_mut().expect("pushed") = r as u64;
        let result = rrt_in(&mut workspace, checker, start, goal, &opts.rrt, false, &mut stream(seed, &path));
        if let Some(p) = result.path {
            polylines.push(p);
        }
    }
    let failures = opts.runs - polylines.len() as u32;
    GroundTruth { polylines, runs: opts.runs, failures }
}

/// [`ground_truth`] for many tasks of one map on the rayon pool; task `i` uses
/// `stream_path + [i]`. The output order is the task order, whatever the thread count.
pub fn ground_truth_tasks(
    checker: &CollisionChecker,
    tasks: &[(Point, Point)],
    opts: &GroundTruthOptions,
    seed: u64,
    stream_path: &[u64],
) -> Vec<GroundTruth> {
    per_task(tasks, stream_path, |&(s, g), path| ground_truth(checker, s, g, opts, seed, path))
}

/// `work(task i, stream_path + [i])` for every task on the rayon pool, in task order whatever
/// the thread count.
pub(crate) fn per_task<T: Sync, R: Send>(
    tasks: &[T],
    stream_path: &[u64],
    work: impl Fn(&T, &[u64]) -> R + Sync,
) -> Vec<R> {
    tasks
        .par_iter()
        .enumerate()
        .map(|(i, task)| {
            let mut p = stream_path.to_vec();
            p.push(i as u64);
            work(task, &p)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optimal_path;
    use lodestar_world::{MapFamily, TaskOptions, sample_tasks};

    #[test]
    fn the_shortcut_bounds_the_optimum_from_above_and_the_path_from_below() {
        for family in MapFamily::ALL {
            let grid = family.generate(201, 201, &mut stream(40, &[family as u64]));
            let checker = CollisionChecker::new(&grid);
            let opts = TaskOptions { min_tasks: 3, max_tasks: 3, ..TaskOptions::default() };
            for t in sample_tasks(&grid, &opts, &mut stream(40, &[family as u64, 1])).unwrap() {
                let truth = ground_truth(&checker, t.start, t.goal, &GroundTruthOptions::default(), 40, &[1]);
                let exact = optimal_path(&checker, t.start, t.goal).unwrap().unwrap().cost;
                let upper = truth.upper_bound(&checker).expect("some run succeeds");
                let shortest = truth
                    .polylines
                    .iter()
                    .map(|p| p.windows(2).map(|w| w[0].distance(w[1])).sum::<f64>())
                    .fold(f64::INFINITY, f64::min);
                assert!(upper >= exact - 1e-9, "{family}: shortcut {upper} below the optimum {exact}");
                assert!(upper <= shortest + 1e-9, "{family}: shortcut {upper} above the path {shortest}");
            }
        }
        // A detour around nothing collapses to the straight line.
        let checker = CollisionChecker::new(&lodestar_world::Grid::new(50, 50));
        let detour = [Point::new(5.0, 5.0), Point::new(25.0, 40.0), Point::new(45.0, 5.0)];
        assert!((shortcut_cost(&checker, &detour) - 40.0).abs() < 1e-12);
    }
}

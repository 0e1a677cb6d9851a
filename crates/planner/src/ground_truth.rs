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
    tasks
        .par_iter()
        .enumerate()
        .map(|(i, &(s, g))| {
            let mut p = stream_path.to_vec();
            p.push(i as u64);
            ground_truth(checker, s, g, opts, seed, &p)
        })
        .collect()
}

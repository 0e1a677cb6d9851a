//! The measurements: connectivity of a region (paper and strict), IoU and Dice, and the RRT*
//! comparison (first path; time, nodes and iterations to (1+ε)·c*). Every planner run draws from
//! its own seeded stream, so parallelism never changes a number; each run's clock is its own
//! thread's, so timings are comparable.

use crate::config::EvaluationConfig;
use crate::tasks::EvalTask;
use lodestar_planner::{
    CollisionChecker, PlanResult, RrtOptions, RrtStarOptions, Sampler, optimal_path, rrt, rrt_star,
};
use lodestar_world::rng::stream;
use lodestar_world::{Grid, Point, RegionMask};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Where heuristic samples come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Plain RRT*, uniform samples.
    Uniform,
    /// The generator's region.
    Predicted,
    /// The ground-truth region: the upper bound.
    Oracle,
    /// A straight start–goal corridor: the floor.
    Corridor,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Self::Uniform => "uniform",
            Self::Predicted => "predicted",
            Self::Oracle => "oracle",
            Self::Corridor => "corridor",
        }
    }
}

/// The straight corridor from start to goal, `width` model pixels wide.
pub fn corridor(task: &EvalTask, size: u32, width: u32) -> RegionMask {
    let (w, h) = (task.grid.width(), task.grid.height());
    RegionMask::from_polylines(&[vec![task.start, task.goal]], w, h, size, width)
}

/// The region at map resolution, ignoring the map (`strict = false`) or restricted to its free
/// cells (`strict = true`); the start and goal cells are always in.
pub fn region_cells(region: &RegionMask, grid: &Grid, start: Point, goal: Point, strict: bool) -> Vec<bool> {
    let mut cells =
        if strict { region.to_map_cells(grid) } else { region.to_map_cells(&Grid::new(grid.width(), grid.height())) };
    for p in [start, goal] {
        let (x, y) = p.cell();
        if x >= 0 && y >= 0 && (x as u32) < grid.width() && (y as u32) < grid.height() {
            cells[(y as u32 * grid.width() + x as u32) as usize] = true;
        }
    }
    cells
}

/// Indices of the free region cells heuristic RRT* samples from.
pub fn sampling_cells(region: &RegionMask, grid: &Grid) -> Vec<u32> {
    region.to_map_cells(grid).iter().enumerate().filter(|(_, b)| **b).map(|(i, _)| i as u32).collect()
}

fn rrt_options(c: &EvaluationConfig, iterations: u32) -> RrtOptions {
    RrtOptions { step: c.step, goal_bias: c.goal_bias, goal_radius: c.goal_radius, max_iterations: iterations }
}

/// Connectivity of a region for a task, both ways: (paper, strict). RRT runs in the region
/// treated as the free space; success if it reaches the goal within the cap.
pub fn connectivity(region: &RegionMask, task: &EvalTask, c: &EvaluationConfig, seed_path: &[u64]) -> (bool, bool) {
    let run = |strict: bool| {
        let cells = region_cells(region, &task.grid, task.start, task.goal, strict);
        let free_space = Grid::from_cells(task.grid.width(), task.grid.height(), cells.iter().map(|b| !b).collect())
            .expect("same size");
        let checker = CollisionChecker::new(&free_space);
        let mut path = seed_path.to_vec();
        path.push(strict as u64);
        let mut rng = stream(c.seed, &path);
        rrt(&checker, task.start, task.goal, &rrt_options(c, c.connectivity_iterations), false, &mut rng).solved()
    };
    (run(false), run(true))
}

/// What one RRT* run reached.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunOutcome {
    /// First path: cost / c*, seconds, nodes, iterations.
    pub first: Option<Reach>,
    /// Per ε (in config order): when the cost first got within (1+ε)·c*.
    pub near_optimal: Vec<Option<Reach>>,
    /// (seconds, cost / c*) at every improvement: the convergence curve.
    pub curve: Vec<(f64, f64)>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Reach {
    pub cost_ratio: f64,
    pub seconds: f64,
    pub nodes: u32,
    pub iterations: u32,
}

fn outcome(r: &PlanResult, optimum: f64, epsilons: &[f64]) -> RunOutcome {
    let reach = |i: &lodestar_planner::Improvement| Reach {
        cost_ratio: i.cost / optimum,
        seconds: i.seconds,
        nodes: i.nodes,
        iterations: i.iteration,
    };
    RunOutcome {
        first: r.history.first().map(reach),
        near_optimal: epsilons.iter().map(|e| r.first_at_or_below((1.0 + e) * optimum + 1e-9).map(reach)).collect(),
        curve: r.history.iter().map(|i| (i.seconds, i.cost / optimum)).collect(),
    }
}

/// One task of the RRT* comparison: c* and the runs of every method.
#[derive(Debug, Clone)]
pub struct TaskRuns {
    pub task: usize,
    pub optimum: f64,
    pub runs: Vec<(Method, Vec<RunOutcome>)>,
}

/// Runs the comparison: for each task (with an optimum), `runs` RRT* runs per method, in
/// parallel over (task, method, run), each seeded by (seed, task, method, run).
pub fn rrt_star_comparison(
    tasks: &[EvalTask],
    chosen: &[usize],
    regions: &dyn Fn(usize, Method) -> Option<RegionMask>,
    methods: &[Method],
    c: &EvaluationConfig,
) -> Vec<TaskRuns> {
    let optima: Vec<Option<f64>> = chosen
        .par_iter()
        .map(|&t| optimal_path(&CollisionChecker::new(&tasks[t].grid), tasks[t].start, tasks[t].goal).map(|o| o.cost))
        .collect();
    let jobs: Vec<(usize, Method, Vec<u32>)> = chosen
        .iter()
        .enumerate()
        .filter(|(i, _)| optima[*i].is_some())
        .flat_map(|(i, &t)| {
            methods.iter().filter_map(move |&m| {
                let cells = match m {
                    Method::Uniform => Vec::new(),
                    _ => sampling_cells(&regions(t, m)?, &tasks[t].grid),
                };
                Some((i, m, cells))
            })
        })
        .collect();
    let runs: Vec<Vec<RunOutcome>> = jobs
        .par_iter()
        .map(|(i, m, cells)| {
            let t = chosen[*i];
            let task = &tasks[t];
            let optimum = optima[*i].expect("filtered");
            let checker = CollisionChecker::new(&task.grid);
            let sampler = match m {
                // An empty region leaves heuristic RRT* uniform.
                Method::Uniform => Sampler::Uniform,
                _ if cells.is_empty() => Sampler::Uniform,
                _ => Sampler::Region { cells, mu: c.mu },
            };
            let star =
                RrtStarOptions { stop_at_cost: Some((1.0 + c.tightest_epsilon()) * optimum), ..Default::default() };
            (0..c.runs)
                .into_par_iter()
                .map(|r| {
                    let mut rng = stream(c.seed, &[0x5252_5453, t as u64, *m as u64, r as u64]);
                    let res = rrt_star(
                        &checker,
                        task.start,
                        task.goal,
                        &rrt_options(c, c.rrt_star_iterations),
                        &star,
                        &sampler,
                        false,
                        &mut rng,
                    );
                    outcome(&res, optimum, &c.epsilons)
                })
                .collect()
        })
        .collect();
    let mut out: Vec<TaskRuns> = Vec::new();
    for ((i, m, _), r) in jobs.into_iter().zip(runs) {
        if out.last().map(|x| x.task) != Some(chosen[i]) {
            out.push(TaskRuns { task: chosen[i], optimum: optima[i].expect("filtered"), runs: Vec::new() });
        }
        out.last_mut().expect("pushed").runs.push((m, r));
    }
    out
}

/// Median and quartiles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quartiles {
    pub q1: f64,
    pub median: f64,
    pub q3: f64,
    pub n: usize,
}

pub fn quartiles(values: &[f64]) -> Option<Quartiles> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let pos = q * (v.len() - 1) as f64;
        let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
        v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
    };
    Some(Quartiles { q1: at(0.25), median: at(0.5), q3: at(0.75), n: v.len() })
}

/// The geometric mean of positive ratios.
pub fn geometric_mean(ratios: &[f64]) -> Option<f64> {
    let v: Vec<f64> = ratios.iter().copied().filter(|r| r.is_finite() && *r > 0.0).collect();
    (!v.is_empty()).then(|| (v.iter().map(|r| r.ln()).sum::<f64>() / v.len() as f64).exp())
}

//! The measurements: connectivity of a region (paper and strict), IoU and Dice, and the RRT*
//! comparison (first path; time, nodes and iterations to (1+ε)·c*). Every planner run draws from
//! its own seeded stream, so parallelism never changes a number; each run's clock is its own
//! thread's, so timings are comparable.

use crate::config::EvaluationConfig;
use crate::tasks::EvalTask;
use lodestar_planner::{
    CollisionChecker, PlanResult, RegionCells, RrtOptions, RrtStarOptions, Sampler, default_range, optimal_path, rrt,
    rrt_star,
};
use lodestar_world::rng::stream;
use lodestar_world::{Grid, Point, RegionMask};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// A region heuristic planners sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RegionSource {
    /// The generator's region.
    Predicted,
    /// The ground-truth region: the upper bound.
    Oracle,
    /// A straight start–goal corridor: the floor.
    Corridor,
}

impl RegionSource {
    pub fn name(self) -> &'static str {
        match self {
            Self::Predicted => "predicted",
            Self::Oracle => "oracle",
            Self::Corridor => "corridor",
        }
    }
}

/// One planner of the RRT* comparison. The `*Paper` methods are the paper's setting (RRT*, step
/// `evaluation.step`, radius capped at it); the others plan at the range (OMPL's rule unless
/// `evaluation.range` is set), with the Karaman–Frazzoli radius capped at the range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// RRT*, uniform samples, at the range.
    Uniform,
    /// Informed RRT*, uniform samples, at the range.
    Informed,
    /// RRT*, uniform samples, at the paper's step: the paper's baseline.
    UniformPaper,
    /// Heuristic RRT* with the generator's region at the paper's step and μ: the paper's method.
    PredictedPaper,
    /// Heuristic Informed RRT* with the generator's region at the range: lodestar's method.
    Predicted,
    /// Heuristic RRT* with the ground-truth region, the paper's setting.
    OraclePaper,
    /// Heuristic Informed RRT* with the ground-truth region at the range.
    Oracle,
    /// Heuristic Informed RRT* with a straight corridor at the range: the floor.
    Corridor,
}

impl Method {
    pub const ALL: [Method; 8] = [
        Self::Uniform,
        Self::Informed,
        Self::UniformPaper,
        Self::PredictedPaper,
        Self::Predicted,
        Self::OraclePaper,
        Self::Oracle,
        Self::Corridor,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Uniform => "uniform",
            Self::Informed => "informed",
            Self::UniformPaper => "uniform_paper",
            Self::PredictedPaper => "predicted_paper",
            Self::Predicted => "predicted",
            Self::OraclePaper => "oracle_paper",
            Self::Oracle => "oracle",
            Self::Corridor => "corridor",
        }
    }

    pub fn by_name(name: &str) -> Option<Method> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The region it samples, `None` for the uniform planners.
    pub fn region(self) -> Option<RegionSource> {
        match self {
            Self::Uniform | Self::Informed | Self::UniformPaper => None,
            Self::PredictedPaper | Self::Predicted => Some(RegionSource::Predicted),
            Self::OraclePaper | Self::Oracle => Some(RegionSource::Oracle),
            Self::Corridor => Some(RegionSource::Corridor),
        }
    }

    /// The paper's setting (step 5, plain RRT*) rather than the range.
    pub fn paper(self) -> bool {
        matches!(self, Self::UniformPaper | Self::PredictedPaper | Self::OraclePaper)
    }

    pub fn informed(self) -> bool {
        matches!(self, Self::Informed | Self::Predicted | Self::Oracle | Self::Corridor)
    }

    /// The baseline of the paper's own speedup figure, for the paper-setting heuristics.
    pub fn paper_baseline(self) -> Option<Method> {
        matches!(self, Self::PredictedPaper | Self::OraclePaper).then_some(Self::UniformPaper)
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

fn rrt_options(c: &EvaluationConfig, iterations: u32) -> RrtOptions {
    RrtOptions { step: c.step, goal_bias: c.goal_bias, goal_radius: c.goal_radius, max_iterations: iterations }
}

/// A method's planner settings on a map.
fn method_options(c: &EvaluationConfig, m: Method, grid: &Grid) -> RrtOptions {
    if m.paper() {
        return rrt_options(c, c.paper_iterations);
    }
    let step = c.range.unwrap_or_else(|| default_range(grid.width(), grid.height()));
    RrtOptions { step, ..rrt_options(c, c.rrt_star_iterations) }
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
    /// What the whole run spent (its cost ratio is the final one, infinite without a path): a
    /// miss counts as this much, a lower bound of what reaching would have cost.
    pub spent: Reach,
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
        spent: Reach {
            cost_ratio: r.cost.map_or(f64::INFINITY, |c| c / optimum),
            seconds: r.seconds,
            nodes: r.nodes,
            iterations: r.iterations,
        },
        curve: r.history.iter().map(|i| (i.seconds, i.cost / optimum)).collect(),
    }
}

/// One task of the RRT* comparison: c* and the runs of every method.
#[derive(Debug, Clone)]
pub struct TaskRuns {
    pub task: usize,
    pub optimum: f64,
    /// c* over the straight-line distance: a task is hard at 1.05 or more (TransPath's split).
    pub detour: f64,
    pub runs: Vec<(Method, Vec<RunOutcome>)>,
}

impl TaskRuns {
    pub fn of(&self, m: Method) -> &[RunOutcome] {
        self.runs.iter().find(|r| r.0 == m).map(|r| r.1.as_slice()).unwrap_or(&[])
    }

    pub fn hard(&self) -> bool {
        self.detour >= HARD_DETOUR
    }
}

/// TransPath's hardness split: c* / straight-line distance at or above this is a hard task.
pub const HARD_DETOUR: f64 = 1.05;

/// Runs the comparison: for each task (with an optimum), `runs` RRT* runs per method, in
/// parallel over (task, method, run), each seeded by (seed, task, method, run). `progress` is
/// called once per finished run.
pub fn rrt_star_comparison(
    tasks: &[EvalTask],
    chosen: &[usize],
    regions: &(dyn Fn(usize, RegionSource) -> Option<RegionMask> + Sync),
    methods: &[Method],
    c: &EvaluationConfig,
    progress: &(dyn Fn() + Sync),
) -> Vec<TaskRuns> {
    // One checker per task, shared by its optimum and every method's runs.
    let checkers: Vec<CollisionChecker> = chosen.par_iter().map(|&t| CollisionChecker::new(&tasks[t].grid)).collect();
    let optima: Vec<Option<f64>> = chosen
        .par_iter()
        .zip(&checkers)
        .map(|(&t, checker)| match optimal_path(checker, tasks[t].start, tasks[t].goal) {
            Ok(o) => o.map(|o| o.cost),
            Err(e) => {
                // Without c* the task has no near-optimal target: it leaves the comparison.
                tracing::warn!(task = %tasks[t].name, "left out of the RRT* comparison: {e}");
                None
            }
        })
        .collect();
    // Each region is rasterised and sorted for its task once, outside every run's clock.
    let sources: Vec<RegionSource> = {
        let mut s: Vec<_> = methods.iter().filter_map(|m| m.region()).collect();
        s.sort();
        s.dedup();
        s
    };
    let cells: Vec<Vec<(RegionSource, Option<RegionCells>)>> = chosen
        .par_iter()
        .enumerate()
        .map(|(i, &t)| {
            if optima[i].is_none() {
                return Vec::new();
            }
            let task = &tasks[t];
            sources
                .iter()
                .map(|&src| {
                    let region = regions(t, src)
                        .map(|r| RegionCells::new(r.free_cells(&task.grid), task.grid.width(), task.start, task.goal));
                    (src, region)
                })
                .collect()
        })
        .collect();
    let jobs: Vec<(usize, Method)> = chosen
        .iter()
        .enumerate()
        .filter(|(i, _)| optima[*i].is_some())
        .flat_map(|(i, _)| {
            let cells = &cells[i];
            methods
                .iter()
                .copied()
                .filter(move |m| match m.region() {
                    None => true,
                    // A method whose region the set lacks (the oracle on imported maps) is left out.
                    Some(src) => cells.iter().any(|(s, r)| *s == src && r.is_some()),
                })
                .map(move |m| (i, m))
        })
        .collect();
    let runs: Vec<Vec<RunOutcome>> = jobs
        .par_iter()
        .map(|&(i, m)| {
            let t = chosen[i];
            let task = &tasks[t];
            let optimum = optima[i].expect("filtered");
            let checker = &checkers[i];
            let region = m.region().and_then(|src| cells[i].iter().find(|(s, _)| *s == src)).and_then(|r| r.1.as_ref());
            let sampler = match region {
                // An empty region leaves heuristic RRT* uniform.
                Some(region) if !region.is_empty() => Sampler::Region { region, mu: c.mu },
                _ => Sampler::Uniform,
            };
            let star = RrtStarOptions {
                stop_at_cost: Some((1.0 + c.tightest_epsilon()) * optimum),
                time_limit: c.rrt_star_seconds,
                informed: m.informed(),
                ..Default::default()
            };
            let opts = method_options(c, m, &task.grid);
            (0..c.runs)
                .into_par_iter()
                .map(|r| {
                    let mut rng = stream(c.seed, &[0x5252_5453, t as u64, m as u64, r as u64]);
                    let res = rrt_star(checker, task.start, task.goal, &opts, &star, &sampler, false, &mut rng);
                    progress();
                    outcome(&res, optimum, &c.epsilons)
                })
                .collect()
        })
        .collect();
    let mut out: Vec<TaskRuns> = Vec::new();
    for ((i, m), r) in jobs.into_iter().zip(runs) {
        if out.last().map(|x| x.task) != Some(chosen[i]) {
            let task = &tasks[chosen[i]];
            let optimum = optima[i].expect("filtered");
            let detour = optimum / task.start.distance(task.goal).max(1e-12);
            out.push(TaskRuns { task: chosen[i], optimum, detour, runs: Vec::new() });
        }
        out.last_mut().expect("pushed").runs.push((m, r));
    }
    out
}

/// Quartiles of a failure-aware sample: a run that missed (`None`) is slower than every run
/// that reached, so a quartile that falls on a miss is `None` ("not reached").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Censored {
    pub q1: Option<f64>,
    pub median: Option<f64>,
    pub q3: Option<f64>,
    pub runs: usize,
    pub reached: usize,
}

pub fn censored(values: &[Option<f64>]) -> Option<Censored> {
    if values.is_empty() {
        return None;
    }
    let mut v: Vec<f64> = values.iter().map(|x| x.unwrap_or(f64::INFINITY)).collect();
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let pos = q * (v.len() - 1) as f64;
        let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
        let x = if lo == hi { v[lo] } else { v[lo] + (v[hi] - v[lo]) * (pos - lo as f64) };
        x.is_finite().then_some(x)
    };
    Some(Censored {
        q1: at(0.25),
        median: at(0.5),
        q3: at(0.75),
        runs: v.len(),
        reached: values.iter().filter(|x| x.is_some()).count(),
    })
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

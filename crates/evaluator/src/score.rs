//! The measurements: connectivity of a region (paper and strict), IoU and Dice, and the RRT*
//! comparison (first path; time, nodes and iterations to (1+ε)·c*). Every planner run draws from
//! its own seeded stream, so parallelism never changes a number; each run's clock is its own
//! thread's, so timings are comparable.

use crate::config::EvaluationConfig;
use crate::tasks::EvalTask;
use lodestar_planner::{
    Arrival, CollisionChecker, PlanResult, PointPlanner, PointQuery, QUERY_WORK, RegionCells, RrtOptions,
    RrtStarOptions, RrtStarRun, Sampler, default_range, optimal_path, plan_point, rrt, rrt_star,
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
    /// `predicted` end to end: the task's prediction (batch 1, one thread, model loaded, its
    /// post-processing included), then the planner. Derived from `predicted`'s runs.
    PredictedEndToEnd,
    /// `predicted_paper` end to end, the same way.
    PredictedPaperEndToEnd,
    /// Plan while predicting, end to end: uniform Informed RRT* from the first moment, sampling
    /// the region once the run's clock passes the task's prediction latency (the prediction runs
    /// on another core, as `lodestar plan --checkpoint` does). The switch follows the clock, so
    /// its nodes and iterations vary between reruns like every time.
    PredictedConcurrent,
    /// The exact planner (visibility graph + A* within its work budget, else Informed RRT*,
    /// timed whole): the answer for a point robot.
    Exact,
}

impl Method {
    pub const ALL: [Method; 12] = [
        Self::Uniform,
        Self::Informed,
        Self::UniformPaper,
        Self::PredictedPaper,
        Self::Predicted,
        Self::OraclePaper,
        Self::Oracle,
        Self::Corridor,
        Self::PredictedEndToEnd,
        Self::PredictedPaperEndToEnd,
        Self::PredictedConcurrent,
        Self::Exact,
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
            Self::PredictedEndToEnd => "predicted_end_to_end",
            Self::PredictedPaperEndToEnd => "predicted_paper_end_to_end",
            Self::PredictedConcurrent => "predicted_concurrent",
            Self::Exact => "exact",
        }
    }

    pub fn by_name(name: &str) -> Option<Method> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The region it samples, `None` for the uniform planners.
    pub fn region(self) -> Option<RegionSource> {
        match self {
            Self::Uniform | Self::Informed | Self::UniformPaper | Self::Exact => None,
            Self::PredictedPaper
            | Self::Predicted
            | Self::PredictedEndToEnd
            | Self::PredictedPaperEndToEnd
            | Self::PredictedConcurrent => Some(RegionSource::Predicted),
            Self::OraclePaper | Self::Oracle => Some(RegionSource::Oracle),
            Self::Corridor => Some(RegionSource::Corridor),
        }
    }

    /// The paper's setting (step 5, plain RRT*) rather than the range.
    pub fn paper(self) -> bool {
        matches!(self, Self::UniformPaper | Self::PredictedPaper | Self::OraclePaper | Self::PredictedPaperEndToEnd)
    }

    pub fn informed(self) -> bool {
        matches!(
            self,
            Self::Informed
                | Self::Predicted
                | Self::Oracle
                | Self::Corridor
                | Self::PredictedEndToEnd
                | Self::PredictedConcurrent
                | Self::Exact
        )
    }

    /// lodestar's heuristic planners widen μ while the cost stalls; the paper's keep it fixed.
    pub fn widens_on_stall(self) -> bool {
        self.region().is_some() && !self.paper()
    }

    /// The baseline of the paper's own speedup figure, for the paper-setting heuristics.
    pub fn paper_baseline(self) -> Option<Method> {
        matches!(self, Self::PredictedPaper | Self::OraclePaper | Self::PredictedPaperEndToEnd)
            .then_some(Self::UniformPaper)
    }

    /// The planner-only method whose runs this one adds the prediction to (it runs nothing).
    pub fn derived_from(self) -> Option<Method> {
        match self {
            Self::PredictedEndToEnd => Some(Self::Predicted),
            Self::PredictedPaperEndToEnd => Some(Self::PredictedPaper),
            _ => None,
        }
    }

    /// Counts the prediction's time: the figures a user pays.
    pub fn needs_latency(self) -> bool {
        matches!(self, Self::PredictedEndToEnd | Self::PredictedPaperEndToEnd | Self::PredictedConcurrent)
    }

    /// Its nodes and iterations follow the clock (they vary between reruns).
    pub fn clocked(self) -> bool {
        self == Self::PredictedConcurrent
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
    /// The exact planner's run: whether its search finished within the budget (`false`: it fell
    /// back to Informed RRT*). `None` for every other method.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exact_finished: Option<bool>,
}

impl RunOutcome {
    /// The run as a user who first waits `seconds` (a prediction) sees it; with a wall-clock
    /// cap, what lands after it is a miss.
    fn delayed(&self, seconds: f64, cap: Option<f64>) -> RunOutcome {
        let shift = |r: &Reach| {
            let r = Reach { seconds: r.seconds + seconds, ..*r };
            cap.is_none_or(|c| r.seconds <= c).then_some(r)
        };
        RunOutcome {
            first: self.first.as_ref().and_then(shift),
            near_optimal: self.near_optimal.iter().map(|r| r.as_ref().and_then(shift)).collect(),
            spent: Reach { seconds: self.spent.seconds + seconds, ..self.spent },
            curve: self.curve.iter().map(|&(t, c)| (t + seconds, c)).collect(),
            exact_finished: self.exact_finished,
        }
    }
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
        exact_finished: None,
    }
}

/// One run of the exact planner as `lodestar plan` runs it: the visibility graph within
/// [`QUERY_WORK`], else Informed RRT* (timed from the exact search's start).
fn exact_run(
    checker: &CollisionChecker,
    task: &EvalTask,
    opts: &RrtOptions,
    star: &RrtStarOptions,
    optimum: f64,
    epsilons: &[f64],
    rng: &mut lodestar_world::rng::StreamRng,
) -> RunOutcome {
    let query = PointQuery {
        start: task.start,
        goal: task.goal,
        planner: PointPlanner::Exact,
        opts: *opts,
        star: *star,
        sampler: Sampler::Uniform,
        exact_work: QUERY_WORK,
        keep_tree: false,
    };
    let plan = plan_point(checker, &query, rng);
    let mut out = outcome(&plan.result, optimum, epsilons);
    if plan.used == PointPlanner::Exact {
        // No sampling: nothing to count but the time.
        for r in out.first.iter_mut().chain(out.near_optimal.iter_mut().flatten()).chain([&mut out.spent]) {
            (r.nodes, r.iterations) = (0, 0);
        }
    }
    RunOutcome { exact_finished: Some(plan.used == PointPlanner::Exact), ..out }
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
/// parallel over (task, method, run), each seeded by (seed, task, method, run). `latency` is
/// each task's prediction time (indexed like `tasks`; the end-to-end methods need it).
/// `progress` is called once per finished run.
pub fn rrt_star_comparison(
    tasks: &[EvalTask],
    chosen: &[usize],
    regions: &(dyn Fn(usize, RegionSource) -> Option<RegionMask> + Sync),
    methods: &[Method],
    latency: Option<&[f64]>,
    c: &EvaluationConfig,
    progress: &(dyn Fn() + Sync),
) -> Vec<TaskRuns> {
    let methods: Vec<Method> = methods.iter().copied().filter(|m| latency.is_some() || !m.needs_latency()).collect();
    let latency_of = |t: usize| latency.map_or(0.0, |l| l[t]);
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
                // Derived methods run nothing: they reuse their planner-only method's runs.
                .filter(|m| m.derived_from().is_none())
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
                Some(region) if !region.is_empty() && m == Method::PredictedConcurrent => {
                    Sampler::Late { arrival: Arrival::AtSeconds(latency_of(t), region), mu: c.mu }
                }
                Some(region) if !region.is_empty() => Sampler::Region { region, mu: c.mu },
                _ => Sampler::Uniform,
            };
            let star = RrtStarOptions {
                stop_at_cost: Some((1.0 + c.tightest_epsilon()) * optimum),
                time_limit: c.rrt_star_seconds,
                informed: m.informed(),
                widen_on_stall: m.widens_on_stall(),
                ..Default::default()
            };
            let opts = method_options(c, m, &task.grid);
            (0..c.runs)
                .into_par_iter()
                .map(|r| {
                    let mut rng = stream(c.seed, &[0x5252_5453, t as u64, m as u64, r as u64]);
                    let out = if m == Method::Exact {
                        exact_run(checker, task, &opts, &star, optimum, &c.epsilons, &mut rng)
                    } else {
                        let res = rrt_star(
                            checker,
                            &RrtStarRun { opts, star, sampler, ..RrtStarRun::new(task.start, task.goal) },
                            &mut rng,
                        );
                        outcome(&res, optimum, &c.epsilons)
                    };
                    progress();
                    out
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
    // The end-to-end forms of the planner-only methods: each run after its task's prediction.
    for tr in &mut out {
        for &m in &methods {
            if let Some(base) = m.derived_from() {
                let shifted: Vec<RunOutcome> =
                    tr.of(base).iter().map(|o| o.delayed(latency_of(tr.task), c.rrt_star_seconds)).collect();
                if !shifted.is_empty() {
                    tr.runs.push((m, shifted));
                }
            }
        }
        tr.runs.sort_by_key(|r| r.0);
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

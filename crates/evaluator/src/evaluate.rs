//! One evaluation: predict regions for every task, score them, write the report.

use crate::EvalError;
use crate::config::EvaluationConfig;
use crate::score::{
    Censored, Method, Quartiles, RegionSource, RunOutcome, TaskRuns, censored, connectivity, corridor, geometric_mean,
    quartiles, rrt_star_comparison,
};
use crate::tasks::{EvalSet, EvalTask};
use lodestar_gan::{ModelMeta, RegionPredictor};
use lodestar_shards::RegionKind;
use lodestar_world::RegionMask;
use lodestar_world::Repair;
use lodestar_world::raster::MODEL_SIZE;
use lodestar_world::rng::stream;
use rand::seq::SliceRandom;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What to evaluate and where the results go.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub checkpoint: PathBuf,
    pub out: PathBuf,
    pub config: EvaluationConfig,
    /// The leaderboard to append to (`None`: do not append).
    pub leaderboard: Option<PathBuf>,
    /// How the report and leaderboard name the checkpoint (the URL it was fetched from);
    /// `None`: its path.
    pub label: Option<String>,
}

/// Whose region a connectivity figure is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConnectivityOf {
    /// The prediction as the planners get it (after the threshold and repair).
    Predicted,
    /// The network's own output (threshold 0, no repair), when the planners get something else.
    PredictedRaw,
    /// The ground-truth region.
    Oracle,
    /// The straight start–goal corridor.
    Corridor,
}

impl ConnectivityOf {
    pub fn name(self) -> &'static str {
        match self {
            Self::Predicted => "predicted",
            Self::PredictedRaw => "predicted_raw",
            Self::Oracle => "oracle",
            Self::Corridor => "corridor",
        }
    }
}

impl From<RegionSource> for ConnectivityOf {
    fn from(source: RegionSource) -> Self {
        match source {
            RegionSource::Predicted => Self::Predicted,
            RegionSource::Oracle => Self::Oracle,
            RegionSource::Corridor => Self::Corridor,
        }
    }
}

/// Connectivity as shares of tasks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Connectivity {
    /// The region alone is the free space (the paper's definition).
    pub paper: f64,
    /// Region ∩ the map's free space: a region that crosses a wall fails. The headline.
    pub strict: f64,
}

/// Per method of the RRT* comparison. Every figure counts every run: a run that missed is
/// slower than every run that reached (see [`Censored`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodStats {
    pub runs: usize,
    pub first_found_share: f64,
    /// Over the runs that found a path.
    pub first_cost_ratio: Option<Quartiles>,
    pub first_seconds: Option<Censored>,
    pub first_nodes: Option<Censored>,
    pub first_iterations: Option<Censored>,
    /// Per ε: the share of runs within (1+ε)·c* before the cap, and their time, nodes, iterations.
    pub near_optimal: BTreeMap<String, NearOptimal>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NearOptimal {
    pub reached_share: f64,
    pub seconds: Option<Censored>,
    pub nodes: Option<Censored>,
    pub iterations: Option<Censored>,
    /// Against each uniform planner on the same tasks (`uniform_paper` is the paper's own
    /// baseline).
    pub speedups: BTreeMap<Method, Speedup>,
    /// The strongest uniform planner on these tasks: the lowest failure-aware median time to this
    /// ε. Chosen by time, so (like every `seconds` field) it may change between reruns.
    pub strongest_by_seconds: Option<Method>,
    /// The share of runs that reached this ε within each budget (seconds, as a key), failures
    /// counted: the reach a user with that budget gets.
    #[serde(default)]
    pub reached_within_seconds: BTreeMap<String, f64>,
}

/// The budgets of [`NearOptimal::reached_within_seconds`].
pub const BUDGETS: [f64; 4] = [0.01, 0.1, 1.0, 2.0];

impl NearOptimal {
    /// The speedup against the strongest uniform planner, and that planner.
    pub fn against_strongest(&self) -> Option<(&Speedup, Method)> {
        let strongest = self.strongest_by_seconds?;
        Some((self.speedups.get(&strongest)?, strongest))
    }
}

/// Geometric mean over tasks of (baseline's median ÷ this method's median), each median over
/// all runs of the task with a miss counted as the most any run of any method spent on that
/// task (more than any run that reached, by any method).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Speedup {
    pub seconds: Option<f64>,
    pub nodes: Option<f64>,
    pub iterations: Option<f64>,
    pub tasks: usize,
}

/// The RRT* comparison on a subset of the tasks (by hardness or family).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupReport {
    pub tasks: usize,
    pub methods: BTreeMap<Method, MethodStats>,
}

/// The results on one evaluation set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetReport {
    pub name: String,
    pub location: String,
    pub digest: String,
    pub tasks: usize,
    /// Connectivity of each region source (predicted, as drawn, oracle, corridor).
    pub connectivity: BTreeMap<ConnectivityOf, Connectivity>,
    /// Against the checkpoint's own target (`target`).
    pub iou: Option<f64>,
    pub dice: Option<f64>,
    /// The region the checkpoint learned (`rrt-union` for checkpoints from before the choice).
    #[serde(default)]
    pub target: RegionKind,
    /// IoU and Dice of the prediction against every target the set has.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub overlap: BTreeMap<String, Overlap>,
    pub per_family: BTreeMap<String, FamilyReport>,
    pub rrt_star_tasks: usize,
    pub rrt_star: BTreeMap<Method, MethodStats>,
    /// The same comparison by group: `hard` and `easy` (c* / straight line ≥ 1.05 or not) and
    /// `family:NAME`.
    pub rrt_star_groups: BTreeMap<String, GroupReport>,
    /// Connectivity and overlap per imported map (imported sets only; `per_family` groups maps by
    /// family).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub per_map: BTreeMap<String, FamilyReport>,
    /// The exact planner on the comparison's tasks: its time per query and whether it finished
    /// within its work budget.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exact: Option<ExactReport>,
}

/// The exact planner's queries (each `runs` times per task).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExactReport {
    pub runs: usize,
    /// The share of queries the visibility graph answered within its budget (the rest fell back
    /// to Informed RRT*, whose time is counted).
    pub finished_share: f64,
    /// Time per query, fallbacks included.
    pub seconds: Option<Quartiles>,
    pub max_seconds: Option<f64>,
}

/// Prediction latency as a user pays it per query: batch 1, one thread, the model loaded, the
/// post-processing (threshold, repair, the region's cells sorted for the planner) included.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PredictionLatency {
    pub preset: String,
    pub queries: usize,
    pub threads: usize,
    pub batch: usize,
    /// Loading the checkpoint (once per process; apart from the per-query figures).
    pub load_seconds: f64,
    pub p50_seconds: f64,
    pub p99_seconds: f64,
    pub mean_seconds: f64,
}

impl PredictionLatency {
    /// The figures of single predictions (batch 1, one thread), `None` without any.
    pub fn of(preset: lodestar_gan::Preset, mut latencies: Vec<f64>, load_seconds: f64) -> Option<Self> {
        if latencies.is_empty() {
            return None;
        }
        latencies.sort_by(f64::total_cmp);
        let at = |q: f64| latencies[((latencies.len() - 1) as f64 * q).round() as usize];
        Some(Self {
            preset: preset.name().to_owned(),
            queries: latencies.len(),
            threads: 1,
            batch: 1,
            load_seconds,
            p50_seconds: at(0.5),
            p99_seconds: at(0.99),
            mean_seconds: latencies.iter().sum::<f64>() / latencies.len() as f64,
        })
    }
}

impl SetReport {
    /// A method's figures to (1 + `eps`)·c*.
    pub fn near(&self, method: Method, eps: f64) -> Option<&NearOptimal> {
        self.rrt_star.get(&method)?.near_optimal.get(&format!("{eps}"))
    }

    /// A method's failure-aware speedup in time to (1 + `eps`)·c* against the strongest
    /// uniform planner, and that planner.
    pub fn speedup(&self, method: Method, eps: f64) -> Option<(f64, Method)> {
        let (s, name) = self.near(method, eps)?.against_strongest()?;
        Some((s.seconds?, name))
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Overlap {
    pub iou: f64,
    pub dice: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FamilyReport {
    pub tasks: usize,
    pub connectivity: Connectivity,
    pub iou: Option<f64>,
    pub dice: Option<f64>,
}

/// `eval.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EvalReport {
    pub format_version: u32,
    pub checkpoint: String,
    pub run: Option<String>,
    pub step: Option<u64>,
    pub preset: String,
    pub seed: u64,
    /// Digest of the evaluation sets and the evaluation config: equal digests, comparable numbers.
    pub eval_set_digest: String,
    pub config: EvaluationConfig,
    pub sets: Vec<SetReport>,
    /// What a prediction costs per query (the end-to-end methods add it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prediction: Option<PredictionLatency>,
    /// Wall-clock figures (the only fields that change between reruns).
    pub wall_clock_seconds: BTreeMap<String, f64>,
}

impl EvalReport {
    pub fn headline(&self) -> Option<&SetReport> {
        self.sets.first()
    }
}

/// The regions of one set's tasks, per source.
struct Regions {
    predicted: Vec<RegionMask>,
    corridor: Vec<RegionMask>,
}

/// The predictions of one set: what planners sample (`regions`, after the checkpoint's repair)
/// and the thresholded output before it (`raw`, only when a repair is configured).
#[derive(Debug, Clone)]
pub struct Predictions {
    pub regions: Vec<RegionMask>,
    pub raw: Option<Vec<RegionMask>>,
    /// The region the checkpoint learned: the oracle, IoU and Dice use this ground truth.
    pub target: RegionKind,
    /// Each task's prediction latency (indexed like the set's tasks; `None`: not measured, and
    /// the end-to-end methods are left out).
    pub latency: Option<Vec<f64>>,
}

impl Predictions {
    /// Predictions of a checkpoint with no repair, scored against the paper's target.
    pub fn plain(regions: Vec<RegionMask>) -> Self {
        Self { regions, raw: None, target: RegionKind::RrtUnion, latency: None }
    }
}

/// The seeded subset of a set's tasks the RRT* comparison runs on, in task order.
pub fn comparison_tasks(set: &EvalSet, c: &EvaluationConfig) -> Vec<usize> {
    let mut chosen: Vec<usize> = (0..set.tasks.len()).collect();
    chosen.shuffle(&mut stream(c.seed, &[0x5355_4253, set.tasks.len() as u64]));
    chosen.truncate(c.rrt_star_tasks);
    chosen.sort();
    chosen
}

/// A task's ground truth of a kind, if it has it.
pub(crate) fn truth_of(t: &EvalTask, kind: RegionKind) -> Option<&RegionMask> {
    match kind {
        RegionKind::RrtUnion => t.truth.as_ref(),
        RegionKind::NearOptimal => t.near_optimal.as_ref(),
    }
}

/// The set with every task's near-optimal band (δ = `delta`), computed in parallel.
pub fn with_near_optimal(set: &EvalSet, delta: f64) -> EvalSet {
    let mut out = set.clone();
    out.tasks.par_iter_mut().for_each(|t| {
        let band = lodestar_planner::near_optimal_band(&t.grid, t.start, t.goal, delta);
        t.near_optimal = Some(band.region(&t.grid, MODEL_SIZE));
    });
    out
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

fn share(v: impl Iterator<Item = bool>) -> f64 {
    let (k, n) = v.fold((0usize, 0usize), |(k, n), b| (k + b as usize, n + 1));
    if n == 0 { 0.0 } else { k as f64 / n as f64 }
}

/// Scores one set with the given predictions. `progress` is called once per RRT* run.
pub fn set_report(
    set: &EvalSet,
    predictions: Predictions,
    c: &EvaluationConfig,
    progress: &(dyn Fn() + Sync),
) -> (SetReport, Vec<TaskRuns>) {
    let Predictions { regions: predicted, raw, target, latency } = predictions;
    let regions =
        Regions { corridor: set.tasks.iter().map(|t| corridor(t, MODEL_SIZE, c.corridor_width)).collect(), predicted };
    let mut sources = vec![RegionSource::Predicted, RegionSource::Corridor];
    if has_truth(set, target) {
        sources.push(RegionSource::Oracle);
    }
    let region_of = |t: usize, m: RegionSource| -> Option<RegionMask> {
        match m {
            RegionSource::Predicted => Some(regions.predicted[t].clone()),
            RegionSource::Corridor => Some(regions.corridor[t].clone()),
            RegionSource::Oracle => truth_of(&set.tasks[t], target).cloned(),
        }
    };
    // Connectivity of the prediction before the repair, seeded like the predicted source's.
    let raw_conn: Option<Vec<(bool, bool)>> = raw.as_ref().map(|raw| {
        (0..set.tasks.len())
            .into_par_iter()
            .map(|t| {
                let key = connectivity_key(RegionSource::Predicted);
                connectivity(&raw[t], &set.tasks[t], c, &[0x434f_4e4e, t as u64, key])
            })
            .collect()
    });
    // Connectivity of every (task, source), in parallel, each run seeded by its indices.
    let conn: Vec<Vec<(bool, bool)>> = (0..set.tasks.len())
        .into_par_iter()
        .map(|t| {
            sources
                .iter()
                .map(|&m| {
                    connectivity(
                        &region_of(t, m).expect("source"),
                        &set.tasks[t],
                        c,
                        &[0x434f_4e4e, t as u64, connectivity_key(m)],
                    )
                })
                .collect()
        })
        .collect();
    let overlap: Vec<Option<(f64, f64)>> = set
        .tasks
        .iter()
        .zip(&regions.predicted)
        .map(|(t, p)| truth_of(t, target).map(|g| (p.iou(g), p.dice(g))))
        .collect();
    let overlap_by_target: BTreeMap<String, Overlap> = RegionKind::ALL
        .into_iter()
        .filter(|&k| has_truth(set, k))
        .filter_map(|k| {
            let of = |f: &dyn Fn(&RegionMask, &RegionMask) -> f64| {
                mean(set.tasks.iter().zip(&regions.predicted).map(|(t, p)| f(p, truth_of(t, k).expect("has truth"))))
            };
            Some((k.name().to_owned(), Overlap { iou: of(&|p, g| p.iou(g))?, dice: of(&|p, g| p.dice(g))? }))
        })
        .collect();
    let mut connectivity_map = BTreeMap::new();
    for (k, src) in sources.iter().enumerate() {
        connectivity_map.insert(
            ConnectivityOf::from(*src),
            Connectivity { paper: share(conn.iter().map(|c| c[k].0)), strict: share(conn.iter().map(|c| c[k].1)) },
        );
    }
    if let Some(raw) = &raw_conn {
        connectivity_map.insert(
            ConnectivityOf::PredictedRaw,
            Connectivity { paper: share(raw.iter().map(|c| c.0)), strict: share(raw.iter().map(|c| c.1)) },
        );
    }
    let group_report = |idx: &[usize]| FamilyReport {
        tasks: idx.len(),
        connectivity: Connectivity {
            paper: share(idx.iter().map(|&i| conn[i][0].0)),
            strict: share(idx.iter().map(|&i| conn[i][0].1)),
        },
        iou: mean(idx.iter().filter_map(|&i| overlap[i].map(|o| o.0))),
        dice: mean(idx.iter().filter_map(|&i| overlap[i].map(|o| o.1))),
    };
    let mut families: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    let mut maps: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for (i, t) in set.tasks.iter().enumerate() {
        families.entry(t.family.clone()).or_default().push(i);
        if let Some(map) = &t.map {
            maps.entry(map.clone()).or_default().push(i);
        }
    }
    let per_family = families.iter().map(|(f, idx)| (f.clone(), group_report(idx))).collect();
    let per_map = maps.iter().map(|(f, idx)| (f.clone(), group_report(idx))).collect();
    // The RRT* comparison on a seeded subset.
    let chosen = comparison_tasks(set, c);
    let methods = methods_for(set, target, latency.is_some());
    let runs = rrt_star_comparison(&set.tasks, &chosen, &region_of, &methods, latency.as_deref(), c, progress);
    let rrt_star = comparison(&runs, &methods, c);
    let exact_runs: Vec<&RunOutcome> = runs.iter().flat_map(|tr| tr.of(Method::Exact)).collect();
    let exact = (!exact_runs.is_empty()).then(|| {
        let seconds: Vec<f64> = exact_runs.iter().map(|o| o.spent.seconds).collect();
        ExactReport {
            runs: exact_runs.len(),
            finished_share: share(exact_runs.iter().map(|o| o.exact_finished == Some(true))),
            seconds: quartiles(&seconds),
            max_seconds: seconds.iter().copied().reduce(f64::max),
        }
    });
    let mut groups: BTreeMap<String, Vec<TaskRuns>> = BTreeMap::new();
    for tr in &runs {
        let hardness = if tr.hard() { "hard" } else { "easy" };
        groups.entry(hardness.to_owned()).or_default().push(tr.clone());
        groups.entry(format!("family:{}", set.tasks[tr.task].family)).or_default().push(tr.clone());
    }
    let rrt_star_groups = groups
        .into_iter()
        .map(|(g, trs)| (g, GroupReport { tasks: trs.len(), methods: comparison(&trs, &methods, c) }))
        .collect();
    let report = SetReport {
        name: set.name.clone(),
        location: set.location.clone(),
        digest: set.digest.clone(),
        tasks: set.tasks.len(),
        connectivity: connectivity_map,
        iou: mean(overlap.iter().filter_map(|o| o.map(|o| o.0))),
        dice: mean(overlap.iter().filter_map(|o| o.map(|o| o.1))),
        target,
        overlap: overlap_by_target,
        per_family,
        rrt_star_tasks: runs.len(),
        rrt_star,
        rrt_star_groups,
        per_map,
        exact,
    };
    (report, runs)
}

/// The seed key of a region source's connectivity runs (the values of the methods that carried
/// these regions before the comparison grew, so connectivity numbers stay what they were).
fn connectivity_key(src: RegionSource) -> u64 {
    match src {
        RegionSource::Predicted => 1,
        RegionSource::Oracle => 2,
        RegionSource::Corridor => 3,
    }
}

/// Every method's statistics over some tasks, with speedups against each uniform planner.
fn comparison(runs: &[TaskRuns], methods: &[Method], c: &EvaluationConfig) -> BTreeMap<Method, MethodStats> {
    let uniform: Vec<Method> = methods.iter().copied().filter(|m| m.region().is_none()).collect();
    // The strongest uniform planner per ε: the lowest failure-aware median time over all runs.
    let strongest: Vec<Option<Method>> = (0..c.epsilons.len())
        .map(|k| {
            uniform
                .iter()
                .copied()
                .filter_map(|m| {
                    let times: Vec<Option<f64>> =
                        all_runs(runs, m).map(|o| o.near_optimal[k].map(|r| r.seconds)).collect();
                    Some((m, censored(&times)?))
                })
                .min_by(|a, b| {
                    let key = |q: &Censored| q.median.unwrap_or(f64::INFINITY);
                    key(&a.1).total_cmp(&key(&b.1)).then(b.1.reached.cmp(&a.1.reached))
                })
                .map(|x| x.0)
        })
        .collect();
    methods.iter().map(|&m| (m, method_stats(runs, m, &uniform, &strongest, c))).collect()
}

fn all_runs(runs: &[TaskRuns], m: Method) -> impl Iterator<Item = &RunOutcome> {
    runs.iter().flat_map(move |tr| tr.of(m))
}

/// Geometric mean over tasks of baseline ÷ method, medians per task with misses counted as spent.
fn speedup(runs: &[TaskRuns], m: Method, baseline: Method, k: usize) -> Speedup {
    // A miss counts as the most any run of any method spent on the task: more than every run
    // that reached, so a method that gives up fast (a cheap cap) cannot look fast.
    // Counts (nodes, iterations) leave out the clocked method's runs, so they stay reproducible.
    let task_median = |tr: &TaskRuns, m: Method, f: &dyn Fn(&crate::score::Reach) -> f64, timed: bool| {
        let worst = tr
            .runs
            .iter()
            .filter(|r| timed || !r.0.clocked())
            .flat_map(|r| r.1.iter())
            .map(|o| f(&o.spent))
            .fold(0.0f64, f64::max);
        quartiles(&tr.of(m).iter().map(|o| o.near_optimal[k].map_or(worst, |r| f(&r))).collect::<Vec<_>>())
            .map(|q| q.median)
    };
    let ratios = |f: &dyn Fn(&crate::score::Reach) -> f64, timed: bool| -> Vec<f64> {
        runs.iter()
            .filter_map(|tr| Some(task_median(tr, baseline, f, timed)? / task_median(tr, m, f, timed)?.max(1e-12)))
            .collect()
    };
    let it = ratios(&|r| r.iterations as f64, false);
    // The exact planner draws no samples: counts against it mean nothing.
    let counted = m != Method::Exact && baseline != Method::Exact;
    Speedup {
        seconds: geometric_mean(&ratios(&|r| r.seconds, true)),
        nodes: geometric_mean(&ratios(&|r| r.nodes as f64, false)).filter(|_| counted),
        iterations: geometric_mean(&it).filter(|_| counted),
        tasks: ratios(&|r| r.seconds, true).len(),
    }
}

fn method_stats(
    runs: &[TaskRuns],
    m: Method,
    uniform: &[Method],
    strongest: &[Option<Method>],
    c: &EvaluationConfig,
) -> MethodStats {
    let all: Vec<&RunOutcome> = all_runs(runs, m).collect();
    let share = |n: usize| if all.is_empty() { 0.0 } else { n as f64 / all.len() as f64 };
    let firsts: Vec<f64> = all.iter().filter_map(|o| o.first.map(|f| f.cost_ratio)).collect();
    let of = |f: &dyn Fn(&crate::score::Reach) -> f64, pick: &dyn Fn(&RunOutcome) -> Option<crate::score::Reach>| {
        censored(&all.iter().map(|o| pick(o).map(|r| f(&r))).collect::<Vec<_>>())
    };
    let mut near_optimal = BTreeMap::new();
    for (k, eps) in c.epsilons.iter().enumerate() {
        let pick = |o: &RunOutcome| o.near_optimal[k];
        near_optimal.insert(
            format!("{eps}"),
            NearOptimal {
                reached_share: share(all.iter().filter(|o| o.near_optimal[k].is_some()).count()),
                seconds: of(&|r| r.seconds, &pick),
                nodes: of(&|r| r.nodes as f64, &pick),
                iterations: of(&|r| r.iterations as f64, &pick),
                speedups: uniform.iter().map(|&b| (b, speedup(runs, m, b, k))).collect(),
                strongest_by_seconds: strongest[k],
                reached_within_seconds: BUDGETS
                    .iter()
                    .map(|&b| {
                        let n = all.iter().filter(|o| o.near_optimal[k].is_some_and(|r| r.seconds <= b)).count();
                        (format!("{b}"), share(n))
                    })
                    .collect(),
            },
        );
    }
    let first = |o: &RunOutcome| o.first;
    MethodStats {
        runs: all.len(),
        first_found_share: share(firsts.len()),
        first_cost_ratio: quartiles(&firsts),
        first_seconds: of(&|r| r.seconds, &first),
        first_nodes: of(&|r| r.nodes as f64, &first),
        first_iterations: of(&|r| r.iterations as f64, &first),
        near_optimal,
    }
}

/// Evaluates a checkpoint on the sets (the first is the headline) and writes the outputs.
pub fn evaluate(sets: &[EvalSet], opts: &EvalOptions) -> Result<EvalReport, EvalError> {
    let c = &opts.config;
    let started = Instant::now();
    // The predictor reads its threshold, point radius and repair from meta.json itself; a
    // checkpoint without one (a bare generator) is fine, a meta.json that does not load or breaks
    // a bound is an error, not a silent fallback to defaults.
    let load_clock = Instant::now();
    let predictor = RegionPredictor::load(&opts.checkpoint)?;
    let load_seconds = load_clock.elapsed().as_secs_f64();
    let meta = predictor.meta.clone();
    let target = match meta.as_ref().map(|m| &m.training["target"]) {
        None | Some(serde_json::Value::Null) => RegionKind::default(),
        Some(v) => serde_json::from_value(v.clone()).map_err(|e| EvalError::Input {
            path: opts.checkpoint.join(lodestar_checkpoint::META),
            message: format!("`training.target`: {e}"),
        })?,
    };
    let delta = meta.as_ref().map_or(DEFAULT_DELTA, near_optimal_delta);
    let sets: Vec<EvalSet> = sets
        .iter()
        .map(|s| {
            let t = Instant::now();
            let set = with_near_optimal(s, delta);
            tracing::info!(set = %s.name, tasks = s.tasks.len(), delta, seconds = t.elapsed().as_secs_f64(), "near-optimal bands");
            set
        })
        .collect();
    // The network's own output is scored too whenever the planners get something else.
    let post_processed = predictor.repair != Repair::None || predictor.threshold != 0.0;
    let mut clock = BTreeMap::new();
    let mut reports = Vec::new();
    let mut all_runs = Vec::new();
    let mut predictions = Vec::new();
    let mut latencies = Vec::new();
    for (k, set) in sets.iter().enumerate() {
        let t = Instant::now();
        let (mut predicted, mut raw) = (Vec::with_capacity(set.tasks.len()), Vec::new());
        for (b, chunk) in set.tasks.chunks(32).enumerate() {
            let queries: Vec<_> = chunk.iter().map(|t| (t.grid.as_ref(), t.start, t.goal)).collect();
            let seed = lodestar_world::rng::mix64(c.seed ^ ((k as u64) << 32 | b as u64));
            for r in predictor.predict_batch(&queries, seed)? {
                predicted.push(r.mask);
                raw.push(r.raw);
            }
        }
        let seconds = t.elapsed().as_secs_f64();
        tracing::info!(set = %set.name, tasks = set.tasks.len(), seconds, post_processed, "predicted");
        clock.insert(format!("{}_predict_seconds", set.name), seconds);
        let (latency, measured) = prediction_latency(&predictor, set, &comparison_tasks(set, c), c.seed)?;
        latencies.extend(measured);
        let t = Instant::now();
        let total = planner_runs(set, c, target);
        let bar = indicatif::ProgressBar::new(total as u64).with_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} {bar:40} {pos}/{len} RRT* runs {elapsed_precise} (eta {eta})",
            )
            .expect("valid template"),
        );
        bar.set_prefix(format!("eval {}", set.name));
        tracing::info!(set = %set.name, tasks = set.tasks.len(), rrt_star_runs = total, "scoring");
        let scored = Predictions {
            regions: predicted.clone(),
            raw: post_processed.then_some(raw),
            target,
            latency: Some(latency),
        };
        // Without a terminal the bar is hidden: a log line every 10 s says how far scoring is.
        let last_log = std::sync::Mutex::new(Instant::now());
        let progress = || {
            bar.inc(1);
            if bar.is_hidden() {
                let mut last = last_log.lock().expect("progress lock");
                if last.elapsed().as_secs() >= 10 {
                    *last = Instant::now();
                    tracing::info!(set = %set.name, done = bar.position(), total, "scoring");
                }
            }
        };
        let (report, runs) = set_report(set, scored, c, &progress);
        bar.finish_and_clear();
        let seconds = t.elapsed().as_secs_f64();
        tracing::info!(
            set = %set.name,
            seconds,
            connectivity_strict = report.connectivity.get(&ConnectivityOf::Predicted).map(|c| c.strict),
            "scored"
        );
        clock.insert(format!("{}_score_seconds", set.name), seconds);
        reports.push(report);
        all_runs.push(runs);
        predictions.push(predicted);
    }
    clock.insert("total_seconds".into(), started.elapsed().as_secs_f64());
    let prediction = PredictionLatency::of(predictor.preset(), latencies, load_seconds);
    if let Some(p) = &prediction {
        tracing::info!(
            p50_ms = p.p50_seconds * 1e3,
            p99_ms = p.p99_seconds * 1e3,
            load_ms = load_seconds * 1e3,
            "prediction latency"
        );
    }
    let report = EvalReport {
        format_version: 2,
        checkpoint: opts.label.clone().unwrap_or_else(|| opts.checkpoint.display().to_string()),
        run: meta.as_ref().map(|m| m.run.clone()),
        step: meta.as_ref().map(|m| m.step),
        preset: predictor.preset().name().to_owned(),
        seed: c.seed,
        eval_set_digest: digest_of(&sets, c),
        config: c.clone(),
        sets: reports,
        prediction,
        wall_clock_seconds: clock,
    };
    std::fs::create_dir_all(&opts.out).map_err(|e| EvalError::Io { path: opts.out.clone(), source: e })?;
    crate::report::write_outputs(&opts.out, &report, &sets, &predictions, &all_runs)?;
    if let Some(board) = &opts.leaderboard {
        crate::report::append_leaderboard(board, &crate::report::LeaderboardEntry::of(&report, &opts.out))?;
    }
    Ok(report)
}

/// Whether every task of the set carries its ground-truth region of a kind (the oracle's).
fn has_truth(set: &EvalSet, kind: RegionKind) -> bool {
    !set.tasks.is_empty() && set.tasks.iter().all(|t| truth_of(t, kind).is_some())
}

/// The methods of a set's RRT* comparison: all, less the oracles where there is no ground truth
/// and the end-to-end ones without a measured latency.
fn methods_for(set: &EvalSet, target: RegionKind, latency: bool) -> Vec<Method> {
    let truth = has_truth(set, target);
    Method::ALL
        .into_iter()
        .filter(|m| m.region() != Some(RegionSource::Oracle) || truth)
        .filter(|m| latency || !m.needs_latency())
        .collect()
}

/// An upper bound of the RRT* runs scoring a set takes (for the progress bar).
fn planner_runs(set: &EvalSet, c: &EvaluationConfig, target: RegionKind) -> usize {
    let run = methods_for(set, target, true).iter().filter(|m| m.derived_from().is_none()).count();
    set.tasks.len().min(c.rrt_star_tasks) * run * c.runs as usize
}

/// Times of [`prediction_latency`] per task: the median of this many predictions.
const LATENCY_REPEATS: usize = 3;

/// Each comparison task's prediction latency (indexed like the set's tasks, 0 elsewhere) and
/// every single measurement: batch 1 on a one-thread pool, the post-processing included.
fn prediction_latency(
    predictor: &RegionPredictor,
    set: &EvalSet,
    chosen: &[usize],
    seed: u64,
) -> Result<(Vec<f64>, Vec<f64>), EvalError> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("a one-thread pool");
    let mut latency = vec![0.0; set.tasks.len()];
    let mut all = Vec::new();
    for &t in chosen {
        let task = &set.tasks[t];
        let mut times = Vec::with_capacity(LATENCY_REPEATS);
        for r in 0..LATENCY_REPEATS {
            let clock = Instant::now();
            let region = pool.install(|| predictor.predict(&task.grid, task.start, task.goal, seed ^ r as u64))?;
            let cells = lodestar_planner::RegionCells::new(region.cells, task.grid.width(), task.start, task.goal);
            std::hint::black_box(&cells);
            times.push(clock.elapsed().as_secs_f64());
        }
        all.extend_from_slice(&times);
        times.sort_by(f64::total_cmp);
        latency[t] = times[times.len() / 2];
    }
    Ok((latency, all))
}

/// δ of the band when a checkpoint does not say (`generation.near_optimal_delta`'s default).
const DEFAULT_DELTA: f64 = 0.05;

/// The δ a checkpoint's dataset made its band with.
fn near_optimal_delta(meta: &ModelMeta) -> f64 {
    meta.config
        .pointer("/generation/near_optimal_delta")
        .and_then(|v| v.as_f64())
        .filter(|d| *d > 0.0 && *d <= 1.0)
        .unwrap_or(DEFAULT_DELTA)
}

/// The digest of evaluation sets under a config: equal digests give comparable numbers.
pub fn digest_of(sets: &[EvalSet], c: &EvaluationConfig) -> String {
    let input = format!(
        "{}|{}",
        sets.iter().map(|s| s.digest.as_str()).collect::<Vec<_>>().join(","),
        serde_json::to_string(c).expect("config serialises")
    );
    lodestar_shards::sha256_hex(input.as_bytes())
}

/// [`evaluate`], unless `opts.out` already holds an evaluation of these sets under this config:
/// returns the report and whether it was computed now.
pub fn evaluate_unless_done(sets: &[EvalSet], opts: &EvalOptions) -> Result<(EvalReport, bool), EvalError> {
    let digest = digest_of(sets, &opts.config);
    match load_report(&opts.out).filter(|r| r.eval_set_digest == digest) {
        Some(done) => Ok((done, false)),
        None => Ok((evaluate(sets, opts)?, true)),
    }
}

/// `eval.json` of a folder, if one is there.
pub fn load_report(dir: &Path) -> Option<EvalReport> {
    serde_json::from_slice(&std::fs::read(dir.join("eval.json")).ok()?).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::EvalTask;
    use lodestar_world::{Grid, Point};
    use std::sync::Arc;

    fn task(truth: RegionMask) -> EvalTask {
        EvalTask {
            name: "t".into(),
            family: "open".into(),
            grid: Arc::new(Grid::new(64, 64)),
            start: Point::new(5.5, 5.5),
            goal: Point::new(58.5, 58.5),
            truth: Some(truth),
            near_optimal: None,
            map: None,
        }
    }

    #[test]
    fn half_the_truth_scores_iou_one_half_and_dice_two_thirds() {
        let t0 = task(RegionMask::empty(MODEL_SIZE));
        let truth = RegionMask::from_polylines(&[vec![t0.start, t0.goal]], 64, 64, MODEL_SIZE, 4);
        let cells: Vec<usize> = truth.bits().iter().enumerate().filter(|(_, b)| **b).map(|(i, _)| i).collect();
        let mut half = truth.bits().to_vec();
        for &i in cells.iter().skip(cells.len() / 2) {
            half[i] = false;
        }
        let kept = cells.len() / 2;
        let half = RegionMask::from_bits(MODEL_SIZE, half).unwrap();
        let set = EvalSet { name: "s".into(), location: "mem".into(), digest: "d".into(), tasks: vec![task(truth)] };
        let config = EvaluationConfig { runs: 2, rrt_star_tasks: 1, ..Default::default() };
        let (report, _) = set_report(&set, Predictions::plain(vec![half]), &config, &|| ());
        let (n, k) = (cells.len() as f64, kept as f64);
        assert!((report.iou.unwrap() - k / n).abs() < 1e-12);
        assert!((report.dice.unwrap() - 2.0 * k / (n + k)).abs() < 1e-12);
        // The full truth (a straight band on an open map) connects; half of it does not.
        assert_eq!(report.connectivity[&ConnectivityOf::Oracle], Connectivity { paper: 1.0, strict: 1.0 });
        assert_eq!(report.connectivity[&ConnectivityOf::Predicted], Connectivity { paper: 0.0, strict: 0.0 });
        assert_eq!(report.rrt_star[&Method::Uniform].runs, 2);
    }
}

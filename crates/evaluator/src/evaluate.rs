//! One evaluation: predict regions for every task, score them, write the report.

use crate::EvalError;
use crate::config::EvaluationConfig;
use crate::score::{
    Method, Quartiles, TaskRuns, connectivity, corridor, geometric_mean, quartiles, rrt_star_comparison,
};
use crate::tasks::EvalSet;
use lodestar_gan::RegionPredictor;
use lodestar_world::RegionMask;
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
}

/// Connectivity as shares of tasks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Connectivity {
    /// The region alone is the free space (the paper's definition).
    pub paper: f64,
    /// Region ∩ the map's free space: a region that crosses a wall fails. The headline.
    pub strict: f64,
}

/// Per method of the RRT* comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodStats {
    pub runs: usize,
    pub first_found_share: f64,
    pub first_cost_ratio: Option<Quartiles>,
    pub first_seconds: Option<Quartiles>,
    pub first_nodes: Option<Quartiles>,
    pub first_iterations: Option<Quartiles>,
    /// Per ε: share of runs within (1+ε)·c* before the cap, and their time, nodes, iterations.
    pub near_optimal: BTreeMap<String, NearOptimal>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NearOptimal {
    pub reached_share: f64,
    pub seconds: Option<Quartiles>,
    pub nodes: Option<Quartiles>,
    pub iterations: Option<Quartiles>,
    /// Geometric mean over tasks of (uniform median ÷ this method's median), where both got there.
    pub speedup_iterations: Option<f64>,
    pub speedup_seconds: Option<f64>,
    pub speedup_tasks: usize,
}

/// The results on one evaluation set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetReport {
    pub name: String,
    pub location: String,
    pub digest: String,
    pub tasks: usize,
    /// Connectivity of each region source (predicted, oracle, corridor).
    pub connectivity: BTreeMap<String, Connectivity>,
    pub iou: Option<f64>,
    pub dice: Option<f64>,
    pub per_family: BTreeMap<String, FamilyReport>,
    pub rrt_star_tasks: usize,
    pub rrt_star: BTreeMap<String, MethodStats>,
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

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

fn share(v: impl Iterator<Item = bool>) -> f64 {
    let (k, n) = v.fold((0usize, 0usize), |(k, n), b| (k + b as usize, n + 1));
    if n == 0 { 0.0 } else { k as f64 / n as f64 }
}

/// Scores one set with the given predictions.
pub fn set_report(set: &EvalSet, predicted: Vec<RegionMask>, c: &EvaluationConfig) -> (SetReport, Vec<TaskRuns>) {
    let regions =
        Regions { corridor: set.tasks.iter().map(|t| corridor(t, MODEL_SIZE, c.corridor_width)).collect(), predicted };
    let has_truth = set.tasks.iter().all(|t| t.truth.is_some()) && !set.tasks.is_empty();
    let mut sources = vec![(Method::Predicted, "predicted"), (Method::Corridor, "corridor")];
    if has_truth {
        sources.push((Method::Oracle, "oracle"));
    }
    let region_of = |t: usize, m: Method| -> Option<RegionMask> {
        match m {
            Method::Predicted => Some(regions.predicted[t].clone()),
            Method::Corridor => Some(regions.corridor[t].clone()),
            Method::Oracle => set.tasks[t].truth.clone(),
            Method::Uniform => None,
        }
    };
    // Connectivity of every (task, source), in parallel, each run seeded by its indices.
    let conn: Vec<Vec<(bool, bool)>> = (0..set.tasks.len())
        .into_par_iter()
        .map(|t| {
            sources
                .iter()
                .map(|&(m, _)| {
                    connectivity(
                        &region_of(t, m).expect("source"),
                        &set.tasks[t],
                        c,
                        &[0x434f_4e4e, t as u64, m as u64],
                    )
                })
                .collect()
        })
        .collect();
    let overlap: Vec<Option<(f64, f64)>> = set
        .tasks
        .iter()
        .zip(&regions.predicted)
        .map(|(t, p)| t.truth.as_ref().map(|g| (p.iou(g), p.dice(g))))
        .collect();
    let mut connectivity_map = BTreeMap::new();
    for (k, &(_, name)) in sources.iter().enumerate() {
        connectivity_map.insert(
            name.to_owned(),
            Connectivity { paper: share(conn.iter().map(|c| c[k].0)), strict: share(conn.iter().map(|c| c[k].1)) },
        );
    }
    let mut families: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for (i, t) in set.tasks.iter().enumerate() {
        families.entry(t.family.clone()).or_default().push(i);
    }
    let per_family = families
        .into_iter()
        .map(|(f, idx)| {
            let report = FamilyReport {
                tasks: idx.len(),
                connectivity: Connectivity {
                    paper: share(idx.iter().map(|&i| conn[i][0].0)),
                    strict: share(idx.iter().map(|&i| conn[i][0].1)),
                },
                iou: mean(idx.iter().filter_map(|&i| overlap[i].map(|o| o.0))),
                dice: mean(idx.iter().filter_map(|&i| overlap[i].map(|o| o.1))),
            };
            (f, report)
        })
        .collect();
    // The RRT* comparison on a seeded subset.
    let mut chosen: Vec<usize> = (0..set.tasks.len()).collect();
    chosen.shuffle(&mut stream(c.seed, &[0x5355_4253, set.tasks.len() as u64]));
    chosen.truncate(c.rrt_star_tasks);
    chosen.sort();
    let mut methods = vec![Method::Uniform, Method::Predicted, Method::Corridor];
    if has_truth {
        methods.push(Method::Oracle);
    }
    let runs = rrt_star_comparison(&set.tasks, &chosen, &region_of, &methods, c);
    let rrt_star = methods.iter().map(|&m| (m.name().to_owned(), method_stats(&runs, m, c))).collect();
    let report = SetReport {
        name: set.name.clone(),
        location: set.location.clone(),
        digest: set.digest.clone(),
        tasks: set.tasks.len(),
        connectivity: connectivity_map,
        iou: mean(overlap.iter().filter_map(|o| o.map(|o| o.0))),
        dice: mean(overlap.iter().filter_map(|o| o.map(|o| o.1))),
        per_family,
        rrt_star_tasks: runs.len(),
        rrt_star,
    };
    (report, runs)
}

fn method_stats(runs: &[TaskRuns], m: Method, c: &EvaluationConfig) -> MethodStats {
    fn of(tr: &TaskRuns, m: Method) -> &[crate::score::RunOutcome] {
        tr.runs.iter().find(|r| r.0 == m).map(|r| r.1.as_slice()).unwrap_or(&[])
    }
    let all: Vec<&crate::score::RunOutcome> = runs.iter().flat_map(|tr| of(tr, m)).collect();
    let firsts: Vec<_> = all.iter().filter_map(|o| o.first).collect();
    let q = |f: &dyn Fn(&crate::score::Reach) -> f64, v: &[crate::score::Reach]| {
        quartiles(&v.iter().map(f).collect::<Vec<_>>())
    };
    let mut near_optimal = BTreeMap::new();
    for (k, eps) in c.epsilons.iter().enumerate() {
        let reached: Vec<_> = all.iter().filter_map(|o| o.near_optimal[k]).collect();
        let task_median = |tr: &TaskRuns, m: Method, f: &dyn Fn(&crate::score::Reach) -> f64| {
            quartiles(&of(tr, m).iter().filter_map(|o| o.near_optimal[k]).map(|r| f(&r)).collect::<Vec<_>>())
                .map(|q| q.median)
        };
        let ratios = |f: &dyn Fn(&crate::score::Reach) -> f64| -> Vec<f64> {
            runs.iter()
                .filter_map(|tr| Some(task_median(tr, Method::Uniform, f)? / task_median(tr, m, f)?.max(1e-12)))
                .collect()
        };
        let it = ratios(&|r| r.iterations as f64);
        near_optimal.insert(
            format!("{eps}"),
            NearOptimal {
                reached_share: if all.is_empty() { 0.0 } else { reached.len() as f64 / all.len() as f64 },
                seconds: q(&|r| r.seconds, &reached),
                nodes: q(&|r| r.nodes as f64, &reached),
                iterations: q(&|r| r.iterations as f64, &reached),
                speedup_iterations: geometric_mean(&it),
                speedup_seconds: geometric_mean(&ratios(&|r| r.seconds)),
                speedup_tasks: it.len(),
            },
        );
    }
    MethodStats {
        runs: all.len(),
        first_found_share: if all.is_empty() { 0.0 } else { firsts.len() as f64 / all.len() as f64 },
        first_cost_ratio: q(&|r| r.cost_ratio, &firsts),
        first_seconds: q(&|r| r.seconds, &firsts),
        first_nodes: q(&|r| r.nodes as f64, &firsts),
        first_iterations: q(&|r| r.iterations as f64, &firsts),
        near_optimal,
    }
}

/// Evaluates a checkpoint on the sets (the first is the headline) and writes the outputs.
pub fn evaluate(sets: &[EvalSet], opts: &EvalOptions) -> Result<EvalReport, EvalError> {
    let c = &opts.config;
    let started = Instant::now();
    let mut predictor = RegionPredictor::load(&opts.checkpoint)?;
    let meta = lodestar_trainer::CheckpointMeta::load(&opts.checkpoint).ok();
    if let Some(m) = &meta {
        predictor.threshold = m.model.threshold;
        predictor.point_radius = m.model.point_radius;
    }
    let mut clock = BTreeMap::new();
    let mut reports = Vec::new();
    let mut all_runs = Vec::new();
    let mut predictions = Vec::new();
    for (k, set) in sets.iter().enumerate() {
        let t = Instant::now();
        let mut predicted = Vec::with_capacity(set.tasks.len());
        for (b, chunk) in set.tasks.chunks(32).enumerate() {
            let queries: Vec<_> = chunk.iter().map(|t| (t.grid.as_ref(), t.start, t.goal)).collect();
            let seed = lodestar_world::rng::mix64(c.seed ^ ((k as u64) << 32 | b as u64));
            predicted.extend(predictor.predict_batch(&queries, seed)?.into_iter().map(|r| r.mask));
        }
        clock.insert(format!("{}_predict_seconds", set.name), t.elapsed().as_secs_f64());
        let t = Instant::now();
        let (report, runs) = set_report(set, predicted.clone(), c);
        clock.insert(format!("{}_score_seconds", set.name), t.elapsed().as_secs_f64());
        reports.push(report);
        all_runs.push(runs);
        predictions.push(predicted);
    }
    clock.insert("total_seconds".into(), started.elapsed().as_secs_f64());
    let report = EvalReport {
        format_version: 1,
        checkpoint: opts.checkpoint.display().to_string(),
        run: meta.as_ref().map(|m| m.run.clone()),
        step: meta.as_ref().map(|m| m.step),
        preset: predictor.preset().name().to_owned(),
        seed: c.seed,
        eval_set_digest: digest_of(sets, c),
        config: c.clone(),
        sets: reports,
        wall_clock_seconds: clock,
    };
    std::fs::create_dir_all(&opts.out).map_err(|e| EvalError::Io { path: opts.out.clone(), source: e })?;
    crate::report::write_outputs(&opts.out, &report, sets, &predictions, &all_runs)?;
    if let Some(board) = &opts.leaderboard {
        crate::report::append_leaderboard(board, &crate::report::LeaderboardEntry::of(&report, &opts.out))?;
    }
    Ok(report)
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
        let (report, _) = set_report(&set, vec![half], &config);
        let (n, k) = (cells.len() as f64, kept as f64);
        assert!((report.iou.unwrap() - k / n).abs() < 1e-12);
        assert!((report.dice.unwrap() - 2.0 * k / (n + k)).abs() < 1e-12);
        // The full truth (a straight band on an open map) connects; half of it does not.
        assert_eq!(report.connectivity["oracle"], Connectivity { paper: 1.0, strict: 1.0 });
        assert_eq!(report.connectivity["predicted"], Connectivity { paper: 0.0, strict: 0.0 });
        assert_eq!(report.rrt_star["uniform"].runs, 2);
    }
}

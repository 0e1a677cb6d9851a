//! The outputs: `eval.json`, `report.md`, plots (box plots of the six RRT* metrics, convergence
//! curves, example predictions) and the leaderboard, one JSON line per evaluation.

use crate::EvalError;
use crate::evaluate::{ConnectivityOf, EvalReport, SetReport};
use crate::score::{Method, RunOutcome, TaskRuns};
use crate::tasks::EvalSet;
use lodestar_plot::{Labels, Series, box_plot, line_chart};
use lodestar_world::RegionMask;
use lodestar_world::io::save_rgb_atomic;
use lodestar_world::picture::{Canvas, GREEN, ORANGE};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> EvalError + '_ {
    move |source| EvalError::Io { path: path.to_owned(), source }
}

fn plot_err(e: lodestar_plot::PlotError) -> EvalError {
    EvalError::Plot { path: e.path, message: e.message }
}

pub fn write_outputs(
    out: &Path,
    report: &EvalReport,
    sets: &[EvalSet],
    predictions: &[Vec<RegionMask>],
    runs: &[Vec<TaskRuns>],
) -> Result<(), EvalError> {
    let plots = out.join("plots");
    std::fs::create_dir_all(&plots).map_err(io(&plots))?;
    if let (Some(set), Some(pred), Some(r)) = (sets.first(), predictions.first(), runs.first()) {
        box_plots(&plots, r)?;
        convergence(&plots.join("convergence.png"), r)?;
        let target = report.sets.first().map(|s| s.target).unwrap_or_default();
        examples(&plots.join("predictions.png"), set, pred, target, report.config.examples)?;
    }
    let md = markdown(report);
    let p = out.join("report.md");
    lodestar_world::atomic_write(&p, md.as_bytes()).map_err(io(&p))?;
    let p = out.join("eval.json");
    let json = serde_json::to_vec_pretty(report).expect("report serialises");
    lodestar_world::atomic_write(&p, &json).map_err(io(&p))
}

/// A per-run figure the box plots show, one plot each.
#[derive(Debug, Clone, Copy)]
enum RunMetric {
    FirstCostRatio,
    FirstSeconds,
    FirstNodes,
    NearSeconds,
    NearNodes,
    NearIterations,
}

impl RunMetric {
    const ALL: [Self; 6] = [
        Self::FirstCostRatio,
        Self::FirstSeconds,
        Self::FirstNodes,
        Self::NearSeconds,
        Self::NearNodes,
        Self::NearIterations,
    ];

    /// The plot's file name is `box_{key}.png`.
    fn key(self) -> &'static str {
        match self {
            Self::FirstCostRatio => "first_cost_ratio",
            Self::FirstSeconds => "first_seconds",
            Self::FirstNodes => "first_nodes",
            Self::NearSeconds => "near_seconds",
            Self::NearNodes => "near_nodes",
            Self::NearIterations => "near_iterations",
        }
    }

    fn label(self) -> &'static str {
        match self {
            Self::FirstCostRatio => "first-path cost / optimum",
            Self::FirstSeconds => "time to first path (s)",
            Self::FirstNodes => "nodes at first path",
            Self::NearSeconds => "time to (1+ε)·c* (s)",
            Self::NearNodes => "nodes at (1+ε)·c*",
            Self::NearIterations => "iterations to (1+ε)·c*",
        }
    }

    /// The run's value, if it reached the point the metric measures.
    fn of(self, o: &RunOutcome) -> Option<f64> {
        let near = o.near_optimal.first().copied().flatten();
        match self {
            Self::FirstCostRatio => o.first.map(|f| f.cost_ratio),
            Self::FirstSeconds => o.first.map(|f| f.seconds),
            Self::FirstNodes => o.first.map(|f| f.nodes as f64),
            Self::NearSeconds => near.map(|f| f.seconds),
            Self::NearNodes => near.map(|f| f.nodes as f64),
            Self::NearIterations => near.map(|f| f.iterations as f64),
        }
    }
}

fn values(runs: &[TaskRuns], m: Method, metric: RunMetric) -> Vec<f64> {
    runs.iter()
        .flat_map(|tr| tr.runs.iter().filter(|r| r.0 == m).flat_map(|r| r.1.iter()))
        .filter_map(|o| metric.of(o))
        .collect()
}

fn methods_in(runs: &[TaskRuns]) -> Vec<Method> {
    let mut m: Vec<Method> = runs.iter().flat_map(|t| t.runs.iter().map(|r| r.0)).collect();
    m.sort();
    m.dedup();
    m
}

fn box_plots(dir: &Path, runs: &[TaskRuns]) -> Result<(), EvalError> {
    for metric in RunMetric::ALL {
        let groups: Vec<(String, Vec<f64>)> =
            methods_in(runs).into_iter().map(|m| (m.name().to_owned(), values(runs, m, metric))).collect();
        let (key, label) = (metric.key(), metric.label());
        box_plot(&dir.join(format!("box_{key}.png")), &Labels::new(label, "method", label), &groups, (640, 420))
            .map_err(plot_err)?;
    }
    Ok(())
}

/// Median cost / c* over all runs and tasks against time, per method (a run with no path yet
/// does not count at that time).
fn convergence(path: &Path, runs: &[TaskRuns]) -> Result<(), EvalError> {
    let all_t: Vec<f64> = runs
        .iter()
        .flat_map(|t| t.runs.iter().flat_map(|r| r.1.iter().flat_map(|o| o.curve.iter().map(|c| c.0))))
        .collect();
    let (lo, hi) = all_t.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &t| (a.min(t.max(1e-6)), b.max(t)));
    let grid: Vec<f64> =
        if hi > lo { (0..40).map(|i| lo * (hi / lo).powf(i as f64 / 39.0)).collect() } else { vec![lo] };
    let series: Vec<Series> = methods_in(runs)
        .into_iter()
        .map(|m| {
            let curves: Vec<&Vec<(f64, f64)>> = runs
                .iter()
                .flat_map(|t| t.runs.iter().filter(|r| r.0 == m).flat_map(|r| r.1.iter().map(|o| &o.curve)))
                .collect();
            let points = grid
                .iter()
                .filter_map(|&t| {
                    let at: Vec<f64> =
                        curves.iter().filter_map(|c| c.iter().rev().find(|p| p.0 <= t).map(|p| p.1)).collect();
                    crate::score::quartiles(&at).map(|q| (t * 1000.0, q.median))
                })
                .collect();
            Series::new(m.name(), points)
        })
        .collect();
    line_chart(path, &Labels::new("Convergence: median cost / optimum", "time (ms)", "cost / c*"), &series, (800, 450))
        .map_err(plot_err)
}

/// Rows of (map with start and goal, the target's ground truth, prediction).
fn examples(
    path: &Path,
    set: &EvalSet,
    predicted: &[RegionMask],
    target: lodestar_shards::RegionKind,
    n: usize,
) -> Result<(), EvalError> {
    let n = n.min(set.tasks.len());
    if n == 0 {
        return Ok(());
    }
    let tile = 200u32;
    let mut sheet = image::RgbImage::from_pixel(tile * 3 + 8, (tile + 4) * n as u32, image::Rgb([255, 255, 255]));
    for (row, (task, pred)) in set.tasks.iter().zip(predicted).take(n).enumerate() {
        let panels: [Option<(&RegionMask, [u8; 3])>; 3] =
            [None, crate::evaluate::truth_of(task, target).map(|t| (t, GREEN)), Some((pred, ORANGE))];
        for (col, region) in panels.iter().enumerate() {
            let mut canvas = Canvas::of_map(&task.grid, tile);
            if let Some((r, rgb)) = region {
                canvas.region(r, *rgb);
            }
            canvas.start_goal(task.start, task.goal);
            let img = canvas.image();
            image::imageops::replace(
                &mut sheet,
                img,
                (col as u32 * (tile + 4)) as i64,
                (row as u32 * (tile + 4)) as i64,
            );
        }
    }
    save_rgb_atomic(&sheet, path).map_err(|e| EvalError::Plot { path: path.to_owned(), message: e.to_string() })
}

fn pct(v: f64) -> String {
    format!("{:.1}%", 100.0 * v)
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".to_owned(), |x| format!("{x:.digits$}"))
}

fn set_markdown(s: &SetReport, tightest: &str, md: &mut String) {
    use std::fmt::Write as _;
    let _ = writeln!(md, "## {} — {} tasks ({})\n", s.name, s.tasks, s.location);
    let _ = writeln!(md, "| region | connectivity (strict) | connectivity (paper) |\n|---|---|---|");
    for (source, c) in &s.connectivity {
        let _ = writeln!(md, "| {} | {} | {} |", source.name(), pct(c.strict), pct(c.paper));
    }
    if s.connectivity.contains_key(&ConnectivityOf::PredictedRaw) {
        let _ = writeln!(
            md,
            "\n`predicted` is after the checkpoint's post-processing (its threshold, and its repair: start and goal \
             bridged, stray parts dropped); `predicted_raw` is the network's own output (cut at 0) before it."
        );
    }
    let _ = writeln!(md, "\nTarget `{}`: IoU {} · Dice {}\n", s.target, opt(s.iou, 3), opt(s.dice, 3));
    for (kind, o) in &s.overlap {
        let _ = writeln!(md, "- against `{kind}`: IoU {:.3} · Dice {:.3}", o.iou, o.dice);
    }
    let _ = writeln!(md);
    let _ = writeln!(md, "| family | tasks | strict | paper | IoU | Dice |\n|---|---|---|---|---|---|");
    for (f, r) in &s.per_family {
        let _ = writeln!(
            md,
            "| {f} | {} | {} | {} | {} | {} |",
            r.tasks,
            pct(r.connectivity.strict),
            pct(r.connectivity.paper),
            opt(r.iou, 3),
            opt(r.dice, 3)
        );
    }
    let _ = writeln!(
        md,
        "\nRRT* on {} tasks, failure-aware: a run that missed the target counts as slower than every run \
         that reached it, so medians are over all runs (— where the median run missed). Speedup: geometric \
         mean over tasks of the strongest uniform planner's median ÷ the method's (a miss counts as the \
         most any run of any method spent on the task). The `_paper` rows are the paper's setting (RRT*, step 5); their paper speedup is \
         against uniform_paper.\n",
        s.rrt_star_tasks
    );
    let _ = writeln!(
        md,
        "End to end (what a user pays per query): `predicted_concurrent` plans while the network predicts \
         (uniform Informed RRT* at once, the region from when the prediction lands); `*_end_to_end` predict, \
         then plan. `predicted` and `predicted_paper` are the planner alone, the prediction left out. \
         `exact` is the visibility graph (Informed RRT* where it exceeds its budget), timed whole.\n"
    );
    if let Some(e) = &s.exact {
        let _ = writeln!(
            md,
            "Exact planner: {} queries, {} answered within the budget, median {} ms, max {} ms per query.\n",
            e.runs,
            pct(e.finished_share),
            opt(e.seconds.map(|q| q.median * 1e3), 2),
            opt(e.max_seconds.map(|v| v * 1e3), 2)
        );
    }
    let _ = writeln!(
        md,
        "| method | first found | first cost/c* | ε | reached | time (ms) | nodes | speedup (time) | speedup (nodes) | vs | paper speedup (iterations) |\n|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for (m, st) in &s.rrt_star {
        for (eps, n) in &st.near_optimal {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {eps} | {} | {} | {} | {} | {} | {} | {} |",
                m.name(),
                pct(st.first_found_share),
                opt(st.first_cost_ratio.map(|q| q.median), 3),
                pct(n.reached_share),
                opt(n.seconds.and_then(|q| q.median).map(|v| v * 1000.0), 2),
                opt(n.nodes.and_then(|q| q.median), 0),
                opt(n.against_strongest().and_then(|x| x.0.seconds), 2),
                opt(n.against_strongest().and_then(|x| x.0.nodes), 2),
                n.against_strongest().map_or("–", |x| x.1.name()),
                opt(m.paper_baseline().and_then(|b| n.speedups.get(&b)).and_then(|x| x.iterations), 2),
            );
        }
    }
    if !s.rrt_star_groups.is_empty() {
        let eps = tightest;
        let _ = writeln!(
            md,
            "\nBy group, to (1+{eps})·c* (hard: c* / straight line ≥ {}):\n\n| group | tasks | method | reached | time (ms) | speedup (time) | vs |\n|---|---|---|---|---|---|---|",
            crate::score::HARD_DETOUR
        );
        for (g, gr) in &s.rrt_star_groups {
            for (m, st) in &gr.methods {
                if let Some(n) = st.near_optimal.get(eps) {
                    let _ = writeln!(
                        md,
                        "| {g} | {} | {} | {} | {} | {} | {} |",
                        gr.tasks,
                        m.name(),
                        pct(n.reached_share),
                        opt(n.seconds.and_then(|q| q.median).map(|v| v * 1000.0), 2),
                        opt(n.against_strongest().and_then(|x| x.0.seconds), 2),
                        n.against_strongest().map_or("–", |x| x.1.name()),
                    );
                }
            }
        }
    }
    md.push('\n');
}

fn markdown(r: &EvalReport) -> String {
    let mut md = format!(
        "# Evaluation of {}\n\nrun {} · step {} · preset {} · seed {} · eval set {}\n\n",
        r.checkpoint,
        r.run.as_deref().unwrap_or("–"),
        r.step.map_or("–".to_owned(), |s| s.to_string()),
        r.preset,
        r.seed,
        &r.eval_set_digest[..12]
    );
    if let Some(p) = &r.prediction {
        md.push_str(&format!(
            "Prediction ({}): p50 {:.2} ms, p99 {:.2} ms per query over {} queries (batch {}, {} thread, model loaded; \
             the load took {:.1} ms once).\n\n",
            p.preset,
            p.p50_seconds * 1e3,
            p.p99_seconds * 1e3,
            p.queries,
            p.batch,
            p.threads,
            p.load_seconds * 1e3
        ));
    }
    for s in &r.sets {
        set_markdown(s, &format!("{}", r.config.tightest_epsilon()), &mut md);
    }
    md.push_str("Plots: `plots/box_*.png` (the six RRT* metrics), `plots/convergence.png`, `plots/predictions.png` (map · ground truth · prediction).\n");
    md
}

/// One line of `leaderboard.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LeaderboardEntry {
    pub checkpoint: String,
    pub run: Option<String>,
    pub step: Option<u64>,
    pub preset: String,
    pub eval_set_digest: String,
    pub eval_dir: String,
    pub connectivity_strict: f64,
    pub connectivity_paper: f64,
    pub iou: Option<f64>,
    pub dice: Option<f64>,
    /// lodestar's guided planner end to end (`predicted_concurrent`, the prediction counted):
    /// its failure-aware speedup in time to (1 + the tightest ε)·c* against the strongest
    /// planner without a region (the exact planner among them).
    pub speedup: Option<f64>,
    /// The same for the planner alone (`predicted`, the prediction left out).
    #[serde(default)]
    pub speedup_planner_only: Option<f64>,
    /// The paper's figure: heuristic RRT* at step 5 against uniform RRT* at step 5, in iterations
    /// to (1 + the first ε)·c*.
    #[serde(default)]
    pub speedup_paper: Option<f64>,
    /// Strict connectivity on the second set (unseen maps), when evaluated.
    pub unseen_connectivity_strict: Option<f64>,
}

impl LeaderboardEntry {
    pub fn of(r: &EvalReport, out: &Path) -> Self {
        let head = r.headline();
        let strict =
            |s: Option<&SetReport>| s.and_then(|s| s.connectivity.get(&ConnectivityOf::Predicted)).map(|c| c.strict);
        let first_eps = r.config.epsilons.first().copied().unwrap_or(0.05);

        Self {
            checkpoint: r.checkpoint.clone(),
            run: r.run.clone(),
            step: r.step,
            preset: r.preset.clone(),
            eval_set_digest: r.eval_set_digest.clone(),
            eval_dir: out.display().to_string(),
            connectivity_strict: strict(head).unwrap_or(0.0),
            connectivity_paper: head
                .and_then(|s| s.connectivity.get(&ConnectivityOf::Predicted))
                .map_or(0.0, |c| c.paper),
            iou: head.and_then(|s| s.iou),
            dice: head.and_then(|s| s.dice),
            speedup: head
                .and_then(|s| s.speedup(Method::PredictedConcurrent, r.config.tightest_epsilon()))
                .map(|s| s.0),
            speedup_planner_only: head
                .and_then(|s| s.speedup(Method::Predicted, r.config.tightest_epsilon()))
                .map(|s| s.0),
            speedup_paper: head
                .and_then(|s| s.near(Method::PredictedPaper, first_eps))
                .and_then(|n| n.speedups.get(&Method::UniformPaper))
                .and_then(|s| s.iterations),
            unseen_connectivity_strict: strict(r.sets.get(1)),
        }
    }

    /// The metrics [`LeaderboardEntry::metric`] knows; higher is better for each.
    pub const METRICS: [&'static str; 6] =
        ["connectivity_strict", "connectivity_paper", "iou", "dice", "speedup", "unseen_connectivity_strict"];

    /// A metric by name, for ranking.
    pub fn metric(&self, name: &str) -> Option<f64> {
        match name {
            "connectivity_strict" => Some(self.connectivity_strict),
            "connectivity_paper" => Some(self.connectivity_paper),
            "iou" => self.iou,
            "dice" => self.dice,
            "speedup" => self.speedup,
            "unseen_connectivity_strict" => self.unseen_connectivity_strict,
            _ => None,
        }
    }
}

/// Appends one line (one `write` of a whole line, in append mode).
pub fn append_leaderboard(path: &Path, entry: &LeaderboardEntry) -> Result<(), EvalError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let mut line = serde_json::to_string(entry).expect("entry serialises");
    line.push('\n');
    let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(io(path))?;
    f.write_all(line.as_bytes()).map_err(io(path))
}

/// Every entry of a leaderboard (a torn last line is skipped).
pub fn read_leaderboard(path: &Path) -> Result<Vec<LeaderboardEntry>, EvalError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(EvalError::Io { path: PathBuf::from(path), source: e }),
    };
    Ok(text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect())
}

//! `lodestar eval`: scores one checkpoint, or every checkpoint a pattern matches (skipping those
//! already evaluated on the same evaluation set).

use crate::exit::bad_input;
use clap::Args;
use lodestar_checkpoint::{parse_step_name, step_name};
use lodestar_evaluator::evaluate::ConnectivityOf;
use lodestar_evaluator::{
    CarEvalOptions, CarEvalSet, CarReport, EvalOptions, EvalSet, Method, car_set_from_dataset, car_set_from_maps,
    evaluate, evaluate_car, evaluate_unless_done, from_dataset, from_maps,
};
use lodestar_pipeline::Config;
use lodestar_shards::SharedStore;
use lodestar_store::{Dest, is_url};

use super::{CheckpointSource, open_checkpoint};
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Pipeline config (TOML) for `[evaluation]`; without it, the embedded default.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// One checkpoint folder (checkpoints/RUN/step-NNNNNN), or its object-store URL; a run's
    /// folder (checkpoints/RUN) or URL (s3://bucket/runs/RUN) means its `latest` checkpoint.
    #[arg(long, required_unless_present = "checkpoints", conflicts_with = "checkpoints")]
    pub checkpoint: Option<String>,
    /// A glob of checkpoint folders, e.g. 'checkpoints/default/step-*'.
    #[arg(long)]
    pub checkpoints: Option<String>,
    /// The evaluation dataset (folder or object-store URL with manifest.json).
    #[arg(long)]
    pub data: String,
    /// Unseen maps: a dataset of held-out families, or a folder of .map/.png/.yaml maps.
    #[arg(long)]
    pub data_unseen: Vec<String>,
    /// Output folder (default: CHECKPOINT/eval; for a checkpoint in an object store,
    /// eval/RUN-step-NNNNNN here).
    #[arg(long, conflicts_with = "checkpoints")]
    pub out: Option<PathBuf>,
    /// The leaderboard to append to (default: for a run's step RUNS/RUN/step-NNNNNN,
    /// RUNS/leaderboard.jsonl; for any other checkpoint, leaderboard.jsonl beside the report).
    #[arg(long)]
    pub leaderboard: Option<PathBuf>,
    /// Override evaluation.runs.
    #[arg(long)]
    pub runs: Option<u32>,
    /// Override evaluation.rrt_star_tasks.
    #[arg(long)]
    pub rrt_star_tasks: Option<usize>,
    /// Override evaluation.max_tasks.
    #[arg(long)]
    pub max_tasks: Option<usize>,
    /// Evaluate again even when eval.json has this evaluation set already.
    #[arg(long)]
    pub force: bool,
}

/// The sets of the arguments: the dataset, then each unseen set, a dataset where its location
/// is a URL or holds a manifest, else a folder of maps (`maps` sees the sets made before it).
fn sets_of<S>(
    data: &str,
    unseen: &[String],
    dataset: impl Fn(&str, SharedStore) -> anyhow::Result<S>,
    mut maps: impl FnMut(&str, &Path, &[S]) -> anyhow::Result<S>,
) -> anyhow::Result<Vec<S>> {
    let open = |name: &str, loc: &str| dataset(name, Dest::parse(loc)?.into_shared());
    let mut sets = vec![open("test", data)?];
    for (i, loc) in unseen.iter().enumerate() {
        let name = if unseen.len() == 1 { "unseen".to_owned() } else { format!("unseen{}", i + 1) };
        let set = if is_url(loc) || Path::new(loc).join("manifest.json").is_file() {
            open(&name, loc)?
        } else {
            maps(&name, Path::new(loc), &sets)?
        };
        sets.push(set);
    }
    Ok(sets)
}

/// The evaluation sets of the arguments: the dataset, then each unseen set.
pub fn eval_sets(
    data: &str,
    unseen: &[String],
    c: &lodestar_evaluator::EvaluationConfig,
) -> anyhow::Result<Vec<EvalSet>> {
    sets_of(
        data,
        unseen,
        |name, store| Ok(from_dataset(name, store, c.max_tasks, c.seed)?),
        |name, dir, _| Ok(from_maps(name, dir, c.tasks_per_map, c.min_distance_share, c.seed)?),
    )
}

/// The car evaluation sets of the arguments: the car dataset, then each unseen set (a car
/// dataset, or a folder of maps with one task a map and its ground truth made here for the
/// checkpoint's robot: `config.generation.car` of its meta.json).
pub fn car_eval_sets(
    data: &str,
    unseen: &[String],
    c: &lodestar_evaluator::EvaluationConfig,
    meta: &lodestar_gan::ModelMeta,
) -> anyhow::Result<Vec<CarEvalSet>> {
    let delta = meta.config.pointer("/generation/near_optimal_delta").and_then(|v| v.as_f64()).unwrap_or(0.1);
    sets_of(
        data,
        unseen,
        |name, store| Ok(car_set_from_dataset(name, store, c.max_tasks, c.seed)?),
        |name, dir, before| {
            let car = match meta.config.pointer("/generation/car") {
                Some(v) => serde_json::from_value(v.clone())
                    .map_err(|e| bad_input(format!("the checkpoint's meta.json: `config.generation.car`: {e}")))?,
                None => before[0].car,
            };
            Ok(car_set_from_maps(name, dir, car, 1, delta, c.seed)?)
        },
    )
}

/// Where a checkpoint's leaderboard line goes by default: a run's step (`RUNS/RUN/step-NNNNNN`)
/// joins the leaderboard of its folder of runs (`RUNS/leaderboard.jsonl`); any other checkpoint
/// (a shipped model, or one fetched from a store into a temporary folder) writes it beside its
/// report, never into the working directory.
fn default_leaderboard(source: &CheckpointSource, out: &Path) -> PathBuf {
    let ck = &source.dir;
    let is_step = ck.file_name().and_then(|n| n.to_str()).is_some_and(|n| parse_step_name(n).is_some());
    match ck.parent().and_then(Path::parent) {
        Some(runs) if source.url.is_none() && is_step && !runs.as_os_str().is_empty() => runs.join("leaderboard.jsonl"),
        _ => out.join("leaderboard.jsonl"),
    }
}

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    let mut config = Config::load(a.config.as_deref())?.evaluation;
    config.runs = a.runs.unwrap_or(config.runs);
    config.rrt_star_tasks = a.rrt_star_tasks.unwrap_or(config.rrt_star_tasks);
    config.max_tasks = a.max_tasks.unwrap_or(config.max_tasks);
    if let Err((key, value, expected)) = config.check() {
        return Err(bad_input(format!("{key} = {value}: expected {expected}")));
    }
    let checkpoints: Vec<CheckpointSource> = match (&a.checkpoint, &a.checkpoints) {
        (Some(c), _) => vec![open_checkpoint(c)?],
        (None, Some(pattern)) if is_url(pattern) => {
            return Err(bad_input(format!(
                "--checkpoints {pattern:?}: a pattern matches local folders only; pass one --checkpoint URL"
            )));
        }
        (None, Some(pattern)) => {
            let mut v: Vec<PathBuf> = glob::glob(pattern)
                .map_err(|e| bad_input(format!("--checkpoints {pattern:?}: {e}")))?
                .filter_map(Result::ok)
                .filter(|p| lodestar_checkpoint::is_checkpoint(p))
                .collect();
            v.sort();
            if v.is_empty() {
                return Err(bad_input(format!(
                    "--checkpoints {pattern:?} matches no checkpoint folder (with meta.json)"
                )));
            }
            v.into_iter().map(|p| open_checkpoint(&p.to_string_lossy())).collect::<anyhow::Result<_>>()?
        }
        (None, None) => unreachable!("clap requires one"),
    };
    // Point sets are made once, on first use: a car checkpoint reads its own kind.
    let mut point_sets: Option<Vec<EvalSet>> = None;
    for source in checkpoints {
        let ck = &source.dir;
        let out = match &source.url {
            None => ck.join("eval"),
            Some(_) => {
                let meta = lodestar_gan::ModelMeta::load_if_present(ck)?;
                let name = meta.map_or_else(|| "checkpoint".to_owned(), |m| format!("{}-{}", m.run, step_name(m.step)));
                PathBuf::from("eval").join(name)
            }
        };
        let out = a.out.clone().unwrap_or(out);
        let board = default_leaderboard(&source, &out);
        let opts = EvalOptions {
            checkpoint: ck.clone(),
            out: out.clone(),
            config: config.clone(),
            leaderboard: Some(a.leaderboard.clone().unwrap_or(board)),
            label: source.url.clone(),
        };
        let shown = source.url.clone().unwrap_or_else(|| ck.display().to_string());
        let meta = lodestar_gan::ModelMeta::load_if_present(ck)?;
        if let Some(meta) = meta.filter(|m| m.model.conditioning == lodestar_gan::Conditioning::Pose) {
            let sets = car_eval_sets(&a.data, &a.data_unseen, &config, &meta)?;
            let opts = CarEvalOptions {
                checkpoint: ck.clone(),
                out: out.clone(),
                config: config.clone(),
                label: source.url.clone(),
            };
            let report = evaluate_car(&sets, &opts)?;
            print_car_summary(&report, &out);
            continue;
        }
        if point_sets.is_none() {
            point_sets = Some(eval_sets(&a.data, &a.data_unseen, &config)?);
        }
        let sets = point_sets.as_deref().expect("made above");
        let (report, computed) =
            if a.force { (evaluate(sets, &opts)?, true) } else { evaluate_unless_done(sets, &opts)? };
        if computed {
            print_summary(&report, &out);
        } else {
            println!("{shown}: already evaluated on this set ({}); skipped", &report.eval_set_digest[..12]);
        }
    }
    Ok(())
}

pub fn print_summary(r: &lodestar_evaluator::EvalReport, out: &Path) {
    println!("{} (step {})", r.checkpoint, r.step.map_or("?".into(), |s| s.to_string()));
    for s in &r.sets {
        let c = s.connectivity.get(&ConnectivityOf::Predicted);
        let eps = r.config.tightest_epsilon();
        let speed = |m| s.speedup(m, eps).map_or("-".into(), |(v, base)| format!("{v:.2} vs {}", base.name()));
        println!(
            "  {:<8} {:>4} tasks  connectivity strict {:>6}  paper {:>6}  IoU {}  to (1+{eps})·c* ×{} end to end (×{} planner only)",
            s.name,
            s.tasks,
            c.map_or("-".into(), |c| format!("{:.1}%", 100.0 * c.strict)),
            c.map_or("-".into(), |c| format!("{:.1}%", 100.0 * c.paper)),
            s.iou.map_or("-".into(), |v| format!("{v:.3}")),
            speed(Method::PredictedConcurrent),
            speed(Method::Predicted),
        );
    }
    if let Some(p) = &r.prediction {
        println!(
            "  prediction p50 {:.2} ms, p99 {:.2} ms per query (one thread; load {:.0} ms apart)",
            p.p50_seconds * 1e3,
            p.p99_seconds * 1e3,
            p.load_seconds * 1e3
        );
    }
    println!("  report {}", out.join("report.md").display());
}

pub fn print_car_summary(r: &CarReport, out: &Path) {
    println!("{} (step {}, car)", r.checkpoint, r.step.map_or("?".into(), |s| s.to_string()));
    let eps = r.epsilons.iter().copied().fold(0.0, f64::max);
    for s in &r.sets {
        let conn = s.connectivity.get(&lodestar_evaluator::car::CarRegion::Predicted);
        let guided = s.methods.get(&lodestar_evaluator::CarMethod::PredictedHybridInformed);
        let reach = guided.and_then(|m| m.targets.get(&format!("{eps}")));
        let strongest = s.strongest.get(&format!("{eps}")).map_or("-".to_owned(), |m| m.name());
        println!(
            "  {:<8} {:>4} tasks  car connectivity {:>6}  IoU (swept) {}  to {}× best-known ×{} end to end vs {strongest}, {} of runs",
            s.name,
            s.tasks,
            conn.map_or("-".into(), |c| format!("{:.1}%", 100.0 * c.car)),
            s.overlap.get("swept").map_or("-".into(), |o| format!("{:.3}", o.iou)),
            1.0 + eps,
            reach.and_then(|r| r.against_strongest).map_or("-".into(), |v| format!("{v:.2}")),
            reach.map_or("-".into(), |r| format!("{:.0}%", 100.0 * r.reached_share)),
        );
    }
    if let Some(p) = &r.prediction {
        println!(
            "  prediction p50 {:.2} ms, p99 {:.2} ms per query (one thread; load {:.0} ms apart)",
            p.p50_seconds * 1e3,
            p.p99_seconds * 1e3,
            p.load_seconds * 1e3
        );
    }
    println!("  report {}", out.join(lodestar_evaluator::car::CAR_REPORT_MD).display());
}

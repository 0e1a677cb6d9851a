//! `lodestar run`: the whole pipeline on one machine. Generate the dataset and a held-out
//! evaluation set with the local engine, train (resuming), evaluate the last checkpoint (unless
//! it already was, on the same set). Every stage skips or resumes what is done, so a rerun is
//! cheap.

use crate::config::Config;
use crate::error::PipelineError;
use crate::retrain::eval_seed;
use crate::stages::{Engine, eval_options, generate_dataset, train_options};
use lodestar_evaluator::{
    CarEvalOptions, CarReport, EvalReport, car_set_from_dataset, evaluate_car_unless_done, evaluate_unless_done,
    from_dataset,
};
use lodestar_generate::Generated;
use lodestar_shards::{Dataset, LocalDir, SharedStore};
use lodestar_store::Dest;
use lodestar_trainer::TrainSummary;
use std::path::PathBuf;
use std::sync::Arc;

/// Where and how the pipeline runs.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub config: Config,
    /// `shards/` and `checkpoints/` go here.
    pub workdir: PathBuf,
    pub engine: Engine,
    /// A training progress bar (on a terminal).
    pub progress: bool,
}

/// What a run made.
#[derive(Debug)]
pub struct RunOutcome {
    pub data: PathBuf,
    pub dataset: Generated,
    pub eval_data: PathBuf,
    pub eval_dataset: Generated,
    pub train: TrainSummary,
    pub report: Evaluation,
    /// `CHECKPOINT/eval`, where the report and plots are.
    pub eval_out: PathBuf,
    /// False when the checkpoint had been evaluated on the same set already (kept as it was).
    pub evaluated: bool,
}

/// The last stage's report: a point model's, or a car model's (in SE(2)).
#[derive(Debug)]
pub enum Evaluation {
    Point(Box<EvalReport>),
    Car(Box<CarReport>),
}

/// Runs the pipeline; `stage(i, what)` is called as each of the four stages starts.
pub fn run(opts: &RunOptions, mut stage: impl FnMut(usize, &str)) -> Result<RunOutcome, PipelineError> {
    let config = &opts.config;
    let car = config.generation.robot == lodestar_generate::Robot::Car;
    if car && config.model.conditioning != lodestar_gan::Conditioning::Pose {
        return Err(PipelineError::PointModelForCar);
    }
    let name = &config.dataset.name;
    let shards = opts.workdir.join("shards");
    let (data, eval_data) = (shards.join(name), shards.join(format!("{name}-eval")));
    let checkpoints = opts.workdir.join("checkpoints");
    let local = |dir: &PathBuf| Dest::Local(LocalDir::new(dir));
    stage(1, &format!("generate {}", data.display()));
    let dataset = generate_dataset(&opts.engine, &config.spec(), &local(&data), &data.display().to_string())?;
    stage(2, &format!("generate the evaluation set {}", eval_data.display()));
    let mut eval_spec = config.spec();
    eval_spec.dataset.seed = eval_seed(config.dataset.seed);
    eval_spec.dataset.num_shards = config.evaluation.eval_shards;
    let eval_dataset =
        generate_dataset(&opts.engine, &eval_spec, &local(&eval_data), &eval_data.display().to_string())?;
    stage(3, &format!("train run {name} → {}", checkpoints.join(name).display()));
    let store: SharedStore = Arc::new(LocalDir::new(&data));
    let train_opts = train_options(config, name, &checkpoints, true, opts.progress)?;
    let train = lodestar_trainer::train(Arc::new(Dataset::open(store)?), &train_opts)?;
    stage(4, &format!("evaluate {}", train.latest.display()));
    let eval_store: SharedStore = Arc::new(LocalDir::new(&eval_data));
    let eval = eval_options(config, &train.latest, Some(checkpoints.join("leaderboard.jsonl")));
    let c = &config.evaluation;
    let (report, evaluated) = if car {
        let set = car_set_from_dataset("test", eval_store, c.max_tasks, c.seed)?;
        let opts = CarEvalOptions {
            checkpoint: eval.checkpoint.clone(),
            out: eval.out.clone(),
            config: c.clone(),
            label: None,
        };
        let (report, evaluated) = evaluate_car_unless_done(&[set], &opts)?;
        (Evaluation::Car(Box::new(report)), evaluated)
    } else {
        let set = from_dataset("test", eval_store, c.max_tasks, c.seed)?;
        let (report, evaluated) = evaluate_unless_done(&[set], &eval)?;
        (Evaluation::Point(Box::new(report)), evaluated)
    };
    Ok(RunOutcome { data, dataset, eval_data, eval_dataset, train, report, eval_out: eval.out, evaluated })
}

//! Subcommands, one file each.

pub(crate) mod eval;
pub(crate) mod generate;
mod leaderboard;
mod maps;
mod model;
mod plan;
mod retrain;
mod run;
mod shards;
pub(crate) mod train;

use crate::exit::bad_input;
use crate::logging::LogFormat;
use clap::{Args, Parser, Subcommand};
use lodestar_pipeline::Config;
use std::path::{Path, PathBuf};

/// The source tree this binary was built from: where `models/` lives on a fresh clone.
const SOURCE_TREE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

/// Loads a config (the embedded default for `None`) and resolves its paths once: a relative
/// `training.init_from` is looked up in the current directory, then in the source tree, so the
/// embedded default's shipped model is found from anywhere on the machine that built lodestar.
pub(crate) fn load_config(path: Option<&Path>) -> anyhow::Result<Config> {
    let mut config = Config::load(path).map_err(|e| bad_input(e.to_string()))?;
    if let Some(init) = config.training.init_from.take() {
        let candidates: Vec<PathBuf> = if init.is_absolute() {
            vec![init.clone()]
        } else {
            vec![init.clone(), Path::new(SOURCE_TREE).join(&init)]
        };
        let found = candidates.iter().find(|c| c.join("meta.json").is_file()).ok_or_else(|| {
            bad_input(format!(
                "{}: `training.init_from` = {:?}: expected a checkpoint folder with meta.json (looked in {})",
                path.map_or("pipeline/default.toml (embedded)".into(), |p| p.display().to_string()),
                init.display().to_string(),
                candidates.iter().map(|c| c.display().to_string()).collect::<Vec<_>>().join(" and ")
            ))
        })?;
        config.training.init_from = Some(found.clone());
    }
    Ok(config)
}

#[derive(Debug, Parser)]
#[command(name = "lodestar", version, about = "Learned sampling heuristics for RRT* on 2-D grid maps")]
pub struct Cli {
    #[command(flatten)]
    pub global: Global,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Args)]
pub struct Global {
    /// Log format on stderr (filter with LODESTAR_LOG, e.g. LODESTAR_LOG=debug).
    #[arg(long, global = true, value_enum, default_value_t)]
    pub log_format: LogFormat,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The whole pipeline on this machine: generate, train, evaluate, summarise (resumes).
    Run(run::RunArgs),
    /// One scheduled retraining cycle: new shards, train from the promoted checkpoint,
    /// evaluate, promote if better.
    Retrain(retrain::RetrainArgs),
    /// Generate a dataset: one shard (a worker) or all of them with the local engine.
    Generate(generate::GenerateArgs),
    /// Plan a path on a map from a start to a goal.
    Plan(plan::PlanArgs),
    /// Random maps: sample and draw them.
    #[command(subcommand)]
    Maps(maps::MapsCommand),
    /// The GAN: presets and their sizes.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// Evaluate checkpoints: connectivity, IoU, unseen maps, heuristic RRT* against RRT*.
    Eval(eval::EvalArgs),
    /// The evaluations of a checkpoints folder, ranked.
    Leaderboard(leaderboard::LeaderboardArgs),
    /// Train the GAN on a dataset (or resume a run).
    Train(train::TrainArgs),
    /// Datasets: inspect, verify, export a sample, build the manifest.
    #[command(subcommand)]
    Shards(shards::ShardsCommand),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Generate(args) => generate::run(args),
        Command::Plan(args) => plan::run(args),
        Command::Maps(cmd) => maps::run(cmd),
        Command::Model(cmd) => model::run(cmd),
        Command::Shards(cmd) => shards::run(cmd),
        Command::Train(args) => train::run(args),
        Command::Run(args) => run::run(args),
        Command::Retrain(args) => retrain::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Leaderboard(args) => leaderboard::run(args),
    }
}

/// Parses `X,Y` into a point.
pub(crate) fn parse_point(s: &str) -> Result<lodestar_world::Point, String> {
    let (x, y) = s.split_once(',').ok_or_else(|| format!("expected X,Y (e.g. 10.5,20.5), found {s:?}"))?;
    let num = |v: &str| v.trim().parse::<f64>().ok().filter(|f| f.is_finite());
    match (num(x), num(y)) {
        (Some(x), Some(y)) => Ok(lodestar_world::Point::new(x, y)),
        _ => Err(format!("expected two finite numbers X,Y, found {s:?}")),
    }
}

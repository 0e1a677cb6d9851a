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

use crate::logging::LogFormat;
use clap::{Args, Parser, Subcommand};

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

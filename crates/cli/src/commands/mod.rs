//! Subcommands, one file each.

mod completions;
mod config;
pub(crate) mod eval;
pub(crate) mod generate;
mod leaderboard;
mod maps;
mod model;
mod plan;
mod retrain;
mod run;
mod serve;
mod shards;
pub(crate) mod train;

use crate::exit::bad_input;
use crate::logging::LogFormat;
use clap::{Args, Parser, Subcommand};
use lodestar_pipeline::Config;
use std::path::{Path, PathBuf};

/// The package version and the commit it was built from (`build.rs`; "unknown" outside git).
const VERSION: &str = concat!(env!("CARGO_PKG_VERSION"), " (", env!("LODESTAR_COMMIT"), ")");

/// The source tree this binary was built from: where `models/` lives on a fresh clone.
const SOURCE_TREE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

/// A checkpoint a command reads: a local folder, or one fetched from an object store (a
/// checkpoint's URL, or a run's, which names its `latest`) into a temporary folder that lives as
/// long as this value.
pub(crate) struct CheckpointSource {
    pub dir: PathBuf,
    /// The URL it came from.
    pub url: Option<String>,
    _fetched: Option<tempfile::TempDir>,
}

pub(crate) fn open_checkpoint(location: &str) -> anyhow::Result<CheckpointSource> {
    if !lodestar_store::is_url(location) {
        return Ok(CheckpointSource { dir: local_checkpoint(Path::new(location))?, url: None, _fetched: None });
    }
    let dest = lodestar_store::Dest::parse(location)?;
    let tmp = tempfile::Builder::new().prefix("lodestar-checkpoint-").tempdir()?;
    let step = lodestar_trainer::fetch_checkpoint(dest.store(), tmp.path())?;
    let url = if step.is_empty() { dest.store().locate("") } else { dest.store().locate(&step) };
    tracing::info!(checkpoint = %url, "fetched from the store");
    Ok(CheckpointSource { dir: tmp.path().to_owned(), url: Some(url), _fetched: Some(tmp) })
}

/// A local checkpoint folder. A run's folder (no `meta.json`, a `latest` pointer) stands for the
/// checkpoint `latest` names, as a run's URL does ([`lodestar_checkpoint::resolve`]).
fn local_checkpoint(dir: &Path) -> anyhow::Result<PathBuf> {
    Ok(lodestar_checkpoint::resolve(dir)?)
}

/// Loads a config (the embedded default for `None`) and resolves its paths once: a relative
/// `training.init_from` is looked up in the current directory, then in the source tree, so the
/// embedded default's shipped model is found from anywhere on the machine that built lodestar.
pub(crate) fn load_config(path: Option<&Path>) -> anyhow::Result<Config> {
    let mut config = Config::load(path)?;
    if let Some(init) = config.training.init_from.take() {
        let candidates: Vec<PathBuf> = if init.is_absolute() {
            vec![init.clone()]
        } else {
            vec![init.clone(), Path::new(SOURCE_TREE).join(&init)]
        };
        let found = candidates.iter().find(|c| lodestar_checkpoint::is_checkpoint(c)).ok_or_else(|| {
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
#[command(name = "lodestar", version = VERSION, about = "Learned sampling heuristics for RRT* on 2-D grid maps")]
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
    /// Serve plan queries over HTTP (JSON), with maps and models loaded once.
    Serve(serve::ServeArgs),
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
    /// Print the effective config (a file over the built-in defaults), every key, as TOML.
    Config(config::ConfigArgs),
    /// Shell completions for bash, zsh, fish, elvish or PowerShell, to stdout.
    Completions(completions::CompletionsArgs),
    /// The man pages (roff), to stdout or a folder.
    Man(completions::ManArgs),
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Generate(args) => generate::run(args),
        Command::Plan(args) => plan::run(args),
        Command::Serve(args) => serve::run(args),
        Command::Maps(cmd) => maps::run(cmd),
        Command::Model(cmd) => model::run(cmd),
        Command::Shards(cmd) => shards::run(cmd),
        Command::Train(args) => train::run(args),
        Command::Run(args) => run::run(args),
        Command::Retrain(args) => retrain::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Leaderboard(args) => leaderboard::run(args),
        Command::Config(args) => config::run(args),
        Command::Completions(args) => completions::completions(args),
        Command::Man(args) => completions::man(args),
    }
}

/// The arguments `run` and `retrain` share: the config, the working folder, the local engine's
/// workers and the training device.
#[derive(Debug, Args)]
pub(crate) struct WorkArgs {
    /// Pipeline config (TOML; `retrain` reads its `[retrain]` section, e.g. pipeline/retrain.toml);
    /// without it, the embedded pipeline/default.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Where shards/ and checkpoints/ are.
    #[arg(long, default_value = ".")]
    pub workdir: PathBuf,
    /// Worker processes for generation (default: the cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Override training.device: cpu, cuda or cuda:N (CUDA needs a build with --features cuda).
    #[arg(long, value_parser = DEVICES)]
    pub device: Option<String>,
}

impl WorkArgs {
    /// The config with `--device` applied and checked.
    pub fn config(&self) -> anyhow::Result<Config> {
        let mut config = load_config(self.config.as_deref())?;
        if let Some(d) = &self.device {
            config.training.device = d.parse().map_err(|e| bad_input(format!("--device {e}")))?;
        }
        Ok(config)
    }

    pub fn jobs(&self) -> usize {
        default_jobs(self.jobs)
    }
}

/// `--jobs`, or one worker per core.
pub(crate) fn default_jobs(jobs: Option<usize>) -> usize {
    jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))
}

/// A value parser for flags whose values are a few words plus an open pattern (`cuda:N`, a shard
/// number): it lists them for help and completions, and lets the command check the value.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ListedValues(pub &'static [(&'static str, &'static str)]);

impl clap::builder::TypedValueParser for ListedValues {
    type Value = String;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<String, clap::Error> {
        clap::builder::StringValueParser::new().parse_ref(cmd, arg, value)
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = clap::builder::PossibleValue> + '_>> {
        Some(Box::new(self.0.iter().map(|(name, help)| clap::builder::PossibleValue::new(*name).help(*help))))
    }
}

/// `--device`'s values.
pub(crate) const DEVICES: ListedValues =
    ListedValues(&[("cpu", "the CPU"), ("cuda", "GPU 0 (a build with --features cuda)"), ("cuda:N", "GPU N")]);

/// Parses `X,Y` into a point.
pub(crate) fn parse_query_pose(s: &str) -> Result<plan::QueryPose, String> {
    let nums: Option<Vec<f64>> = s.split(',').map(|v| v.trim().parse::<f64>().ok().filter(|f| f.is_finite())).collect();
    match nums.as_deref() {
        Some(&[x, y]) => Ok(plan::QueryPose { point: lodestar_world::Point::new(x, y), theta: None }),
        Some(&[x, y, theta]) => Ok(plan::QueryPose { point: lodestar_world::Point::new(x, y), theta: Some(theta) }),
        _ => Err(format!(
            "expected X,Y (e.g. 10.5,20.5), or X,Y,θ for a car (θ in radians), as finite numbers, found {s:?}"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::Cli;
    use clap::CommandFactory;

    /// Every flag and argument of every subcommand says what it does, and the flags with a
    /// closed set of values list them.
    #[test]
    fn every_argument_has_help() {
        fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
            for arg in cmd.get_arguments() {
                let id = arg.get_id().as_str();
                if id != "help" && id != "version" && arg.get_help().is_none() {
                    missing.push(format!("{path} {id}"));
                }
            }
            for sub in cmd.get_subcommands() {
                if sub.get_about().is_none() {
                    missing.push(format!("{path} {} (about)", sub.get_name()));
                }
                walk(sub, &format!("{path} {}", sub.get_name()), missing);
            }
        }
        let cmd = Cli::command();
        cmd.clone().debug_assert();
        let mut missing = Vec::new();
        walk(&cmd, "lodestar", &mut missing);
        assert!(missing.is_empty(), "arguments without help: {missing:#?}");
        let values = |sub: &[&str], arg: &str| {
            let mut c = &cmd;
            for s in sub {
                c = c.find_subcommand(s).unwrap();
            }
            let a = c.get_arguments().find(|a| a.get_id() == arg).unwrap();
            a.get_possible_values().iter().map(|v| v.get_name().to_owned()).collect::<Vec<_>>()
        };
        assert!(values(&["leaderboard"], "by").contains(&"speedup".to_owned()));
        assert!(values(&["train"], "device").contains(&"cuda".to_owned()));
        assert!(values(&["generate"], "shard_index").contains(&"auto".to_owned()));
    }
}

//! `lodestar generate`: one worker for one shard, or the local engine for the whole dataset.

use crate::exit::bad_input;
use clap::Args;
use lodestar_generate::{Generated, Outcome, generate_shard};
use lodestar_pipeline::{Config, Engine, generate_dataset};
use lodestar_store::Dest;
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Pipeline config (TOML); without it, the embedded pipeline/default.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Dataset folder or object-store URL (s3://bucket/prefix, gs://…, az://…); credentials
    /// come from the environment.
    #[arg(long)]
    pub out: String,
    /// Generate only this shard (a worker). `auto` reads SLURM_ARRAY_TASK_ID or
    /// JOB_COMPLETION_INDEX, and is the default when either is set.
    #[arg(long, value_parser = super::ListedValues(&[
        ("auto", "SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX"),
        ("N", "shard N, from 0"),
    ]))]
    pub shard_index: Option<String>,
    /// Override the config's dataset.num_shards (every worker of a dataset must agree).
    #[arg(long)]
    pub num_shards: Option<u32>,
    /// Override the config's dataset.seed.
    #[arg(long, conflicts_with = "eval_set")]
    pub seed: Option<u64>,
    /// Make the config's held-out evaluation set instead, the one `run` and `retrain` make: its
    /// seed derived from dataset.seed, evaluation.eval_shards shards (`--num-shards` overrides).
    #[arg(long)]
    pub eval_set: bool,
    /// Local engine: worker processes at a time (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Local engine: attempts after the first for a failing shard.
    #[arg(long, default_value_t = 2)]
    pub retries: u32,
    /// Worker: report progress as `progress N` lines on stdout (the local engine reads them).
    #[arg(long, hide = true)]
    pub worker_progress: bool,
}

fn engine_index() -> Option<(String, &'static str)> {
    ["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"]
        .into_iter()
        .find_map(|var| std::env::var(var).ok().map(|v| (v, var)))
}

fn shard_index(arg: Option<&str>, jobs: Option<usize>) -> anyhow::Result<Option<u32>> {
    let raw = match arg {
        Some("auto") => match engine_index() {
            Some((v, var)) => Some((v, var)),
            None => {
                return Err(bad_input(
                    "--shard-index auto: neither SLURM_ARRAY_TASK_ID nor JOB_COMPLETION_INDEX is set",
                ));
            }
        },
        Some(v) => Some((v.to_owned(), "--shard-index")),
        None if jobs.is_none() => engine_index(),
        None => None,
    };
    raw.map(|(v, from)| v.trim().parse::<u32>().map_err(|_| bad_input(format!("{from} = {v:?} is not a shard index"))))
        .transpose()
}

pub fn run(a: GenerateArgs) -> anyhow::Result<()> {
    let mut config = Config::load(a.config.as_deref())?;
    if a.eval_set {
        config.dataset.seed = lodestar_pipeline::retrain::eval_seed(config.dataset.seed);
        config.dataset.num_shards = config.evaluation.eval_shards;
    }
    if let Some(n) = a.num_shards {
        config.dataset.num_shards = n;
    }
    if let Some(s) = a.seed {
        config.dataset.seed = s;
    }
    let text = toml::to_string(&config)?;
    config = Config::from_toml(&text, "the config with its overrides")?;
    let dest = Dest::parse(&a.out)?;
    match shard_index(a.shard_index.as_deref(), a.jobs)? {
        Some(index) => {
            let progress = a.worker_progress;
            let outcome = generate_shard(&config.spec(), index, &dest, |n| {
                if progress {
                    println!("progress {n}");
                }
            })?;
            let samples = match outcome {
                Outcome::Written { location, samples, bytes } => {
                    tracing::info!(shard = index, samples, bytes, %location, "shard committed");
                    samples
                }
                Outcome::AlreadyCommitted { location, samples } => {
                    tracing::info!(shard = index, samples, %location, "shard already committed; skipped");
                    samples
                }
                Outcome::LostRace { location, samples } => {
                    tracing::info!(shard = index, samples, %location, "another attempt committed this shard first; nothing uploaded");
                    samples
                }
            };
            if progress {
                println!("done {samples}");
            }
            Ok(())
        }
        None => {
            let jobs = super::default_jobs(a.jobs);
            let engine = Engine {
                exe: std::env::current_exe()?,
                jobs,
                retries: a.retries,
                progress_bar: std::io::stderr().is_terminal(),
            };
            // The workers get the effective spec (overrides applied), never this config file.
            let Generated { report, location, .. } = generate_dataset(&engine, &config.spec(), &dest, &a.out)?;
            println!(
                "{} shards, {} samples in {:.1} s ({:.0} samples/s) with {jobs} workers → {location}",
                report.shards,
                report.samples,
                report.seconds,
                report.samples as f64 / report.seconds,
            );
            Ok(())
        }
    }
}

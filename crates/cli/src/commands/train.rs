//! `lodestar train`: trains (or resumes) a run on a dataset.

use crate::exit::bad_input;
use clap::Args;
use lodestar_gan::Preset;
use lodestar_pipeline::Config;
use lodestar_pipeline::train_options;
use lodestar_shards::Dataset;
use lodestar_store::{Dest, is_url};
use lodestar_trainer::{RemoteRun, train};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Pipeline config (TOML); without it, the embedded pipeline/default.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Dataset folder or object-store URL holding `manifest.json` and the shards; repeat it to
    /// train on several datasets (parts) as one.
    #[arg(long, required = true)]
    pub data: Vec<String>,
    /// Run name: checkpoints go to CHECKPOINTS/RUN.
    #[arg(long, default_value = "default")]
    pub run: String,
    /// Folder of runs, or an object-store URL (s3://bucket/runs): the run's checkpoints go to
    /// CHECKPOINTS/RUN. With a URL, training works in a temporary staging folder (under TMPDIR)
    /// and publishes each checkpoint to the store, where --resume finds it.
    #[arg(long, default_value = "checkpoints")]
    pub checkpoints: String,
    /// Continue from the run's `latest` checkpoint (starts fresh when it has none).
    #[arg(long)]
    pub resume: bool,
    /// Override model.preset (paper, small, tiny, fast).
    #[arg(long)]
    pub preset: Option<Preset>,
    /// Override training.steps (the step to stop at).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Override training.batch_size.
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Override training.checkpoint_every.
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Override training.seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override training.device: cpu, cuda or cuda:N (CUDA needs a build with --features cuda).
    #[arg(long, value_parser = super::DEVICES)]
    pub device: Option<String>,
}

/// Loads the config and applies the command-line overrides (checked like the file).
pub fn effective_config(args: &TrainArgs) -> anyhow::Result<Config> {
    let mut config = super::load_config(args.config.as_deref())?;
    let t = &mut config.training;
    if let Some(p) = args.preset {
        config.model.preset = p;
        // The embedded default fine-tunes a shipped model; a preset other than its network
        // cannot load those weights, so `--preset` asks for a fresh network instead.
        if let Some(dir) = t.init_from.clone() {
            let meta = lodestar_gan::ModelMeta::load_if_present(&dir)?;
            if let Some(from) = meta.filter(|m| m.model.preset != p) {
                tracing::warn!(
                    init_from = %dir.display(),
                    "--preset {p} differs from `training.init_from` (a {} model): training from scratch",
                    from.model.preset
                );
                t.init_from = None;
            }
        }
    }
    t.steps = args.steps.unwrap_or(t.steps);
    t.batch_size = args.batch_size.unwrap_or(t.batch_size);
    t.checkpoint_every = args.checkpoint_every.unwrap_or(t.checkpoint_every);
    t.seed = args.seed.unwrap_or(t.seed);
    if let Some(d) = &args.device {
        t.device = d.parse().map_err(|e| bad_input(format!("--device {e}")))?;
    }
    if let Err((key, value, expected)) = config.training.check() {
        return Err(bad_input(format!(
            "--{}: {value}: expected {expected}",
            key.trim_start_matches("training.").replace('_', "-")
        )));
    }
    Ok(config)
}

pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    let summary = train_run(&args)?;
    let iou = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("{x:.3}"));
    match &summary.published {
        Some((run, latest)) => {
            println!("run        {run}");
            println!("checkpoint {latest}");
        }
        None => {
            println!("run        {}", summary.run_dir.display());
            println!("checkpoint {}", summary.latest.display());
        }
    }
    println!("steps      {} → {}", summary.start_step, summary.final_step);
    println!(
        "throughput {:.1} samples/s (data wait {:.1}% of the time)",
        summary.samples_per_s,
        100.0 * summary.data_wait_share
    );
    println!("val IoU    {} → {}", iou(summary.initial_val_iou), iou(summary.final_val_iou));
    Ok(())
}

/// Trains as the arguments say and returns the summary.
pub fn train_run(args: &TrainArgs) -> anyhow::Result<lodestar_trainer::TrainSummary> {
    let config = effective_config(args)?;
    let stores = args
        .data
        .iter()
        .map(|d| Dest::parse(d).map(Dest::into_shared).map_err(|e| bad_input(e.to_string())))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let dataset = Arc::new(Dataset::open_parts(stores)?);
    // A run in an object store is trained in a staging folder that lives as long as the run.
    let (staging, remote) = if is_url(&args.checkpoints) {
        let url = format!("{}/{}", args.checkpoints.trim_end_matches('/'), args.run);
        let store = Dest::parse(&url)?.into_shared();
        (Some(tempfile::Builder::new().prefix("lodestar-staging-").tempdir()?), Some(RemoteRun::new(store)))
    } else {
        (None, None)
    };
    let checkpoints = staging.as_ref().map_or_else(|| PathBuf::from(&args.checkpoints), |s| s.path().to_owned());
    let mut opts = train_options(&config, &args.run, &checkpoints, args.resume, std::io::stderr().is_terminal())?;
    opts.stop = Some(stop_on_signals()?);
    opts.remote = remote;
    Ok(train(dataset, &opts)?)
}

/// A flag set by SIGUSR1 or SIGTERM: the warning Slurm sends before a time limit or preemption
/// (`--signal=B:USR1@120`, forwarded by train.sbatch) and what a scheduler's stop sends. The
/// trainer then writes a checkpoint after the current step and stops (exit 75), and a requeued
/// job resumes from it. A thread of its own waits for the signals.
fn stop_on_signals() -> anyhow::Result<Arc<AtomicBool>> {
    use tokio::signal::unix::{SignalKind, signal};
    let flag = Arc::new(AtomicBool::new(false));
    let runtime = tokio::runtime::Builder::new_current_thread().enable_io().build()?;
    // Registered here, before training starts, so no signal falls between.
    let (mut usr1, mut term) = runtime.block_on(async {
        Ok::<_, std::io::Error>((signal(SignalKind::user_defined1())?, signal(SignalKind::terminate())?))
    })?;
    let set = flag.clone();
    std::thread::Builder::new().name("lodestar-signals".into()).spawn(move || {
        runtime.block_on(async {
            let which = tokio::select! {
                _ = usr1.recv() => "SIGUSR1",
                _ = term.recv() => "SIGTERM",
            };
            tracing::warn!(signal = which, "stop requested: the trainer checkpoints after this step and stops");
            set.store(true, Ordering::SeqCst);
        })
    })?;
    Ok(flag)
}

//! `lodestar retrain`: one retraining cycle (for a scheduler to run).

use clap::Args;
use lodestar_pipeline::{RetrainOptions, retrain_cycle};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct RetrainArgs {
    /// Pipeline config with a `[retrain]` section (e.g. pipeline/retrain.toml); without it, the
    /// embedded default.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Where shards/ and checkpoints/ are.
    #[arg(long, default_value = ".")]
    pub workdir: PathBuf,
    /// Worker processes for generation (default: the cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Override training.device: cpu, cuda or cuda:N (CUDA needs a build with --features cuda).
    #[arg(long, value_parser = super::DEVICES)]
    pub device: Option<String>,
}

pub fn run(a: RetrainArgs) -> anyhow::Result<()> {
    let mut config = super::load_config(a.config.as_deref())?;
    if let Some(d) = &a.device {
        config.training.device.clone_from(d);
        if let Err((key, value, expected)) = config.training.check() {
            return Err(crate::exit::bad_input(format!("--device ({key}) {value}: expected {expected}")));
        }
    }
    let jobs = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    let opts = RetrainOptions { config, workdir: a.workdir.clone(), exe: std::env::current_exe()?, jobs };
    let o = retrain_cycle(&opts)?;
    let best = o.previous_best.map_or("none".to_owned(), |b| format!("{b:.4}"));
    println!(
        "cycle {}: {} parts, {} samples; candidate {} has {} {:.4} (promoted: {best}) → {}",
        o.cycle,
        o.parts,
        o.samples,
        o.candidate.display(),
        o.metric_name,
        o.metric,
        if o.promoted { "promoted" } else { "not promoted" }
    );
    Ok(())
}

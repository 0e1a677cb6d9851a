//! `lodestar retrain`: one retraining cycle (for a scheduler to run).

use clap::Args;
use lodestar_pipeline::{RetrainOptions, retrain_cycle};

#[derive(Debug, Args)]
pub struct RetrainArgs {
    #[command(flatten)]
    pub work: super::WorkArgs,
}

pub fn run(a: RetrainArgs) -> anyhow::Result<()> {
    let (config, jobs) = (a.work.config()?, a.work.jobs());
    let opts = RetrainOptions { config, workdir: a.work.workdir.clone(), exe: std::env::current_exe()?, jobs };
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

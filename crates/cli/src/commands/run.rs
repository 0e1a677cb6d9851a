//! `lodestar run`: the whole pipeline on one machine — generate the dataset and a held-out
//! evaluation dataset with the local engine, train (resuming), evaluate the last checkpoint,
//! print a summary. Every stage skips or resumes what is already done, so a rerun is cheap.

use super::eval::eval_sets;
use super::generate::GenerateArgs;
use super::train::{TrainArgs, train_run};
use clap::Args;
use lodestar_evaluator::EvalOptions;
use lodestar_pipeline::retrain::eval_seed;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Pipeline config (TOML); without it, the embedded pipeline/default.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Where shards/ and checkpoints/ go.
    #[arg(long, default_value = ".")]
    pub workdir: PathBuf,
    /// Worker processes for generation (default: the cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Override training.device: cpu, cuda or cuda:N (CUDA needs a build with --features cuda).
    #[arg(long, value_parser = super::DEVICES)]
    pub device: Option<String>,
}

pub fn run(a: RunArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let config = super::load_config(a.config.as_deref())?;
    let name = config.dataset.name.clone();
    let data = a.workdir.join("shards").join(&name);
    let eval_data = a.workdir.join("shards").join(format!("{name}-eval"));
    let checkpoints = a.workdir.join("checkpoints");
    let gen_args = |out: &PathBuf, seed: Option<u64>, shards: Option<u32>| GenerateArgs {
        config: a.config.clone(),
        out: out.display().to_string(),
        shard_index: None,
        num_shards: shards,
        seed,
        jobs: a.jobs,
        retries: 2,
        worker_progress: false,
    };
    eprintln!("[1/4] generate {}", data.display());
    super::generate::run(gen_args(&data, None, None))?;
    eprintln!("[2/4] generate the evaluation set {}", eval_data.display());
    super::generate::run(gen_args(
        &eval_data,
        Some(eval_seed(config.dataset.seed)),
        Some(config.evaluation.eval_shards),
    ))?;
    eprintln!("[3/4] train run {name} → {}", checkpoints.join(&name).display());
    let summary = train_run(&TrainArgs {
        config: a.config.clone(),
        data: vec![data.display().to_string()],
        run: name.clone(),
        checkpoints: checkpoints.clone(),
        resume: true,
        preset: None,
        steps: None,
        batch_size: None,
        checkpoint_every: None,
        seed: None,
        device: a.device.clone(),
    })?;
    eprintln!("[4/4] evaluate {}", summary.latest.display());
    let sets = eval_sets(&eval_data.display().to_string(), &[], &config.evaluation)?;
    let out = summary.latest.join("eval");
    let (report, computed) = lodestar_evaluator::evaluate_unless_done(
        &sets,
        &EvalOptions {
            checkpoint: summary.latest.clone(),
            out: out.clone(),
            config: config.evaluation.clone(),
            leaderboard: Some(checkpoints.join("leaderboard.jsonl")),
        },
    )?;
    if !computed {
        eprintln!("      already evaluated on this set; kept {}", out.join("eval.json").display());
    }
    let manifest = lodestar_shards::Manifest::load(&data)?;
    let head = report.headline().expect("one set");
    let c = head.connectivity.get("predicted");
    let eps = config.evaluation.tightest_epsilon();
    let speedup = head.speedup("predicted", eps);
    let oracle = head.speedup("oracle", eps);
    let reached = |m: &str| head.near(m, eps).map(|n| n.reached_share);
    let pct = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("{:.1}%", 100.0 * x));
    let times = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("×{x:.2}"));
    println!();
    println!("| lodestar run | |");
    println!("|---|---|");
    println!(
        "| dataset | {} samples in {} shards ({}) |",
        manifest.total_samples,
        manifest.shards.len(),
        data.display()
    );
    println!("| evaluation set | {} tasks ({}) |", head.tasks, eval_data.display());
    println!(
        "| training | {} steps of `{}`, {:.1} samples/s, data wait {:.1}% |",
        summary.final_step,
        config.model.preset,
        summary.samples_per_s,
        100.0 * summary.data_wait_share
    );
    println!("| validation IoU | {} |", summary.final_val_iou.map_or("-".into(), |v| format!("{v:.3}")));
    match head.connectivity.get("predicted_raw") {
        Some(raw) => println!(
            "| connectivity (strict / paper) | {} / {} after the repair; {} / {} as predicted |",
            pct(c.map(|c| c.strict)),
            pct(c.map(|c| c.paper)),
            pct(Some(raw.strict)),
            pct(Some(raw.paper))
        ),
        None => {
            println!("| connectivity (strict / paper) | {} / {} |", pct(c.map(|c| c.strict)), pct(c.map(|c| c.paper)))
        }
    }
    println!("| target | {} |", head.target);
    println!(
        "| IoU / Dice | {} / {} |",
        head.iou.map_or("-".into(), |v| format!("{v:.3}")),
        head.dice.map_or("-".into(), |v| format!("{v:.3}"))
    );
    println!(
        "| heuristic Informed RRT* to (1+{eps})·c*: time speedup vs {} (oracle), reached | {} ({}), {} |",
        speedup.map_or("-", |s| s.1),
        times(speedup.map(|s| s.0)),
        times(oracle.map(|s| s.0)),
        pct(reached("predicted"))
    );
    println!("| report | {} |", out.join("report.md").display());
    println!("| plots | {} |", out.join("plots").display());
    println!("| total time | {:.0} s |", started.elapsed().as_secs_f64());
    Ok(())
}

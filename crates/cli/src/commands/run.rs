//! `lodestar run`: the whole pipeline on one machine (`lodestar_pipeline::run`: generate the
//! dataset and a held-out evaluation set, train resuming, evaluate the last checkpoint), then
//! a summary.

use clap::Args;
use lodestar_evaluator::car::{CAR_REPORT_JSON, CAR_REPORT_MD, CarRegion};
use lodestar_evaluator::evaluate::ConnectivityOf;
use lodestar_evaluator::{CarMethod, CarReport, Method};
use lodestar_pipeline::{Engine, Evaluation, RunOptions, RunOutcome};
use std::io::IsTerminal;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub work: super::WorkArgs,
}

pub fn run(a: RunArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let config = a.work.config()?;
    let opts = RunOptions {
        config: config.clone(),
        workdir: a.work.workdir.clone(),
        engine: Engine {
            exe: std::env::current_exe()?,
            jobs: a.work.jobs(),
            retries: 2,
            progress_bar: std::io::stderr().is_terminal(),
        },
        progress: std::io::stderr().is_terminal(),
    };
    let o = lodestar_pipeline::run(&opts, |i, what| eprintln!("[{i}/4] {what}"))?;
    let report = match &o.report {
        Evaluation::Point(report) => report,
        Evaluation::Car(report) => return print_car(&o, report, started),
    };
    if !o.evaluated {
        eprintln!("      already evaluated on this set; kept {}", o.eval_out.join("eval.json").display());
    }
    let (data, eval_data, summary, out) = (&o.data, &o.eval_data, &o.train, &o.eval_out);
    let manifest = &o.dataset.manifest;
    let head = report.headline().expect("one set");
    let c = head.connectivity.get(&ConnectivityOf::Predicted);
    let eps = config.evaluation.tightest_epsilon();
    let speedup = head.speedup(Method::PredictedConcurrent, eps);
    let planner_only = head.speedup(Method::Predicted, eps);
    let oracle = head.speedup(Method::Oracle, eps);
    let reached = |m| head.near(m, eps).map(|n| n.reached_share);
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
    match head.connectivity.get(&ConnectivityOf::PredictedRaw) {
        Some(raw) => println!(
            "| connectivity (strict / paper) | {} / {} after the post-processing; {} / {} as predicted |",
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
        "| guided planning to (1+{eps})·c*, end to end: time speedup vs {}, reached | {}, {} |",
        speedup.map_or("-", |s| s.1.name()),
        times(speedup.map(|s| s.0)),
        pct(reached(Method::PredictedConcurrent))
    );
    println!(
        "| the planner alone (prediction left out), and the oracle region | {}, {} |",
        times(planner_only.map(|s| s.0)),
        times(oracle.map(|s| s.0)),
    );
    if let Some(p) = &report.prediction {
        println!(
            "| prediction per query (p50 / p99, one thread) | {:.2} / {:.2} ms |",
            p.p50_seconds * 1e3,
            p.p99_seconds * 1e3
        );
    }
    println!("| report | {} |", out.join("report.md").display());
    println!("| plots | {} |", out.join("plots").display());
    println!("| total time | {:.0} s |", started.elapsed().as_secs_f64());
    Ok(())
}

/// The summary of a car pipeline: the model against the strongest classical car planner.
fn print_car(o: &RunOutcome, report: &CarReport, started: Instant) -> anyhow::Result<()> {
    if !o.evaluated {
        eprintln!("      already evaluated on this set; kept {}", o.eval_out.join(CAR_REPORT_JSON).display());
    }
    let head = report.sets.first().expect("one set");
    let pct = |v: Option<f64>| v.map_or("-".to_owned(), |x| format!("{:.1}%", 100.0 * x));
    let eps = report.epsilons.iter().copied().fold(0.0, f64::max);
    let key = format!("{eps}");
    let reach = |m: CarMethod| head.methods.get(&m).and_then(|s| s.targets.get(&key));
    let ratio =
        |m: CarMethod| reach(m).and_then(|r| r.against_strongest).map_or("-".to_owned(), |x| format!("×{x:.2}"));
    let strongest = head.strongest.get(&key).map_or("-".to_owned(), |m| m.name());
    let conn = head.connectivity.get(&CarRegion::Predicted);
    println!();
    println!("| lodestar run (car) | |");
    println!("|---|---|");
    println!(
        "| dataset | {} samples in {} shards ({}) |",
        o.dataset.manifest.total_samples,
        o.dataset.manifest.shards.len(),
        o.data.display()
    );
    println!("| evaluation set | {} tasks, {} planned ({}) |", head.tasks, head.planning_tasks, o.eval_data.display());
    println!(
        "| training | {} steps, {:.1} samples/s, data wait {:.1}% |",
        o.train.final_step,
        o.train.samples_per_s,
        100.0 * o.train.data_wait_share
    );
    println!("| validation IoU | {} |", o.train.final_val_iou.map_or("-".into(), |v| format!("{v:.3}")));
    println!(
        "| connectivity (car, confined Hybrid A\\*; point strict) | {} ; {} |",
        pct(conn.map(|c| c.car)),
        pct(conn.map(|c| c.point_strict))
    );
    println!(
        "| IoU against the swept union | {} |",
        head.overlap.get("swept").map_or("-".into(), |o| format!("{:.3}", o.iou))
    );
    println!(
        "| to {}× best-known, end to end, against {strongest} | hybrid-informed + predicted {}, {} of runs; informed RRT\\* + predicted {} |",
        1.0 + eps,
        ratio(CarMethod::PredictedHybridInformed),
        pct(reach(CarMethod::PredictedHybridInformed).map(|r| r.reached_share)),
        ratio(CarMethod::PredictedInformedRrtStar)
    );
    println!(
        "| the oracle regions (computed, cost left out) | swept {}, band {} |",
        ratio(CarMethod::OracleSweptHybridInformed),
        ratio(CarMethod::OracleBandHybridInformed)
    );
    if let Some(p) = &report.prediction {
        println!(
            "| prediction per query (p50 / p99, one thread) | {:.2} / {:.2} ms |",
            p.p50_seconds * 1e3,
            p.p99_seconds * 1e3
        );
    }
    println!("| report | {} |", o.eval_out.join(CAR_REPORT_MD).display());
    println!("| total time | {:.0} s |", started.elapsed().as_secs_f64());
    Ok(())
}

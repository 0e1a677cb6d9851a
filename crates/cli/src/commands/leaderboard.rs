//! `lodestar leaderboard`: the evaluations of a checkpoints folder, ranked.

use crate::exit::bad_input;
use clap::Args;
use lodestar_evaluator::{LeaderboardEntry, read_leaderboard};
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct LeaderboardArgs {
    /// The leaderboard file `eval` appends to.
    #[arg(long, default_value = "checkpoints/leaderboard.jsonl")]
    pub file: PathBuf,
    /// The metric to rank by (higher is better).
    #[arg(long, default_value = "connectivity_strict",
        value_parser = clap::builder::PossibleValuesParser::new(LeaderboardEntry::METRICS.iter().copied()))]
    pub by: String,
    /// Show at most this many rows.
    #[arg(long, default_value_t = 20)]
    pub top: usize,
}

pub fn run(a: LeaderboardArgs) -> anyhow::Result<()> {
    let mut entries = read_leaderboard(&a.file).map_err(|e| bad_input(e.to_string()))?;
    // The newest line per (checkpoint, eval set) wins.
    let mut seen = std::collections::HashSet::new();
    entries.reverse();
    entries.retain(|e| seen.insert((e.checkpoint.clone(), e.eval_set_digest.clone())));
    entries.sort_by(|x, y| {
        y.metric(&a.by).unwrap_or(f64::NEG_INFINITY).total_cmp(&x.metric(&a.by).unwrap_or(f64::NEG_INFINITY))
    });
    let f = |v: Option<f64>, pct: bool| {
        v.map_or("-".to_owned(), |x| if pct { format!("{:.1}%", 100.0 * x) } else { format!("{x:.3}") })
    };
    println!("| rank | checkpoint | preset | strict | paper | IoU | speedup (end to end) | unseen strict | eval set |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (i, e) in entries.iter().take(a.top).enumerate() {
        println!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            i + 1,
            e.checkpoint,
            e.preset,
            f(Some(e.connectivity_strict), true),
            f(Some(e.connectivity_paper), true),
            f(e.iou, false),
            e.speedup.map_or("-".into(), |s| format!("×{s:.2}")),
            f(e.unseen_connectivity_strict, true),
            &e.eval_set_digest[..12.min(e.eval_set_digest.len())],
        );
    }
    if entries.is_empty() {
        println!("(no evaluation in {})", a.file.display());
    }
    Ok(())
}

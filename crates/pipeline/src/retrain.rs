//! One retraining cycle, made to be run by a scheduler (cron, a systemd timer, a Kubernetes
//! CronJob, a Slurm chain): generate the next part of the growing dataset, train from the
//! promoted checkpoint on every part so far, evaluate the candidate on the fixed evaluation set,
//! and promote it (`checkpoints/<run>/best`) only if it beats the promoted one on the configured
//! metric. The cycle's state (`retrain.json`) is written last and atomically, every stage skips
//! what is done, and training is deterministic, so a cycle interrupted anywhere and run again
//! ends in the same state. A lock file keeps a second cycle out.

use crate::config::Config;
use crate::error::PipelineError;
use crate::stages::{Engine, eval_options, train_options};
use lodestar_evaluator::{LeaderboardEntry, evaluate_unless_done, from_dataset};
use lodestar_shards::{Dataset, LocalDir, Manifest, SharedStore};
use lodestar_store::Dest;
use lodestar_trainer::{RunDir, train};
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// `[retrain]`: the cycle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RetrainConfig {
    /// The run whose `best` is promoted (checkpoints/RUN).
    pub run: String,
    /// Shards generated per cycle (each cycle is a new part, `shards/NAME/cycle-NNN`, with the
    /// seed [`cycle_seed`]).
    pub shards_per_cycle: u32,
    /// Generator steps trained per cycle, from the promoted checkpoint.
    pub steps_per_cycle: u64,
    /// The leaderboard metric that decides promotion (higher is better).
    pub metric: String,
    /// A candidate is promoted when its metric exceeds the promoted one's by more than this.
    pub min_improvement: f64,
}

impl Default for RetrainConfig {
    fn default() -> Self {
        Self {
            run: "retrain".into(),
            shards_per_cycle: 2,
            steps_per_cycle: 20,
            metric: "connectivity_strict".into(),
            min_improvement: 0.0,
        }
    }
}

impl RetrainConfig {
    pub fn check(&self) -> Result<(), (&'static str, String, &'static str)> {
        // As RunDir::open requires, checked here before the cycle takes its lock under the name.
        if self.run.is_empty()
            || self.run.starts_with('.')
            || !self.run.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        {
            return Err((
                "retrain.run",
                format!("{:?}", self.run),
                "a run name of letters, digits, - _ . not starting with .",
            ));
        }
        if !(1..=10_000).contains(&self.shards_per_cycle) {
            return Err(("retrain.shards_per_cycle", self.shards_per_cycle.to_string(), "1..=10000"));
        }
        if self.steps_per_cycle == 0 {
            return Err(("retrain.steps_per_cycle", "0".into(), "at least 1"));
        }
        if !LeaderboardEntry::METRICS.contains(&self.metric.as_str()) {
            return Err((
                "retrain.metric",
                format!("{:?}", self.metric),
                "connectivity_strict, connectivity_paper, iou, dice, speedup or unseen_connectivity_strict",
            ));
        }
        if !self.min_improvement.is_finite() {
            return Err(("retrain.min_improvement", self.min_improvement.to_string(), "a finite number"));
        }
        Ok(())
    }
}

// Stream path tags of the derived datasets' seeds.
const EVAL_SET: u64 = 0;
const CYCLE: u64 = 1;

/// The seed of the fixed held-out evaluation set of a dataset seed (`run` and `retrain`).
pub fn eval_seed(seed: u64) -> u64 {
    lodestar_world::rng::derive_seed(seed, &[EVAL_SET])
}

/// The seed of retraining cycle `k`'s part: distinct from every other cycle's and from the
/// evaluation set's, for any number of cycles.
pub fn cycle_seed(seed: u64, k: u64) -> u64 {
    lodestar_world::rng::derive_seed(seed, &[CYCLE, k])
}

/// `checkpoints/<run>/retrain.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RetrainState {
    pub completed_cycles: u64,
    /// The promoted checkpoint (a folder name of the run) and its metric.
    pub best: Option<String>,
    pub best_metric: Option<f64>,
    /// A cycle's trained, not yet judged candidate.
    pub pending: Option<(u64, String)>,
    pub history: Vec<CycleRecord>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CycleRecord {
    pub cycle: u64,
    pub candidate: String,
    pub metric: f64,
    pub promoted: bool,
}

/// What one cycle did.
#[derive(Debug, Clone)]
pub struct CycleOutcome {
    pub cycle: u64,
    pub parts: usize,
    pub samples: u64,
    pub candidate: PathBuf,
    pub metric_name: String,
    pub metric: f64,
    pub previous_best: Option<f64>,
    pub promoted: bool,
}

/// Where the cycle runs and with what.
#[derive(Debug, Clone)]
pub struct RetrainOptions {
    pub config: Config,
    pub workdir: PathBuf,
    /// The `lodestar` binary (generation workers).
    pub exe: PathBuf,
    pub jobs: usize,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> PipelineError + '_ {
    move |source| PipelineError::Io { path: path.to_owned(), source }
}

/// Generates a complete dataset into `out` (skipping committed shards) and writes its manifest.
pub fn generate_dataset(opts: &RetrainOptions, out: &Path, seed: u64, shards: u32) -> Result<Manifest, PipelineError> {
    let mut spec = opts.config.spec();
    spec.dataset.seed = seed;
    spec.dataset.num_shards = shards;
    let engine = Engine { exe: opts.exe.clone(), jobs: opts.jobs, retries: 2, progress_bar: false };
    let dest = Dest::Local(LocalDir::new(out));
    Ok(crate::stages::generate_dataset(&engine, &spec, &dest, &out.display().to_string())?.manifest)
}

fn load_state(path: &Path) -> Result<RetrainState, PipelineError> {
    match std::fs::read(path) {
        Ok(b) => serde_json::from_slice(&b)
            .map_err(|e| PipelineError::State { path: path.to_owned(), message: e.to_string() }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(RetrainState::default()),
        Err(e) => Err(PipelineError::Io { path: path.to_owned(), source: e }),
    }
}

fn save_state(path: &Path, state: &RetrainState) -> Result<(), PipelineError> {
    let json = serde_json::to_vec_pretty(state).expect("state serialises");
    lodestar_world::atomic_write(path, &json).map_err(io(path))
}

/// Runs one cycle.
pub fn retrain_cycle(opts: &RetrainOptions) -> Result<CycleOutcome, PipelineError> {
    let c = &opts.config;
    if c.generation.robot == lodestar_generate::Robot::Car {
        return Err(PipelineError::CarNotTrainable { command: "lodestar retrain" });
    }
    let r = &c.retrain;
    let checkpoints = opts.workdir.join("checkpoints");
    let run_root = checkpoints.join(&r.run);
    std::fs::create_dir_all(&run_root).map_err(io(&run_root))?;
    let lock_path = run_root.join("retrain.lock");
    let lock = File::options().create(true).truncate(false).write(true).open(&lock_path).map_err(io(&lock_path))?;
    match lock.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => return Err(PipelineError::Locked { lock: lock_path }),
        Err(std::fs::TryLockError::Error(e)) => return Err(PipelineError::Io { path: lock_path, source: e }),
    }
    let state_path = run_root.join("retrain.json");
    let mut state = load_state(&state_path)?;
    let cycle = state.completed_cycles;
    let data_root = opts.workdir.join("shards").join(&c.dataset.name);
    // Every part so far (regenerating is a no-op for committed shards), then the eval set.
    let mut parts = Vec::new();
    for k in 0..=cycle {
        let dir = data_root.join(format!("cycle-{k:03}"));
        generate_dataset(opts, &dir, cycle_seed(c.dataset.seed, k), r.shards_per_cycle)?;
        parts.push(dir);
    }
    let eval_dir = opts.workdir.join("shards").join(format!("{}-eval", c.dataset.name));
    generate_dataset(opts, &eval_dir, eval_seed(c.dataset.seed), c.evaluation.eval_shards)?;
    let stores: Vec<SharedStore> = parts.iter().map(|p| Arc::new(LocalDir::new(p)) as SharedStore).collect();
    let dataset = Arc::new(Dataset::open_parts(stores)?);
    let best_dir = state.best.as_ref().map(|b| run_root.join(b));
    let candidate = match &state.pending {
        Some((k, name)) if *k == cycle && lodestar_checkpoint::is_checkpoint(&run_root.join(name)) => {
            run_root.join(name)
        }
        _ => {
            let start = match &best_dir {
                Some(d) => lodestar_trainer::CheckpointMeta::load(d).map_err(lodestar_trainer::TrainError::from)?.step,
                None => 0,
            };
            let mut train_opts = train_options(c, &r.run, &checkpoints, best_dir.is_none(), false)?;
            // The first cycle resumes a killed attempt; later ones start from `best`.
            train_opts.training.steps = start + r.steps_per_cycle;
            train_opts.training.checkpoint_every = train_opts.training.checkpoint_every.min(r.steps_per_cycle);
            train_opts.warm_start = best_dir.clone();
            let summary = train(dataset.clone(), &train_opts)?;
            let name = summary.latest.file_name().unwrap_or_default().to_string_lossy().into_owned();
            state.pending = Some((cycle, name));
            save_state(&state_path, &state)?;
            summary.latest
        }
    };
    let eval_store: SharedStore = Arc::new(LocalDir::new(&eval_dir));
    let set = from_dataset("test", eval_store, c.evaluation.max_tasks, c.evaluation.seed)?;
    let sets = [set];
    let eval = eval_options(c, &candidate, Some(checkpoints.join("leaderboard.jsonl")));
    let (report, _) = evaluate_unless_done(&sets, &eval)?;
    let out = eval.out;
    let metric = LeaderboardEntry::of(&report, &out).metric(&r.metric).unwrap_or(f64::NEG_INFINITY);
    let previous_best = state.best_metric;
    let promoted = previous_best.is_none_or(|b| metric > b + r.min_improvement);
    let name = candidate.file_name().unwrap_or_default().to_string_lossy().into_owned();
    if promoted {
        RunDir::open(&checkpoints, &r.run)?.set_best(&candidate)?;
        state.best = Some(name.clone());
        state.best_metric = Some(metric);
    }
    state.history.push(CycleRecord { cycle, candidate: name, metric, promoted });
    state.pending = None;
    state.completed_cycles = cycle + 1;
    save_state(&state_path, &state)?;
    Ok(CycleOutcome {
        cycle,
        parts: parts.len(),
        samples: dataset.total_samples(),
        candidate,
        metric_name: r.metric.clone(),
        metric,
        previous_best,
        promoted,
    })
}

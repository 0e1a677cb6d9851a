//! The local engine: worker processes of the same binary, at most J at a time, with bounded
//! retries, one progress bar for the dataset, and the manifest at the end.
//!
//! This is an engine for one machine only. Across machines lodestar runs on existing engines
//! (Slurm job arrays, Kubernetes Indexed Jobs) that start the same worker command.

use crate::config::GenerationSpec;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::process::Command;
use tokio::sync::Semaphore;

/// The exit code a worker uses for a bad config or another error no retry can fix.
pub const PERMANENT_FAILURE_CODE: i32 = 3;

/// How the local engine runs.
#[derive(Debug, Clone)]
pub struct PoolOptions {
    /// The `lodestar` binary to run as workers.
    pub exe: PathBuf,
    /// Dataset folder or object-store URL.
    pub out: String,
    /// Worker processes at a time.
    pub jobs: usize,
    /// Attempts after the first for a shard that fails (not for permanent failures).
    pub retries: u32,
    /// Draw a progress bar (on a terminal) instead of logging progress.
    pub progress_bar: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum PoolError {
    #[error("{} of {total} shards failed; the manifest was not written: {}", failed.len(), describe(failed))]
    Failed {
        total: u32,
        failed: Vec<(u32, String)>,
        /// Every failure was permanent (the workers' input can never work).
        permanent: bool,
    },
    #[error("starting worker {exe}: {source}")]
    Spawn { exe: PathBuf, source: std::io::Error },
    #[error("interrupted; the committed shards are complete, and running again finishes the dataset")]
    Interrupted,
    #[error("{location}: {source}")]
    Io { location: String, source: std::io::Error },
    #[error(transparent)]
    Manifest(#[from] lodestar_shards::ManifestError),
}

impl lodestar_world::Classify for PoolError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        match self {
            // Every shard that failed failed for good (a config no worker can use): do not retry.
            Self::Failed { permanent: true, .. } => lodestar_world::ErrorKind::BadInput,
            _ => lodestar_world::ErrorKind::Failed,
        }
    }
}

fn describe(failed: &[(u32, String)]) -> String {
    failed.iter().map(|(i, why)| format!("shard {i}: {why}")).collect::<Vec<_>>().join("; ")
}

/// What a finished local run did (the caller then builds the manifest).
#[derive(Debug, Clone)]
pub struct PoolReport {
    pub shards: u32,
    pub samples: u64,
    pub seconds: f64,
}

/// A complete dataset: what the local engine did, and the manifest it wrote.
#[derive(Debug)]
pub struct Generated {
    pub report: PoolReport,
    pub manifest: lodestar_shards::Manifest,
    /// Where the manifest was written.
    pub location: String,
}

/// Generates every shard of `spec` into `dest` with the local engine (shards already committed
/// are skipped), then builds and writes the manifest: the one way `generate`, `run` and
/// `retrain` make a dataset on one machine. `opts.out` must name `dest`.
pub fn generate_dataset(
    spec: &GenerationSpec,
    dest: &lodestar_store::Dest,
    opts: PoolOptions,
) -> Result<Generated, PoolError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|source| PoolError::Io { location: "the local engine's runtime".into(), source })?;
    let report = runtime.block_on(run_local(spec, opts))?;
    // Object stores block on their own runtime: the manifest is built outside this one.
    drop(runtime);
    let manifest = lodestar_shards::Manifest::build_in(dest.store())?;
    let location = manifest.write_to(dest.store())?;
    Ok(Generated { report, manifest, location })
}

/// Deletes temporary files left by killed writers (they never carry a final shard name; a live
/// writer's is never touched).
pub fn remove_stale_temp_files(dir: &Path) {
    if let Err(e) = lodestar_shards::remove_stale_temps(dir, None) {
        tracing::warn!(dir = %dir.display(), error = %e, "could not clear stale temporary shards");
    }
}

enum Attempt {
    Ok(u64),
    Permanent(String),
    Failed(String),
}

async fn run_worker(
    opts: &PoolOptions,
    spec_file: &Path,
    index: u32,
    threads: usize,
    bar: &ProgressBar,
) -> Result<Attempt, PoolError> {
    let mut cmd = Command::new(&opts.exe);
    cmd.arg("generate")
        .arg("--config")
        .arg(spec_file)
        .arg("--out")
        .arg(&opts.out)
        .arg("--shard-index")
        .arg(index.to_string())
        .arg("--worker-progress");
    cmd.env("RAYON_NUM_THREADS", threads.to_string())
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("JOB_COMPLETION_INDEX")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true);
    let mut child = cmd.spawn().map_err(|source| PoolError::Spawn { exe: opts.exe.clone(), source })?;
    let stdout = child.stdout.take().expect("piped");
    let stderr = child.stderr.take().expect("piped");
    let err_task = tokio::spawn(async move {
        // The error is the tail of stderr; a multi-line one (a TOML error with its caret) ends in
        // a blank line, so the last few non-empty lines are kept, not the last line.
        let mut lines = BufReader::new(stderr).lines();
        let mut tail = std::collections::VecDeque::new();
        while let Ok(Some(line)) = lines.next_line().await {
            if !line.trim().is_empty() {
                if tail.len() == 6 {
                    tail.pop_front();
                }
                tail.push_back(line);
            }
        }
        // With JSON logs the worker's final error is a log line: its `error` field is the text.
        let json_error = tail
            .back()
            .and_then(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .and_then(|v| v["fields"]["error"].as_str().map(str::to_owned));
        json_error.unwrap_or_else(|| Vec::from(tail).join("\n"))
    });
    let mut lines = BufReader::new(stdout).lines();
    let mut reported = 0u64;
    let mut done = None;
    while let Ok(Some(line)) = lines.next_line().await {
        if let Some(n) = line.strip_prefix("progress ").and_then(|n| n.parse::<u64>().ok()) {
            bar.inc(n.saturating_sub(reported));
            reported = reported.max(n);
        } else if let Some(n) = line.strip_prefix("done ").and_then(|n| n.parse::<u64>().ok()) {
            bar.inc(n.saturating_sub(reported));
            reported = reported.max(n);
            done = Some(n);
        }
    }
    let status = child.wait().await.map_err(|source| PoolError::Spawn { exe: opts.exe.clone(), source })?;
    let last_err = err_task.await.unwrap_or_default();
    Ok(match (status.code(), done) {
        (Some(0), Some(n)) => Attempt::Ok(n),
        (Some(PERMANENT_FAILURE_CODE), _) => Attempt::Permanent(last_err),
        (code, _) => {
            // Progress from a failed attempt is taken back; the retry reports it again.
            bar.set_position(bar.position().saturating_sub(reported));
            Attempt::Failed(format!("exit {code:?}: {last_err}"))
        }
    })
}

/// Runs every shard of the dataset on this machine. On success the caller writes the manifest
/// (outside any async runtime, since object stores block on their own).
pub async fn run_local(spec: &GenerationSpec, opts: PoolOptions) -> Result<PoolReport, PoolError> {
    let clock = Instant::now();
    if !lodestar_store::is_url(&opts.out) {
        let dir = Path::new(&opts.out);
        std::fs::create_dir_all(dir).map_err(|source| PoolError::Io { location: opts.out.clone(), source })?;
        remove_stale_temp_files(dir);
    }
    // Workers read the effective spec from a file of this run's own, never the caller's config
    // file (which may change, or hold overrides only the caller applied).
    let spec_dir =
        tempfile::tempdir().map_err(|source| PoolError::Io { location: "a temporary folder".into(), source })?;
    let spec_file = spec_dir.path().join("generation.toml");
    let text = toml::to_string(spec).expect("a spec serialises to TOML");
    std::fs::write(&spec_file, text)
        .map_err(|source| PoolError::Io { location: spec_file.display().to_string(), source })?;
    let spec_file = Arc::new(spec_file);
    let total = spec.dataset.num_shards;
    let jobs = opts.jobs.max(1);
    // Each worker gets its share of the cores (or what RAYON_NUM_THREADS says), so J workers
    // never oversubscribe the machine.
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let threads = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .filter(|&t| t > 0)
        .unwrap_or((cores / jobs).max(1));
    let g = &spec.generation;
    let estimate = total as u64 * spec.dataset.maps_per_shard as u64 * (g.min_tasks + g.max_tasks) as u64 / 2;
    let bar = if opts.progress_bar { ProgressBar::new(estimate) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/~{len} samples {per_sec} ETA {eta}")
            .expect("template")
            .progress_chars("=> "),
    );
    let opts = Arc::new(opts);
    let permits = Arc::new(Semaphore::new(jobs));
    let mut set = tokio::task::JoinSet::new();
    for index in 0..total {
        let (opts, permits, bar, spec_file) = (opts.clone(), permits.clone(), bar.clone(), spec_file.clone());
        set.spawn(async move {
            let _permit = permits.acquire_owned().await.expect("semaphore open");
            let mut why = String::new();
            for attempt in 0..=opts.retries {
                if attempt > 0 {
                    tracing::warn!(shard = index, attempt, reason = %why, "retrying shard");
                    tokio::time::sleep(Duration::from_millis(200 * attempt as u64)).await;
                }
                match run_worker(&opts, &spec_file, index, threads, &bar).await? {
                    Attempt::Ok(n) => return Ok::<_, PoolError>((index, Ok(n))),
                    Attempt::Permanent(e) => return Ok((index, Err((format!("permanent failure: {e}"), true)))),
                    Attempt::Failed(e) => why = e,
                }
            }
            Ok((index, Err((format!("failed {} times, last: {why}", opts.retries + 1), false))))
        });
    }
    let (mut failed, mut permanent) = (Vec::new(), true);
    let mut samples = 0;
    let mut last_log = Instant::now();
    loop {
        tokio::select! {
            joined = set.join_next() => {
                let Some(joined) = joined else { break };
                match joined.expect("worker task does not panic")? {
                    (_, Ok(n)) => samples += n,
                    (i, Err((e, p))) => {
                        failed.push((i, e));
                        permanent &= p;
                    }
                }
                if !opts.progress_bar && last_log.elapsed() > Duration::from_secs(5) {
                    tracing::info!(samples = bar.position(), "generating");
                    last_log = Instant::now();
                }
            }
            _ = tokio::signal::ctrl_c() => {
                set.abort_all();
                while set.join_next().await.is_some() {}
                bar.abandon();
                return Err(PoolError::Interrupted);
            }
        }
    }
    bar.finish_and_clear();
    if !failed.is_empty() {
        failed.sort();
        return Err(PoolError::Failed { total, failed, permanent });
    }
    Ok(PoolReport { shards: total, samples, seconds: clock.elapsed().as_secs_f64() })
}

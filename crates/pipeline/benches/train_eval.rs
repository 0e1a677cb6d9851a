//! Training-data and evaluation figures on a freshly generated dataset (the default config at
//! 4 shards): the loader's throughput into batches, training samples/s and the share of step
//! time spent waiting for data per preset, and evaluation wall time per 100 tasks.
//! `LODESTAR_BENCH_PRESETS=tiny,small` picks presets; `LODESTAR_BENCH_STEPS` the steps timed.

use lodestar_generate::generate_shard;
use lodestar_pipeline::Config;
use lodestar_shards::{Dataset, SharedStore};
use lodestar_shards::{LocalDir, Manifest};
use lodestar_store::Dest;
use lodestar_trainer::{Loader, LoaderOptions, Position, Split, train};
use std::sync::Arc;
use std::time::Instant;

// Measured with the allocator the `lodestar` binary ships with.
lodestar_kernels::shipped_allocator!();

fn main() {
    lodestar_kernels::allocator::keep_freed_memory();
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let config = Config::default_pipeline();
    let dest = Dest::parse(data.to_str().unwrap()).unwrap();
    for i in 0..config.dataset.num_shards {
        generate_shard(&config.spec(), i, &dest, |_| {}).unwrap();
    }
    Manifest::build(&data).unwrap().write(&data).unwrap();
    let store: SharedStore = Arc::new(LocalDir::new(&data));
    let dataset = Arc::new(Dataset::open(store).unwrap());
    let total = dataset.total_samples();
    println!("dataset: {total} samples in {} shards", dataset.shards().len());

    // Loader: batches of 16 model images, three epochs.
    let split = Arc::new(Split::new(&dataset, 0.1, 1));
    let opts = LoaderOptions {
        batch_size: 16,
        seed: 1,
        shuffle_window: 4,
        prefetch: 8,
        point_radius: 1,
        threads: 0,
        target: Default::default(),
        conditioning: Default::default(),
        augment: false,
    };
    let mut loader = Loader::start(dataset.clone(), split, opts, Position::default());
    let t = Instant::now();
    let mut samples = 0;
    while samples < 3 * total as usize {
        let b = loader.next_batch().unwrap();
        let _ = b.tensors(&candle_core::Device::Cpu).unwrap();
        samples += b.size;
    }
    let loader_rate = samples as f64 / t.elapsed().as_secs_f64();
    println!("loader: {loader_rate:.0} samples/s into tensors (batch 16, decode + rasterise + verify)");

    let presets = std::env::var("LODESTAR_BENCH_PRESETS").unwrap_or_else(|_| "tiny,small".into());
    let steps: u64 = std::env::var("LODESTAR_BENCH_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(6);
    let mut last_checkpoint = None;
    for name in presets.split(',') {
        let mut c = config.clone();
        c.model.preset = name.trim().parse().unwrap();
        c.training.steps = steps;
        c.training.batch_size = 8;
        c.training.log_every = steps;
        c.training.validate_every = 1_000_000;
        c.training.checkpoint_every = steps;
        let opts = lodestar_pipeline::train_options(&c, name, &dir.path().join("ck"), false, false).unwrap();
        let s = train(dataset.clone(), &opts).unwrap();
        println!(
            "train {name}: {:.2} samples/s (batch 8, n_critic 2), data wait {:.2}% of the time; loader/trainer = {:.0}×",
            s.samples_per_s,
            100.0 * s.data_wait_share,
            loader_rate / s.samples_per_s
        );
        last_checkpoint = Some(s.latest);
    }

    // Evaluation: the full comparison (every method, 20 runs each: the 100 × every
    // method × 20) on 100 tasks, with the config's budgets and early stops.
    if let Some(ck) = last_checkpoint {
        let mut ec = config.evaluation.clone();
        ec.max_tasks = 100;
        ec.rrt_star_tasks = 100;
        ec.runs = 20;
        let store: SharedStore = Arc::new(LocalDir::new(&data));
        let set = lodestar_evaluator::from_dataset("test", store, ec.max_tasks, ec.seed).unwrap();
        let n = set.tasks.len();
        let t = Instant::now();
        let opts = lodestar_evaluator::EvalOptions {
            checkpoint: ck,
            out: dir.path().join("eval"),
            config: ec,
            leaderboard: None,
            label: None,
        };
        let report = lodestar_evaluator::evaluate(&[set], &opts).unwrap();
        let secs = t.elapsed().as_secs_f64();
        let methods = report.sets[0].rrt_star.len();
        println!(
            "eval: {n} tasks (connectivity ×3 regions, RRT* ×{methods} methods × 20 runs) in {secs:.1} s = {:.1} s per 100 tasks",
            secs * 100.0 / n as f64
        );
    }
}

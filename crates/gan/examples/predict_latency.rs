//! Prediction latency as a user pays it per query: a checkpoint loaded once, then one query at
//! a time (batch 1) on a one-thread pool, on the first task of seeded maps of the five families
//! (201×201). Prints the load time and p50 / p99 of the whole `predict` (rasterising, the
//! network, threshold and repair, the region's map cells).
//!
//! `cargo run --release -p lodestar-gan --example predict_latency -- [CHECKPOINT_DIR]
//! [--queries N] [--maps DIR]` (default `models/near-optimal-tight-small`, 100 queries). With
//! `--maps`, the queries are on the maps of DIR at full size instead (`.map`, `.png`, `.yaml`;
//! e.g. `../shared/maps/movingai`), a seeded task on each in turn: the map's size is the
//! post-processing's cost.

use lodestar_gan::RegionPredictor;
use lodestar_world::rng::stream;
use lodestar_world::{MapFamily, TaskOptions, sample_tasks};
use std::path::PathBuf;
use std::time::Instant;

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    // The one argument that is neither a flag nor a flag's value.
    let dir = (0..args.len())
        .find(|&i| !args[i].starts_with("--") && (i == 0 || !args[i - 1].starts_with("--")))
        .map_or_else(|| PathBuf::from("models/near-optimal-tight-small"), |i| PathBuf::from(&args[i]));
    let flag = |name: &str| args.windows(2).find(|w| w[0] == name).map(|w| w[1].clone());
    let queries: usize = flag("--queries").map_or(100, |n| n.parse().expect("a count"));
    let maps: Option<Vec<lodestar_world::Grid>> = flag("--maps").map(|dir| {
        let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{dir}: {e}"))
            .map(|e| e.expect("a folder entry").path())
            .filter(|p| p.extension().is_some_and(|x| x == "map" || x == "png" || x == "yaml"))
            .collect();
        paths.sort();
        let load = |p: &PathBuf| {
            lodestar_world::io::load_map(p, Default::default()).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        };
        paths.iter().map(load).collect()
    });
    let clock = Instant::now();
    let predictor = RegionPredictor::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let load = clock.elapsed().as_secs_f64();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("a one-thread pool");
    let mut cases = Vec::new();
    for i in 0..queries as u64 {
        let grid = match &maps {
            Some(maps) => maps[i as usize % maps.len()].clone(),
            None => MapFamily::ALL[i as usize % MapFamily::ALL.len()].generate(201, 201, &mut stream(77, &[i])),
        };
        let opts = TaskOptions { min_tasks: 1, max_tasks: 1, ..TaskOptions::default() };
        if let Some(t) = sample_tasks(&grid, &opts, &mut stream(77, &[i, 1])).ok().and_then(|t| t.into_iter().next()) {
            cases.push((grid, t.start, t.goal));
        }
    }
    // One untimed query first: first-touch page faults.
    let (g, s, t) = &cases[0];
    pool.install(|| predictor.predict(g, *s, *t, 0)).expect("a prediction");
    // Each query's time, one at a time on the one-thread pool.
    let time_all = |p: &RegionPredictor| -> Vec<f64> {
        cases
            .iter()
            .enumerate()
            .map(|(k, (grid, start, goal))| {
                let clock = Instant::now();
                let region = pool.install(|| p.predict(grid, *start, *goal, k as u64)).expect("a prediction");
                std::hint::black_box(region);
                clock.elapsed().as_secs_f64()
            })
            .collect()
    };
    let mut whole = time_all(&predictor);
    // The same queries without the repair: what the network and the read-out cost alone.
    let mut bare = predictor;
    bare.repair = lodestar_world::Repair::None;
    let mut unrepaired = time_all(&bare);
    let ms = |v: f64| v * 1e3;
    println!(
        "{} ({}): load {:.1} ms; batch 1, one thread, {} queries on {}: p50 {:.2} ms, p99 {:.2} ms",
        dir.display(),
        bare.preset().name(),
        ms(load),
        whole.len(),
        flag("--maps").map_or_else(|| "201×201 maps".to_owned(), |dir| format!("the maps of {dir}")),
        ms(percentile(&mut whole.clone(), 0.5)),
        ms(percentile(&mut whole, 0.99)),
    );
    println!(
        "the same without the checkpoint's repair: p50 {:.2} ms, p99 {:.2} ms",
        ms(percentile(&mut unrepaired.clone(), 0.5)),
        ms(percentile(&mut unrepaired, 0.99)),
    );
}

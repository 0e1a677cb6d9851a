//! Car ground truth per family, on one thread: the time of each region kind per sample (the
//! band's with its upper bound, [`car_upper_bound`]), and the band's error against the best-known
//! cost (the smaller of anytime Hybrid A*'s and the upper bound), with a digest of every path and
//! band.
//!
//! `cargo run --release -p lodestar-planner --example car_ground_truth [SIZE] [MAPS] [RUNS] [DELTA]
//! [MAX_ITERATIONS]` (defaults: 201² maps, 2 maps × 4 tasks per family, 50 runs of range 16 and at
//! most 20,000 samples, δ = 0.1; the default 4×2 Reeds–Shepp car of radius 8). `pipeline/car.toml`'s
//! settings are `101 2 10 0.1 5000`.

use lodestar_planner::car::*;
use lodestar_world::MapFamily;
use lodestar_world::rng::stream;
use std::hash::Hasher;
use std::time::Instant;

fn arg<T: std::str::FromStr>(i: usize, default: T) -> T {
    std::env::args().nth(i).map_or(default, |a| a.parse().ok().expect("a number"))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() { f64::NAN } else { v[v.len() / 2] }
}

fn main() {
    let (size, maps, runs, delta): (u32, u64, u32, f64) = (arg(1, 201), arg(2, 2), arg(3, 50), arg(4, 0.1));
    let max_iterations: u32 = arg(5, 20_000);
    // One thread: the figures are per core, as the generation target is.
    rayon::ThreadPoolBuilder::new().num_threads(1).build_global().expect("first pool");
    let opts = CarGroundTruthOptions { runs, max_iterations, ..CarGroundTruthOptions::default() };
    let mut digest = std::collections::hash_map::DefaultHasher::new();
    let (mut all_union, mut all_band, mut all_ratio) = (Vec::new(), Vec::new(), Vec::new());
    println!(
        "{size}² maps, {maps} maps × 4 tasks per family, {runs} RRT runs of ≤ {max_iterations}, δ = {delta}, one thread"
    );
    for family in MapFamily::EVERY {
        let (mut union_s, mut band_s, mut ratio, mut cover, mut fails) = (vec![], vec![], vec![], vec![], 0u32);
        for m in 0..maps {
            let grid = family.generate(size, size, &mut stream(2026, &[m, family as u64]));
            let checker = FootprintChecker::new(&grid, Car::default(), MOTION_RESOLUTION).expect("the car fits");
            let tasks =
                sample_car_tasks(&grid, &checker, 4, size as f64 / 4.0, &mut stream(2026, &[m, family as u64, 1]));
            for (t, &(s, g)) in tasks.iter().enumerate() {
                let clock = Instant::now();
                let truth = car_ground_truth(&checker, s, g, &opts, 7, &[m, t as u64]);
                let _region = truth.region(&checker, 64);
                union_s.push(clock.elapsed().as_secs_f64());
                let clock = Instant::now();
                let upper = car_upper_bound(&grid, &checker, s, g, &truth, 7, &[m, t as u64, 1]);
                let band = car_near_optimal_band(&grid, &checker, s, g, delta, upper, &CarBandOptions::default());
                band_s.push(clock.elapsed().as_secs_f64());
                fails += truth.failures;
                digest.write_u32(truth.failures);
                for p in truth.polylines().iter().flatten() {
                    digest.write_u64(p.x.to_bits());
                    digest.write_u64(p.y.to_bits());
                }
                digest.write_u64(band.cost.to_bits());
                digest.write(&band.cells.iter().map(|&c| c as u8).collect::<Vec<_>>());
                // The error: the lattice's cost against the best-known one, and how much of the
                // best-known path's reference cells the band holds.
                let anytime = AnytimeHybrid::new(s, g, HybridAStarOptions::default());
                let hybrid = anytime_hybrid_a_star(&grid, &checker, &anytime, Instant::now());
                let best = [hybrid.cost, upper].into_iter().flatten().fold(f64::INFINITY, f64::min);
                if best.is_finite() && band.lattice_cost.is_finite() {
                    ratio.push(band.lattice_cost / best);
                }
                if let Some(path) = hybrid.path.filter(|p| p.length() <= best * (1.0 + delta)) {
                    let poses = path.poses(0.5);
                    let w = size as usize;
                    let inside = poses
                        .iter()
                        .filter(|p| {
                            let (x, y) = p.point().cell();
                            band.cells[y as usize * w + x as usize]
                        })
                        .count();
                    cover.push(inside as f64 / poses.len() as f64);
                }
            }
        }
        let n = union_s.len() as f64;
        let per_sample = (union_s.iter().sum::<f64>() + band_s.iter().sum::<f64>()) / n;
        println!(
            "{family:>10}: union mean {:.0} ms (median {:.0}), band mean {:.0} ms (median {:.0}): {:.2} samples/s/core; \
             lattice/best median {:.3} [{:.3}, {:.3}]; best path in band {:.0}%; failed runs {fails}/{}",
            union_s.iter().sum::<f64>() / n * 1e3,
            median(union_s.clone()) * 1e3,
            band_s.iter().sum::<f64>() / n * 1e3,
            median(band_s.clone()) * 1e3,
            1.0 / per_sample,
            median(ratio.clone()),
            ratio.iter().copied().fold(f64::INFINITY, f64::min),
            ratio.iter().copied().fold(0.0, f64::max),
            100.0 * cover.iter().sum::<f64>() / cover.len().max(1) as f64,
            runs as usize * union_s.len()
        );
        all_union.extend(union_s);
        all_band.extend(band_s);
        all_ratio.extend(ratio);
    }
    let n = all_union.len() as f64;
    let per_sample = (all_union.iter().sum::<f64>() + all_band.iter().sum::<f64>()) / n;
    println!(
        "all families: {:.0} ms per sample ({:.0} union + {:.0} band), {:.2} samples/s/core; lattice/best median {:.3}",
        per_sample * 1e3,
        all_union.iter().sum::<f64>() / n * 1e3,
        all_band.iter().sum::<f64>() / n * 1e3,
        1.0 / per_sample,
        median(all_ratio)
    );
    println!("digest {:016x}", digest.finish());
}

//! Ground truth per family on the benchmark's fixed tasks (4 maps × 5 tasks per family, 50 RRT
//! runs, step 5), with a digest of every path: a quick check that a faster method gives the same
//! bytes, and a steady target for a profiler (`perf record`).
//!
//! `cargo run --release -p lodestar-planner --example ground_truth_families [passes]`

use lodestar_planner::*;
use lodestar_world::rng::stream;
use lodestar_world::{MapFamily, TaskOptions, sample_tasks};
use std::hash::Hasher;

fn main() {
    let passes: u64 = std::env::args().nth(1).map_or(3, |a| a.parse().expect("passes: a number"));
    let opts = GroundTruthOptions::default();
    let mut digest = std::collections::hash_map::DefaultHasher::new();
    let mut family_means = Vec::new();
    for family in MapFamily::ALL {
        let mut times = Vec::new();
        for m in 0..4u64 {
            let g = family.generate(201, 201, &mut stream(2024, &[m, family as u64]));
            let c = CollisionChecker::new(&g);
            let tasks = sample_tasks(
                &g,
                &TaskOptions { min_tasks: 5, max_tasks: 5, ..TaskOptions::default() },
                &mut stream(2024, &[m, family as u64, 1]),
            )
            .unwrap();
            for (i, t) in tasks.iter().enumerate() {
                for pass in 0..passes {
                    let clock = std::time::Instant::now();
                    let truth = ground_truth(&c, t.start, t.goal, &opts, 7 + pass, &[m, i as u64]);
                    times.push(clock.elapsed().as_secs_f64());
                    digest.write_u32(truth.failures);
                    for p in truth.polylines.iter().flatten() {
                        digest.write_u64(p.x.to_bits());
                        digest.write_u64(p.y.to_bits());
                    }
                }
            }
        }
        times.sort_by(f64::total_cmp);
        let mean = times.iter().sum::<f64>() / times.len() as f64;
        family_means.push(mean);
        println!(
            "{family:>10}: mean {:.3} ms ({:.0} samples/s/core), median {:.3} ms",
            mean * 1e3,
            1.0 / mean,
            times[times.len() / 2] * 1e3
        );
    }
    let mean = family_means.iter().sum::<f64>() / family_means.len() as f64;
    println!("five families: mean {:.3} ms per sample, {:.0} samples/s/core", mean * 1e3, 1.0 / mean);
    println!("digest {:016x}", digest.finish());
}

//! Planner hot paths: one ground-truth sample, collision checks, RRT* iterations, nearest queries.
//!
//! `cargo bench -p lodestar-planner` prints each figure (time per item and items per second).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use kiddo::{KdTree, SquaredEuclidean};
use lodestar_planner::*;
use lodestar_world::rng::stream;
use lodestar_world::{MapFamily, Point, TaskOptions, sample_tasks};
use rand::Rng;
use std::hint::black_box;

/// A fixed seeded set: 4 maps per family, 5 tasks each (start/goal ≥ 50 cells apart).
fn fixed_tasks() -> Vec<(CollisionChecker, Point, Point)> {
    let mut out = Vec::new();
    for family in MapFamily::ALL {
        for m in 0..4u64 {
            let g = family.generate(201, 201, &mut stream(2024, &[m, family as u64]));
            let opts = TaskOptions { min_tasks: 5, max_tasks: 5, ..TaskOptions::default() };
            let c = CollisionChecker::new(&g);
            for t in sample_tasks(&g, &opts, &mut stream(2024, &[m, family as u64, 1])).unwrap() {
                out.push((c.clone(), t.start, t.goal));
            }
        }
    }
    out
}

fn ground_truth_sample(c: &mut Criterion) {
    let tasks = fixed_tasks();
    let opts = GroundTruthOptions::default(); // 50 runs, step 5, goal bias 5%, goal radius 5
    // Per family, mean and median per sample (3 passes over the fixed samples): the hardest
    // families' long runs dominate the mean, which is the throughput a dataset gets.
    let mut per_family: Vec<(MapFamily, Vec<f64>)> = MapFamily::ALL.iter().map(|&f| (f, Vec::new())).collect();
    for pass in 0..3u64 {
        for (i, (checker, s, g)) in tasks.iter().enumerate() {
            let t = std::time::Instant::now();
            black_box(ground_truth(checker, *s, *g, &opts, 7 + pass, &[i as u64]));
            per_family[i / (tasks.len() / MapFamily::ALL.len())].1.push(t.elapsed().as_secs_f64());
        }
    }
    let stats = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        (v.iter().sum::<f64>() / v.len() as f64, v[v.len() / 2], v[v.len() * 9 / 10])
    };
    let mut family_means = Vec::new();
    for (family, v) in &per_family {
        let (mean, median, p90) = stats(v);
        family_means.push(mean);
        println!(
            "ground_truth {family:>10}: mean {:.3} ms ({:.0} samples/s/core), median {:.3} ms, p90 {:.3} ms per 50-run sample",
            mean * 1e3,
            1.0 / mean,
            median * 1e3,
            p90 * 1e3
        );
    }
    let all: Vec<f64> = per_family.iter().flat_map(|(_, v)| v.iter().copied()).collect();
    let (mean, median, p90) = stats(&all);
    // The mean over the five families weighs each family alike (the target: >= 300/s/core).
    let family_mean = family_means.iter().sum::<f64>() / family_means.len() as f64;
    println!(
        "ground_truth: mean {:.3} ms per 50-run sample over {} samples of 5 families ({:.0} samples/s/core; mean of family means {:.0}/s/core); median {:.3} ms ({:.0}/s/core); p90 {:.3} ms",
        mean * 1e3,
        all.len(),
        1.0 / mean,
        1.0 / family_mean,
        median * 1e3,
        1.0 / median,
        p90 * 1e3
    );
    // The near-optimal band (two fast-marching fields) on the same samples, per family: the
    // cost of the `near-optimal` target against the 50-run union above. Twice: alone, and as
    // generation computes it, beside the union, whose shortest path (shortcut, timed with the
    // band) bounds c* so the fronts prune from their first step.
    let mut band_per_family: Vec<(Vec<f64>, Vec<f64>)> = vec![(Vec::new(), Vec::new()); MapFamily::ALL.len()];
    let grids: Vec<lodestar_world::Grid> = MapFamily::ALL
        .iter()
        .flat_map(|&family| (0..4u64).map(move |m| family.generate(201, 201, &mut stream(2024, &[m, family as u64]))))
        .collect();
    for (i, (checker, s, g)) in tasks.iter().enumerate() {
        let grid = &grids[i / 5];
        let truth = ground_truth(checker, *s, *g, &opts, 7, &[i as u64]);
        let t = std::time::Instant::now();
        let alone = black_box(near_optimal_band(grid, *s, *g, 0.05));
        let alone_s = t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let bounded = black_box(near_optimal_band_within(grid, *s, *g, 0.05, truth.upper_bound(checker)));
        let bounded_s = t.elapsed().as_secs_f64();
        assert_eq!(alone.cells, bounded.cells, "task {i}: the bound changed the band");
        let f = &mut band_per_family[i / (tasks.len() / MapFamily::ALL.len())];
        f.0.push(alone_s);
        f.1.push(bounded_s);
    }
    for ((family, v), (_, union)) in MapFamily::ALL.iter().zip(&band_per_family).zip(&per_family) {
        let (mean, median, _) = stats(&v.0);
        let (bounded, bounded_median, _) = stats(&v.1);
        let (union_mean, _, _) = stats(union);
        println!(
            "near_optimal_band {family:>10}: mean {:.3} ms, median {:.3} ms per sample; with the union's shortcut path as bound {:.3} ms, median {:.3} ms ({:.2}x the union's {:.3} ms)",
            mean * 1e3,
            median * 1e3,
            bounded * 1e3,
            bounded_median * 1e3,
            bounded / union_mean,
            union_mean * 1e3
        );
    }
    let mut group = c.benchmark_group("ground_truth");
    group.throughput(Throughput::Elements(tasks.len() as u64));
    group.sample_size(10);
    group.bench_function("all_fixed_samples_mean", |b| {
        b.iter(|| {
            for (i, (checker, s, g)) in tasks.iter().enumerate() {
                black_box(ground_truth(checker, *s, *g, &opts, 7, &[i as u64]));
            }
        })
    });
    group.finish();
}

fn collision_checks(c: &mut Criterion) {
    let g = MapFamily::Clutter.generate(201, 201, &mut stream(1, &[]));
    let checker = CollisionChecker::new(&g);
    let mut rng = stream(2, &[]);
    // RRT-like segments: step 5 from a random point.
    let segs: Vec<(Point, Point)> = (0..4096)
        .map(|_| {
            let a = Point::new(rng.random_range(5.0..196.0), rng.random_range(5.0..196.0));
            let t: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            (a, Point::new(a.x + 5.0 * t.cos(), a.y + 5.0 * t.sin()))
        })
        .collect();
    let mut group = c.benchmark_group("collision");
    group.throughput(Throughput::Elements(segs.len() as u64));
    group.bench_function("segment_step5_clutter", |b| {
        b.iter(|| segs.iter().filter(|(a, b)| checker.segment_free(*a, *b)).count())
    });
    group.finish();
}

fn rrt_star_iterations(c: &mut Criterion) {
    let g = MapFamily::Rectangles.generate(201, 201, &mut stream(3, &[]));
    let checker = CollisionChecker::new(&g);
    let task = sample_tasks(&g, &TaskOptions::default(), &mut stream(3, &[1])).unwrap()[0];
    // Measure how many iterations grow the tree to 5,000 nodes, then time that many.
    let probe = rrt_star(
        &checker,
        &RrtStarRun {
            start: task.start,
            goal: task.goal,
            opts: RrtOptions { max_iterations: 20_000, ..Default::default() },
            star: RrtStarOptions::default(),
            sampler: Sampler::Uniform,
            keep_tree: false,
        },
        &mut stream(4, &[]),
    );
    let per_node = probe.iterations as f64 / probe.nodes as f64;
    let iters = (5000.0 * per_node) as u32;
    let opts = RrtOptions { max_iterations: iters, ..Default::default() };
    let mut group = c.benchmark_group("rrt_star");
    group.throughput(Throughput::Elements(iters as u64));
    group.sample_size(20);
    group.bench_function("iterations_to_5000_nodes", |b| {
        b.iter(|| {
            rrt_star(
                &checker,
                &RrtStarRun { opts, star: RrtStarOptions::default(), ..RrtStarRun::new(task.start, task.goal) },
                &mut stream(4, &[]),
            )
        })
    });
    group.finish();
}

fn nearest(c: &mut Criterion) {
    let mut rng = stream(5, &[]);
    let mut group = c.benchmark_group("nearest");
    for n in [200usize, 1000, 5000] {
        let pts: Vec<Point> =
            (0..n).map(|_| Point::new(rng.random_range(0.0..201.0), rng.random_range(0.0..201.0))).collect();
        let queries: Vec<Point> =
            (0..1024).map(|_| Point::new(rng.random_range(0.0..201.0), rng.random_range(0.0..201.0))).collect();
        let mut buckets = BucketIndex::new(201.0, 201.0, 8.0);
        let mut kd: KdTree<f64, 2> = KdTree::new();
        for (i, p) in pts.iter().enumerate() {
            buckets.insert(*p);
            kd.add(&[p.x, p.y], i as u64);
        }
        group.throughput(Throughput::Elements(queries.len() as u64));
        group.bench_with_input(BenchmarkId::new("lodestar_index", n), &n, |b, _| {
            b.iter(|| queries.iter().map(|q| buckets.nearest(*q).unwrap() as u64).sum::<u64>())
        });
        group.bench_with_input(BenchmarkId::new("kiddo_only", n), &n, |b, _| {
            b.iter(|| queries.iter().map(|q| kd.nearest_one::<SquaredEuclidean>(&[q.x, q.y]).item).sum::<u64>())
        });
    }
    group.finish();
}

/// Car planning's hot paths: steering lengths and the footprint checks (pose, and a motion of
/// 8 cells checked every 0.5), on a clutter map at random free poses.
fn car(c: &mut Criterion) {
    use lodestar_planner::car::{Car, FootprintChecker, MOTION_RESOLUTION, Motion};
    use lodestar_world::Pose;
    use std::f64::consts::PI;
    let grid = MapFamily::Clutter.generate(201, 201, &mut stream(5, &[]));
    let car = Car::default();
    let checker = FootprintChecker::new(&grid, car, MOTION_RESOLUTION).unwrap();
    let mut rng = stream(6, &[]);
    let pose = |rng: &mut lodestar_world::rng::StreamRng| {
        Pose::new(rng.random::<f64>() * 201.0, rng.random::<f64>() * 201.0, rng.random_range(-PI..PI))
    };
    let pairs: Vec<(Pose, Pose)> = (0..1024).map(|_| (pose(&mut rng), pose(&mut rng))).collect();
    let free: Vec<Pose> =
        (0..100_000).map(|_| pose(&mut rng)).filter(|&p| checker.pose_free_grown(p)).take(1024).collect();
    let motions: Vec<_> = free
        .iter()
        .map(|&a| {
            let b = Pose::new(a.x + 8.0 * a.theta.cos(), a.y + 8.0 * a.theta.sin(), a.theta + 0.5);
            Motion::ReedsShepp.path(a, b, car.turning_radius)
        })
        .collect();
    let mut group = c.benchmark_group("car");
    group.throughput(Throughput::Elements(pairs.len() as u64));
    for motion in [Motion::ReedsShepp, Motion::Dubins] {
        group.bench_function(format!("{}_length", motion.name()), |b| {
            b.iter(|| pairs.iter().map(|&(a, g)| motion.distance(a, g, 8.0)).sum::<f64>())
        });
    }
    group.throughput(Throughput::Elements(free.len() as u64));
    group.bench_function("footprint_pose_exact", |b| b.iter(|| free.iter().filter(|&&p| checker.pose_free(p)).count()));
    group.throughput(Throughput::Elements(motions.len() as u64));
    group.bench_function("footprint_motion_8_cells", |b| {
        b.iter(|| motions.iter().filter(|m| checker.path_free(m)).count())
    });
    group.finish();
}

criterion_group!(benches, ground_truth_sample, collision_checks, rrt_star_iterations, nearest, car);
criterion_main!(benches);

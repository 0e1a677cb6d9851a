//! Behaviour of the collision checker, the planners and the ground truth on real generated maps.

use lodestar_planner::*;
use lodestar_world::rng::stream;
use lodestar_world::{Grid, MapFamily, Point, TaskOptions, sample_tasks};
use proptest::prelude::*;

mod car;

/// Independent oracle: does the segment meet the open interior of cell (cx, cy)? (Liang–Barsky.)
fn meets_open_cell(a: Point, b: Point, cx: i64, cy: i64) -> bool {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in
        [(-dx, a.x - cx as f64), (dx, (cx + 1) as f64 - a.x), (-dy, a.y - cy as f64), (dy, (cy + 1) as f64 - a.y)]
    {
        if p == 0.0 {
            if q <= 0.0 {
                return false;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    t0 < t1
}

fn random_grid(seed: u64, density: f64) -> Grid {
    use rand::Rng;
    let mut rng = stream(seed, &[99]);
    let cells = (0..40 * 40).map(|_| rng.random_bool(density)).collect();
    Grid::from_cells(40, 40, cells).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// In general position the exact checker equals the per-cell clipping oracle, and every hit
    /// of a fine sampler is a hit of the checker.
    #[test]
    fn collision_matches_oracle_and_sampler(
        seed in 0u64..50, density in 0.0f64..0.4,
        ax in 0.01f64..39.99, ay in 0.01f64..39.99, bx in 0.01f64..39.99, by in 0.01f64..39.99,
    ) {
        let g = random_grid(seed, density);
        let c = CollisionChecker::new(&g);
        let (a, b) = (Point::new(ax, ay), Point::new(bx, by));
        let oracle = (0..40).any(|y| (0..40).any(|x| g.is_obstacle(x, y) && meets_open_cell(a, b, x, y)));
        prop_assert_eq!(c.segment_free(a, b), !oracle);
        let samples = 4000;
        let sampled_hit = (0..=samples).any(|i| {
            let t = i as f64 / samples as f64;
            let p = Point::new(a.x + (b.x - a.x) * t, a.y + (b.y - a.y) * t);
            g.is_obstacle(p.x.floor() as i64, p.y.floor() as i64)
        });
        if sampled_hit { prop_assert!(!c.segment_free(a, b)); }
    }

    /// Lattice-aligned segments (the visibility graph's) agree with the oracle plus the corner
    /// and seam rules, checked by brute force at every vertex and unit edge.
    #[test]
    fn lattice_segments_follow_corner_rules(
        seed in 0u64..50, density in 0.0f64..0.3,
        ax in 1i64..39, ay in 1i64..39, bx in 1i64..39, by in 1i64..39,
    ) {
        let g = random_grid(seed, density);
        let c = CollisionChecker::new(&g);
        let (a, b) = (Point::new(ax as f64, ay as f64), Point::new(bx as f64, by as f64));
        let interior = (0..40).any(|y| (0..40).any(|x| g.is_obstacle(x, y) && meets_open_cell(a, b, x, y)));
        // Brute force over lattice points on the segment (exact integer test).
        let (dx, dy) = (bx - ax, by - ay);
        let mut corner = false;
        for x in 0..=40i64 { for y in 0..=40i64 {
            let on = (x - ax) * dy - (y - ay) * dx == 0
                && (x - ax) * (x - bx) <= 0 && (y - ay) * (y - by) <= 0;
            if !on { continue; }
            let o = |i: i64, j: i64| g.is_obstacle(i, j);
            let (bl, br, tl, tr) = (o(x - 1, y - 1), o(x, y - 1), o(x - 1, y), o(x, y));
            let n = bl as u8 + br as u8 + tl as u8 + tr as u8;
            if n >= 3 || (n == 2 && ((bl && tr) || (br && tl))) { corner = true; }
        }}
        let mut seam = false;
        if dx == 0 { for y in ay.min(by)..ay.max(by) { if g.is_obstacle(ax - 1, y) && g.is_obstacle(ax, y) { seam = true; } } }
        if dy == 0 { for x in ax.min(bx)..ax.max(bx) { if g.is_obstacle(x, ay - 1) && g.is_obstacle(x, ay) { seam = true; } } }
        prop_assert_eq!(c.segment_free(a, b), !(interior || corner || seam));
    }
}

fn tasks_of(family: MapFamily, seed: u64) -> (Grid, Vec<(Point, Point)>) {
    let g = family.generate(201, 201, &mut stream(seed, &[0]));
    let opts = TaskOptions { min_tasks: 3, max_tasks: 3, ..TaskOptions::default() };
    let t = sample_tasks(&g, &opts, &mut stream(seed, &[1])).unwrap();
    (g, t.into_iter().map(|t| (t.start, t.goal)).collect())
}

fn assert_valid_path(c: &CollisionChecker, path: &[Point], s: Point, g: Point) {
    assert_eq!(path.first(), Some(&s));
    assert_eq!(path.last(), Some(&g));
    for w in path.windows(2) {
        assert!(c.segment_free(w[0], w[1]), "segment {:?} collides", w);
    }
}

#[test]
fn every_planner_path_is_valid_and_never_beats_the_optimum() {
    for family in MapFamily::ALL {
        let (grid, tasks) = tasks_of(family, 3);
        let c = CollisionChecker::new(&grid);
        for (i, &(s, g)) in tasks.iter().enumerate() {
            let opt = optimal_path(&c, s, g).unwrap().expect("tasks are connected");
            assert_valid_path(&c, &opt.path, s, g);
            let rrt_opts = RrtOptions { max_iterations: 50_000, ..RrtOptions::default() };
            let r = rrt(&c, s, g, &rrt_opts, false, &mut stream(1, &[i as u64]));
            let path = r.path.as_ref().expect("RRT solves a connected task at 50k iterations");
            assert_valid_path(&c, path, s, g);
            assert!(r.cost.unwrap() >= opt.cost - 1e-9);
            let star = RrtStarOptions::default();
            let rs = rrt_star(
                &c,
                &RrtStarRun {
                    start: s,
                    goal: g,
                    opts: RrtOptions { max_iterations: 3000, ..rrt_opts },
                    star,
                    sampler: Sampler::Uniform,
                    keep_tree: false,
                },
                &mut stream(2, &[i as u64]),
            );
            if let Some(p) = &rs.path {
                assert_valid_path(&c, p, s, g);
                assert!(
                    rs.cost.unwrap() >= opt.cost - 1e-9,
                    "{family}: RRT* {} below optimum {}",
                    rs.cost.unwrap(),
                    opt.cost
                );
                // History is strictly improving and ends at the result.
                assert!(rs.history.windows(2).all(|w| w[1].cost < w[0].cost));
                assert_eq!(rs.history.last().map(|h| h.cost), rs.cost);
            }
            let region: Vec<u32> = (0..grid.cells().len() as u32).filter(|&k| !grid.cells()[k as usize]).collect();
            let h = rrt_star(
                &c,
                &RrtStarRun {
                    start: s,
                    goal: g,
                    opts: RrtOptions { max_iterations: 3000, ..rrt_opts },
                    star,
                    sampler: Sampler::Region { region: &RegionCells::new(region.clone(), grid.width(), s, g), mu: 0.1 },
                    keep_tree: false,
                },
                &mut stream(3, &[i as u64]),
            );
            if let Some(p) = &h.path {
                assert_valid_path(&c, p, s, g);
                assert!(h.cost.unwrap() >= opt.cost - 1e-9);
            }
        }
    }
}

#[test]
fn rrt_star_approaches_the_optimum_on_open_maps() {
    let grid = Grid::new(201, 201);
    let c = CollisionChecker::new(&grid);
    let (s, g) = (Point::new(10.5, 20.5), Point::new(180.5, 170.5));
    let opt = optimal_path(&c, s, g).unwrap().unwrap().cost;
    let opts = RrtOptions { max_iterations: 60_000, ..RrtOptions::default() };
    let star = RrtStarOptions { radius_cap: Some(20.0), ..RrtStarOptions::default() };
    let r = rrt_star(&c, &RrtStarRun { opts, star, ..RrtStarRun::new(s, g) }, &mut stream(5, &[]));
    let cost = r.cost.unwrap();
    assert!(cost >= opt - 1e-9 && cost <= 1.05 * opt, "cost {cost} vs optimum {opt}");
}

#[test]
fn stop_at_cost_stops_early() {
    let c = CollisionChecker::new(&Grid::new(201, 201));
    let (s, g) = (Point::new(10.5, 20.5), Point::new(180.5, 170.5));
    let opt = s.distance(g);
    let star = RrtStarOptions { stop_at_cost: Some(1.2 * opt), ..RrtStarOptions::default() };
    let r = rrt_star(
        &c,
        &RrtStarRun {
            start: s,
            goal: g,
            opts: RrtOptions { max_iterations: 100_000, ..RrtOptions::default() },
            star,
            sampler: Sampler::Uniform,
            keep_tree: false,
        },
        &mut stream(6, &[]),
    );
    assert!(r.cost.unwrap() <= 1.2 * opt);
    assert!(r.iterations < 100_000);
}

#[test]
fn ground_truth_is_identical_across_thread_counts() {
    let (grid, tasks) = tasks_of(MapFamily::Rooms, 11);
    let c = CollisionChecker::new(&grid);
    let opts = GroundTruthOptions::default();
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| ground_truth_tasks(&c, &tasks, &opts, 42, &[0, 0]))
    };
    let one = run(1);
    assert_eq!(one, run(2));
    assert_eq!(one, run(3));
    for gt in &one {
        assert_eq!(gt.runs, 50);
        assert!(gt.polylines.len() as u32 + gt.failures == 50);
        assert!(gt.region(201, 201, 64, 1).count() > 0);
    }
}

/// Planning settings: OMPL's default range, Karaman–Frazzoli radius capped at it.
fn planning(checker: &CollisionChecker, iterations: u32) -> RrtOptions {
    RrtOptions {
        step: default_range(checker.width(), checker.height()),
        max_iterations: iterations,
        ..RrtOptions::default()
    }
}

#[test]
fn informed_rrt_star_paths_are_valid_and_converge_on_every_family() {
    for family in MapFamily::ALL {
        let (grid, tasks) = tasks_of(family, 21);
        let c = CollisionChecker::new(&grid);
        for (i, &(s, g)) in tasks.iter().take(3).enumerate() {
            let opt = optimal_path(&c, s, g).unwrap().expect("connected").cost;
            let free: Vec<u32> = (0..grid.cells().len() as u32).filter(|&k| !grid.cells()[k as usize]).collect();
            let region = RegionCells::new(free, grid.width(), s, g);
            for sampler in [Sampler::Uniform, Sampler::Region { region: &region, mu: 0.1 }] {
                let star = RrtStarOptions { informed: true, ..RrtStarOptions::default() };
                let r = rrt_star(
                    &c,
                    &RrtStarRun { opts: planning(&c, 20_000), star, sampler, ..RrtStarRun::new(s, g) },
                    &mut stream(8, &[i as u64]),
                );
                let path = r.path.as_ref().expect("informed RRT* solves at 20k iterations");
                assert_valid_path(&c, path, s, g);
                let cost = r.cost.unwrap();
                assert!(cost >= opt - 1e-9, "{family}: {cost} below the optimum {opt}");
                // 20k iterations at the default range are far past convergence on 201×201 maps.
                assert!(cost <= 1.05 * opt, "{family} task {i}: informed cost {cost} vs optimum {opt}");
                assert!(r.history.windows(2).all(|w| w[1].cost < w[0].cost));
            }
        }
    }
}

#[test]
fn informed_rrt_star_grows_inside_the_ellipse_of_its_best_path() {
    // Samples after the first path lie in its ellipse; a node steered from an older node outside
    // it can land outside, but rarely. Uniform RRT* keeps filling the whole map.
    let c = CollisionChecker::new(&Grid::new(201, 201));
    let (s, g) = (Point::new(20.5, 100.5), Point::new(180.5, 100.5));
    let outside_share = |informed: bool| {
        let star = RrtStarOptions { informed, ..RrtStarOptions::default() };
        let r = rrt_star(
            &c,
            &RrtStarRun { opts: planning(&c, 3000), star, keep_tree: true, ..RrtStarRun::new(s, g) },
            &mut stream(9, &[]),
        );
        let first = *r.history.first().expect("a path on an open map");
        let late: Vec<Point> = r.tree.as_ref().unwrap().iter().skip(first.nodes as usize).map(|e| e.1).collect();
        assert!(late.len() > 1000);
        late.iter().filter(|p| p.distance(s) + p.distance(g) > first.cost + 1e-9).count() as f64 / late.len() as f64
    };
    let (informed, uniform) = (outside_share(true), outside_share(false));
    assert!(informed < 0.05, "informed: {informed} of late nodes outside the ellipse");
    assert!(uniform > 0.5, "uniform: {uniform} of late nodes outside the ellipse");
}

#[test]
fn a_time_limit_stops_the_run_and_an_unsolved_run_gets_longer() {
    let (grid, tasks) = tasks_of(MapFamily::Corridors, 4);
    let c = CollisionChecker::new(&grid);
    let (s, g) = tasks[0];
    let star = RrtStarOptions { time_limit: Some(0.02), ..RrtStarOptions::default() };
    let r =
        rrt_star(&c, &RrtStarRun { opts: planning(&c, u32::MAX), star, ..RrtStarRun::new(s, g) }, &mut stream(10, &[]));
    assert!(r.iterations < u32::MAX, "the time limit ended the run");
    assert!(r.seconds >= 0.02);
    // With no time to find a path, the unsolved limit keeps the run going until it has one.
    let star = RrtStarOptions { time_limit: Some(0.0), unsolved_time_limit: Some(5.0), ..RrtStarOptions::default() };
    let r =
        rrt_star(&c, &RrtStarRun { opts: planning(&c, u32::MAX), star, ..RrtStarRun::new(s, g) }, &mut stream(10, &[]));
    assert!(r.solved(), "the unsolved limit ran on to a first path");
    assert_eq!(r.history.len(), 1, "and stopped at it");
}

#[test]
fn a_late_region_leaves_the_run_uniform_until_it_arrives() {
    let (grid, tasks) = tasks_of(MapFamily::Rooms, 5);
    let c = CollisionChecker::new(&grid);
    let (s, g) = tasks[0];
    let free: Vec<u32> = (0..grid.cells().len() as u32).filter(|&k| !grid.cells()[k as usize]).collect();
    let region = RegionCells::new(free, grid.width(), s, g);
    let star = RrtStarOptions { informed: true, ..RrtStarOptions::default() };
    let run = |sampler: Sampler<'_>| {
        rrt_star(
            &c,
            &RrtStarRun { opts: planning(&c, 4000), star, sampler, ..RrtStarRun::new(s, g) },
            &mut stream(3, &[]),
        )
    };
    let uniform = run(Sampler::Uniform);
    let at = uniform.history.first().expect("a path in 4000 iterations").iteration + 200;
    let late = run(Sampler::Late { arrival: Arrival::AtIteration(at, &region), mu: 0.1 });
    assert_eq!(late.region_arrived.map(|a| a.0), Some(at));
    assert_eq!(uniform.region_arrived, None);
    // Identical draws before the switch: every improvement before it is the uniform run's.
    let before = |r: &PlanResult| -> Vec<(u32, u32, f64)> {
        r.history.iter().filter(|i| i.iteration < at).map(|i| (i.iteration, i.nodes, i.cost)).collect()
    };
    assert_eq!(before(&late), before(&uniform));
    assert_ne!(late.path, uniform.path, "the region changes the run after it arrives");
    // Arriving at the first iteration is the region from the start.
    let from_start = run(Sampler::Region { region: &region, mu: 0.1 });
    let at_first = run(Sampler::Late { arrival: Arrival::AtIteration(1, &region), mu: 0.1 });
    let timeless =
        |r: &PlanResult| -> Vec<(u32, u32, f64)> { r.history.iter().map(|i| (i.iteration, i.nodes, i.cost)).collect() };
    assert_eq!((&at_first.path, timeless(&at_first)), (&from_start.path, timeless(&from_start)));
}

/// A wall with a gap on the straight line and another near the map's edge; the region covers
/// only the detour through the far gap, and no sample is uniform (μ = 0, no goal bias).
#[test]
fn a_region_around_the_wrong_corridor_cannot_trap_a_widening_run() {
    let mut grid = Grid::new(200, 100);
    grid.fill_rect(100, 0, 102, 45, true);
    grid.fill_rect(100, 55, 102, 90, true);
    let c = CollisionChecker::new(&grid);
    let (s, g) = (Point::new(20.5, 50.5), Point::new(180.5, 50.5));
    let band = lodestar_world::RegionMask::from_polylines(&[vec![s, Point::new(101.0, 95.0), g]], 200, 100, 200, 8);
    let region = RegionCells::new(band.free_cells(&grid), grid.width(), s, g);
    let opts = RrtOptions { goal_bias: 0.0, ..planning(&c, 20_000) };
    let run = |widen: bool| {
        let star = RrtStarOptions { informed: true, widen_on_stall: widen, ..RrtStarOptions::default() };
        let r = rrt_star(
            &c,
            &RrtStarRun {
                start: s,
                goal: g,
                opts,
                star,
                sampler: Sampler::Region { region: &region, mu: 0.0 },
                keep_tree: false,
            },
            &mut stream(4, &[]),
        );
        r.cost.expect("the detour has a path")
    };
    let optimum = optimal_path(&c, s, g).unwrap().unwrap().cost;
    let (fixed, widening) = (run(false), run(true));
    assert!(fixed > 1.1 * optimum, "the fixed region stays in its corridor: {fixed} vs c* {optimum}");
    assert!(widening < 1.05 * optimum, "widening finds the short gap: {widening} vs c* {optimum}");
}

#[test]
fn the_uniform_share_widens_by_halves_while_the_cost_stalls() {
    assert_eq!(stalled_uniform_share(0.1, 0, 0), 0.1);
    assert_eq!(stalled_uniform_share(0.1, 0, STALL_MIN_ITERATIONS - 1), 0.1);
    assert!((stalled_uniform_share(0.1, 0, STALL_MIN_ITERATIONS) - 0.55).abs() < 1e-12);
    // The stretch is as long as the run before its last progress.
    assert!((stalled_uniform_share(0.1, 5000, 5000) - 0.55).abs() < 1e-12);
    assert!((stalled_uniform_share(0.1, 5000, 10_000) - 0.775).abs() < 1e-12);
    assert_eq!(stalled_uniform_share(0.1, 5000, 4999), 0.1);
    assert!(stalled_uniform_share(0.0, 1, u32::MAX) <= 1.0);
}

#[test]
fn the_exact_query_falls_back_to_informed_rrt_star_beyond_its_budget() {
    let (grid, tasks) = tasks_of(MapFamily::Clutter, 6);
    let c = CollisionChecker::new(&grid);
    let (s, g) = tasks[0];
    let optimum = optimal_path(&c, s, g).unwrap().unwrap().cost;
    let query = |work| PointQuery {
        start: s,
        goal: g,
        planner: PointPlanner::Exact,
        opts: planning(&c, 3000),
        star: RrtStarOptions::default(),
        sampler: Sampler::Uniform,
        exact_work: work,
        keep_tree: false,
    };
    let exact = plan_point(&c, &query(QUERY_WORK), &mut stream(1, &[]));
    assert_eq!((exact.used, exact.fell_back.as_deref()), (PointPlanner::Exact, None));
    assert!((exact.result.cost.unwrap() - optimum).abs() < 1e-9);
    let fallback = plan_point(&c, &query(10), &mut stream(1, &[]));
    assert_eq!(fallback.used, PointPlanner::InformedRrtStar);
    assert!(fallback.fell_back.as_deref().unwrap().contains("visibility tests"), "{:?}", fallback.fell_back);
    let cost = fallback.result.cost.expect("informed RRT* finds a path in 3000 iterations");
    assert!(cost >= optimum - 1e-9);
    // Its times count the exact search before it.
    assert!(fallback.result.seconds >= fallback.exact_seconds.unwrap());
    assert_valid_path(&c, fallback.result.path.as_ref().unwrap(), s, g);
}

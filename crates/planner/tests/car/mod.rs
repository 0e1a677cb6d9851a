//! Car planning: steering against OMPL, footprint checking against a dense oracle, the SE(2)
//! planners' paths, determinism and bad robot parameters.

use lodestar_planner::car::*;
use lodestar_world::rng::stream;
use lodestar_world::{Grid, MapFamily, Point, Pose};

/// OMPL 1.5's lengths (benches/ompl/steering.sh) against lodestar's, relative error ≤ 1e-6.
#[test]
fn steering_lengths_match_ompl() {
    let text = include_str!("../data/ompl_steering.csv");
    let mut rows = 0;
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|t| t.parse().unwrap()).collect();
        let (a, b, r) = (Pose::new(v[0], v[1], v[2]), Pose::new(v[3], v[4], v[5]), v[6]);
        for (motion, ompl) in [(Motion::Dubins, v[7]), (Motion::ReedsShepp, v[8])] {
            let ours = motion.distance(a, b, r);
            let err = (ours - ompl).abs() / ompl.max(1e-9);
            assert!(err <= 1e-6 || (ours - ompl).abs() < 1e-9, "{motion:?} {a} → {b} r {r}: {ours} vs OMPL {ompl}");
        }
        rows += 1;
    }
    assert_eq!(rows, 2000);
}

/// Independent oracle: does the rectangle at `pose` overlap the open interior of an obstacle
/// cell or leave the map? Points on a dense lattice of the rectangle, strictly inside it.
fn overlaps_densely(grid: &Grid, car: &Car, pose: Pose) -> bool {
    let (back, front, half) = car.extents();
    let (s, c) = pose.theta.sin_cos();
    let n = 12;
    for i in 1..n {
        for j in 1..n {
            let u = -back + (back + front) * i as f64 / n as f64;
            let v = -half + 2.0 * half * j as f64 / n as f64;
            let p = Point::new(pose.x + c * u - s * v, pose.y + s * u + c * v);
            if !grid.is_free_point(p) {
                return true;
            }
        }
    }
    false
}

fn maps() -> Vec<(MapFamily, Grid)> {
    MapFamily::ALL.into_iter().map(|f| (f, f.generate(201, 201, &mut stream(29, &[f as u64])))).collect()
}

/// Every pose of an accepted path, sampled 5 times denser than the checker, is clear.
fn assert_path_clear(grid: &Grid, car: &Car, path: &CarPath, start: Pose, goal: Pose) {
    let poses = path.poses(MOTION_RESOLUTION / 5.0);
    let (first, last) = (poses[0], *poses.last().unwrap());
    assert!(first.point().distance(start.point()) < 1e-9, "starts at {first}, not {start}");
    assert!(last.point().distance(goal.point()) < 1e-6, "ends at {last}, not {goal}");
    assert!(lodestar_world::normalize_angle(last.theta - goal.theta).abs() < 1e-6);
    for p in poses {
        assert!(!overlaps_densely(grid, car, p), "the footprint at {p} overlaps an obstacle");
    }
}

#[test]
fn accepted_poses_and_motions_never_overlap_an_obstacle() {
    use rand::Rng;
    for (family, grid) in maps() {
        let car = Car::default();
        let checker = FootprintChecker::new(&grid, car, MOTION_RESOLUTION).unwrap();
        let mut rng = stream(1, &[family as u64]);
        let (mut accepted, mut motions) = (0, 0);
        for _ in 0..1500 {
            let a = Pose::new(rng.random::<f64>() * 201.0, rng.random::<f64>() * 201.0, rng.random::<f64>() * 7.0);
            if checker.pose_free(a) {
                accepted += 1;
                assert!(!overlaps_densely(&grid, &car, a), "{family:?}: {a} accepted");
            }
            if !checker.pose_free_grown(a) {
                continue;
            }
            let b = Pose::new(
                a.x + rng.random_range(-12.0..12.0),
                a.y + rng.random_range(-12.0..12.0),
                rng.random::<f64>() * 7.0,
            );
            for motion in [Motion::Dubins, Motion::ReedsShepp] {
                let path = motion.path(a, b, car.turning_radius);
                if checker.path_free(&path) {
                    motions += 1;
                    for p in path.poses(MOTION_RESOLUTION / 5.0) {
                        assert!(!overlaps_densely(&grid, &car, p), "{family:?}: motion {a} → {b} passes {p}");
                    }
                }
            }
        }
        assert!(accepted > 150 && motions > 30, "{family:?}: {accepted} poses, {motions} motions accepted");
    }
}

#[test]
fn car_planners_find_valid_paths_on_every_family() {
    for motion in [Motion::ReedsShepp, Motion::Dubins] {
        let car = Car { motion, ..Car::default() };
        let (mut tasks_seen, mut solved) = (0, 0);
        for (family, grid) in maps() {
            let checker = FootprintChecker::new(&grid, car, MOTION_RESOLUTION).unwrap();
            let tasks = sample_car_tasks(&grid, &checker, 2, 30.0, &mut stream(2, &[family as u64]));
            assert_eq!(tasks.len(), 2, "{family:?}");
            for (start, goal) in tasks {
                let hybrid = hybrid_a_star(&grid, &checker, start, goal, &HybridAStarOptions::default());
                let opts = CarRrtOptions { time_limit: None, max_iterations: 3000, ..CarRrtOptions::default() };
                let rrt = car_rrt_star(&checker, &CarRrtRun::new(start, goal, opts), &mut stream(3, &[]));
                let seeded = car_rrt_star(
                    &checker,
                    &CarRrtRun::new(start, goal, CarRrtOptions { max_iterations: 500, ..opts })
                        .seed(hybrid.path.as_ref()),
                    &mut stream(3, &[]),
                );
                for (name, result) in [("hybrid A*", &hybrid), ("RRT*", &rrt), ("seeded RRT*", &seeded)] {
                    if name == "hybrid A*" {
                        tasks_seen += 1;
                        solved += usize::from(result.solved());
                    }
                    let Some(path) = &result.path else { continue };
                    assert!((path.length() - result.cost.unwrap()).abs() < 1e-6, "{name}: cost is the path's length");
                    assert!(path.length() >= start.point().distance(goal.point()) - 1e-9);
                    if motion == Motion::Dubins {
                        assert!(!path.reverses(), "{name}: a Dubins car never reverses");
                    }
                    assert_path_clear(&grid, &car, path, start, goal);
                }
                if let (Some(h), Some(s)) = (hybrid.cost, seeded.cost) {
                    assert!(s <= h + 1e-6, "a seeded RRT* never ends worse than its seed: {s} vs {h}");
                }
            }
        }
        // A forward-only car cannot turn round in a dead end, so Dubins tasks may have no path;
        // Reeds–Shepp ones on these maps all do.
        let needed = if motion == Motion::ReedsShepp { tasks_seen } else { tasks_seen / 2 };
        assert!(solved >= needed, "{motion:?}: Hybrid A* solved {solved} of {tasks_seen} tasks");
    }
}

#[test]
fn car_runs_are_reproducible() {
    let grid = MapFamily::Rectangles.generate(201, 201, &mut stream(4, &[]));
    let checker = FootprintChecker::new(&grid, Car::default(), MOTION_RESOLUTION).unwrap();
    let (start, goal) = sample_car_tasks(&grid, &checker, 1, 40.0, &mut stream(5, &[]))[0];
    let opts = CarRrtOptions { time_limit: None, max_iterations: 2000, ..CarRrtOptions::default() };
    let run = || car_rrt_star(&checker, &CarRrtRun::new(start, goal, opts), &mut stream(6, &[]));
    let (a, b) = (run(), run());
    assert_eq!(a.cost, b.cost);
    assert_eq!(a.nodes, b.nodes);
    assert_eq!(a.path, b.path);
    let h = || hybrid_a_star(&grid, &checker, start, goal, &HybridAStarOptions::default());
    assert_eq!(h().path, h().path);
}

#[test]
fn bad_robot_parameters_are_refused_by_name() {
    let grid = Grid::new(50, 50);
    let err = FootprintChecker::new(&grid, Car { length: 60.0, ..Car::default() }, 0.5).unwrap_err();
    assert!(matches!(err, RobotError::LargerThanMap { map_width: 50, .. }), "{err}");
    let err = FootprintChecker::new(&grid, Car { turning_radius: -1.0, ..Car::default() }, 0.5).unwrap_err();
    assert_eq!(err.to_string(), "`turning_radius` must be a positive number of cells, got -1");
}

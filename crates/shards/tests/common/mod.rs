//! Real samples for shard tests: generated maps, sampled tasks, RRT ground truth.

use lodestar_planner::{CollisionChecker, GroundTruthOptions, ground_truth};
use lodestar_shards::{GenerationParams, Sample, ShardInfo};
use lodestar_world::rng::stream;
use lodestar_world::{MapFamily, TaskOptions, sample_tasks};

pub fn info(shard_index: u32, num_shards: u32, config_hash: &str) -> ShardInfo {
    ShardInfo {
        dataset_id: "test-dataset".into(),
        dataset_seed: 9,
        shard_index,
        num_shards,
        config_json: r#"{"maps_per_shard":2}"#.into(),
        config_hash: config_hash.into(),
        code_version: "test".into(),
    }
}

/// `maps` maps (cycling through the families) with `tasks` tasks each, 10 RRT runs per task.
#[allow(dead_code)]
pub fn samples(shard_index: u32, maps: u32, tasks: u32) -> Vec<Sample> {
    samples_with_runs(shard_index, maps, tasks, 10)
}

/// Like [`samples`] with `runs` RRT runs per task.
pub fn samples_with_runs(shard_index: u32, maps: u32, tasks: u32, runs: u32) -> Vec<Sample> {
    let opts = GroundTruthOptions { runs, ..Default::default() };
    let mut out = Vec::new();
    for m in 0..maps {
        let family = MapFamily::ALL[(m + shard_index) as usize % 5];
        let grid = family.generate(201, 201, &mut stream(9, &[shard_index as u64, m as u64]));
        let topts = TaskOptions { min_tasks: tasks, max_tasks: tasks, ..Default::default() };
        let checker = CollisionChecker::new(&grid);
        for (t, task) in sample_tasks(&grid, &topts, &mut stream(9, &[shard_index as u64, m as u64, 1]))
            .unwrap()
            .into_iter()
            .enumerate()
        {
            let gt = ground_truth(&checker, task.start, task.goal, &opts, 9, &[shard_index as u64, m as u64, t as u64]);
            out.push(Sample {
                dataset_id: "test-dataset".into(),
                shard_index,
                map_index: m,
                task_index: t as u32,
                ordinal: out.len() as u64,
                map_family: family.name().into(),
                region: gt.region(201, 201, 64, 1),
                grid: grid.clone(),
                start: task.start,
                goal: task.goal,
                runs_attempted: gt.runs,
                runs_failed: gt.failures,
                paths: gt.polylines,
                params: GenerationParams {
                    step: 5.0,
                    goal_bias: 0.05,
                    goal_radius: 5.0,
                    runs,
                    max_iterations: 20_000,
                    line_width: 1,
                },
                // Every other map carries the near-optimal band too, so both forms round-trip.
                near_optimal: (m % 2 == 1).then(|| {
                    let band = lodestar_planner::near_optimal_band(&grid, task.start, task.goal, 0.05);
                    lodestar_shards::NearOptimalRegion { region: band.region(&grid, 64), delta: 0.05, cost: band.cost }
                }),
                car: None,
            });
        }
    }
    out
}

//! One worker, one shard: a pure function of (spec, shard index) that commits atomically.

use crate::config::{GenerationSpec, Robot};
use crate::crops::{CropError, CropSources};
use lodestar_planner::car::{
    CarBandOptions, CarGroundTruthOptions, FootprintChecker, MOTION_RESOLUTION, car_ground_truth_tasks,
    car_near_optimal_bands, car_upper_bound, sample_car_tasks,
};
use lodestar_planner::{CollisionChecker, GroundTruthOptions, RrtOptions, ground_truth_tasks, near_optimal_bands};
use lodestar_shards::{CarRecord, CarTask, Created, DatasetStore};
use lodestar_shards::{
    GenerationParams, NearOptimalRegion, Sample, ShardError, ShardInfo, ShardOptions, ShardReader, ShardWriter,
    shard_file_name,
};
use lodestar_store::Dest;
use lodestar_world::rng::{StreamRng, stream};
use lodestar_world::{FamilyMix, Grid, Pose, Task, TaskOptions, sample_tasks};
use rand::Rng;
use rayon::prelude::*;
use std::path::Path;

/// Fresh maps drawn for one map slot before giving up: a map whose free space cannot hold its
/// tasks is replaced, not retried forever.
pub const MAP_ATTEMPTS: u64 = 16;

// Stream path tags: one independent random stream per purpose.
const FAMILY: u64 = 0;
const MAP: u64 = 1;
const TASKS: u64 = 2;
const RUNS: u64 = 3;
const SHORTCUT: u64 = 4;
const CROP: u64 = 5;

#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    #[error("shard index {index} is outside 0..{num_shards}")]
    BadIndex { index: u32, num_shards: u32 },
    #[error("shard {index}, map {map}: no {family} map held its tasks in {MAP_ATTEMPTS} draws: {reason}")]
    Tasks { index: u32, map: u32, family: String, reason: String },
    #[error(transparent)]
    Crops(#[from] CropError),
    #[error(
        "{location} is already committed by another config (its hash {found}, this config's {expected}); \
         remove it or write to another folder"
    )]
    OtherConfig { location: String, found: String, expected: String },
    #[error("{location}: another attempt committed different bytes; the dataset is not deterministic")]
    OtherBytes { location: String },
    #[error("{location}: {source}")]
    Io { location: String, source: std::io::Error },
    #[error(transparent)]
    Shard(#[from] ShardError),
}

impl lodestar_world::Classify for GenerateError {
    /// Errors that no retry can fix are bad input (the engines are told not to retry them).
    fn kind(&self) -> lodestar_world::ErrorKind {
        match self {
            Self::BadIndex { .. }
            | Self::Tasks { .. }
            | Self::Crops(_)
            | Self::OtherConfig { .. }
            | Self::OtherBytes { .. } => lodestar_world::ErrorKind::BadInput,
            Self::Io { .. } | Self::Shard(_) => lodestar_world::ErrorKind::Failed,
        }
    }
}

/// What the worker did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Written {
        location: String,
        samples: u64,
        bytes: u64,
    },
    /// The shard was already committed by this config and verified; nothing was done.
    AlreadyCommitted {
        location: String,
        samples: u64,
    },
    /// Another attempt at the same shard committed first (with the same bytes); this one
    /// uploaded nothing.
    LostRace {
        location: String,
        samples: u64,
    },
}

/// One map of a shard with its tasks.
#[derive(Debug, Clone)]
pub struct ShardMap {
    /// A family's name, or `crop:` and the source map's name.
    pub family: String,
    pub grid: Grid,
    pub tasks: Vec<Task>,
}

/// Draws map `m` of shard `shard` and its tasks (deterministic in the config).
pub fn shard_map(
    spec: &GenerationSpec,
    crops: Option<&CropSources>,
    shard: u32,
    m: u32,
) -> Result<ShardMap, GenerateError> {
    let g = &spec.generation;
    let topts = TaskOptions {
        min_tasks: g.min_tasks,
        max_tasks: g.max_tasks,
        min_distance: g.min_distance,
        max_attempts_per_task: g.max_attempts_per_task,
    };
    let (family, grid, tasks) =
        draw_map(spec, crops, shard, m, |grid, rng| sample_tasks(grid, &topts, rng).map_err(|e| e.to_string()))?;
    Ok(ShardMap { family, grid, tasks })
}

/// One map of a car dataset with its checker and its start and goal poses.
#[derive(Debug, Clone)]
pub struct CarShardMap {
    /// As [`ShardMap::family`].
    pub family: String,
    pub grid: Grid,
    pub checker: FootprintChecker,
    pub tasks: Vec<(Pose, Pose)>,
}

/// Draws map `m` of shard `shard` of a car dataset and its tasks: the same maps as a point
/// dataset of the seed, with poses where the car's grown footprint is free.
pub fn car_shard_map(
    spec: &GenerationSpec,
    crops: Option<&CropSources>,
    shard: u32,
    m: u32,
) -> Result<CarShardMap, GenerateError> {
    let g = &spec.generation;
    let (family, grid, (checker, tasks)) = draw_map(spec, crops, shard, m, |grid, rng| {
        // The config check made sure the car fits the map.
        let checker = FootprintChecker::new(grid, g.car, MOTION_RESOLUTION).map_err(|e| e.to_string())?;
        let wanted = rng.random_range(g.min_tasks..=g.max_tasks);
        let tasks = sample_car_tasks(grid, &checker, wanted as usize, g.min_distance, rng);
        if tasks.len() == wanted as usize {
            Ok((checker, tasks))
        } else {
            Err(format!(
                "{} of {wanted} car tasks at least {} cells apart, with the grown footprint free at both ends",
                tasks.len(),
                g.min_distance
            ))
        }
    })?;
    Ok(CarShardMap { family, grid, checker, tasks })
}

/// The kind of map `m` of shard `shard` (a crop for `dataset.crops.share` of the slots, else a
/// family), then up to [`MAP_ATTEMPTS`] maps of it until `tasks` (given the map and the
/// attempt's task stream) accepts one; its last refusal names the failure.
fn draw_map<T>(
    spec: &GenerationSpec,
    crops: Option<&CropSources>,
    shard: u32,
    m: u32,
    mut tasks: impl FnMut(&Grid, &mut StreamRng) -> Result<T, String>,
) -> Result<(String, Grid, T), GenerateError> {
    let d = &spec.dataset;
    let slot = [shard as u64, m as u64];
    // A stream of its own decides crop or family, so datasets without crops keep their bytes.
    let source = crops.filter(|c| !c.is_empty()).and_then(|c| {
        let mut rng = stream(d.seed, &[slot[0], slot[1], CROP]);
        rng.random_bool(d.crops.share).then(|| (c, rng.random_range(0..c.len())))
    });
    let family = FamilyMix(d.families.clone()).pick(&mut stream(d.seed, &[slot[0], slot[1], FAMILY]));
    let name = match source {
        Some((c, i)) => c.family(i),
        None => family.name().to_owned(),
    };
    let mut reason = String::new();
    for attempt in 0..MAP_ATTEMPTS {
        let mut rng = stream(d.seed, &[slot[0], slot[1], MAP, attempt]);
        let grid = match source {
            Some((c, i)) => c.window(i, &mut rng),
            None => family.generate(d.map_size, d.map_size, &mut rng),
        };
        match tasks(&grid, &mut stream(d.seed, &[slot[0], slot[1], TASKS, attempt])) {
            Ok(t) => return Ok((name, grid, t)),
            Err(e) => reason = e,
        }
    }
    Err(GenerateError::Tasks { index: shard, map: m, family: name, reason })
}

/// Whether the store holds a committed shard of this config that verifies.
fn committed(dest: &Dest, name: &str, config_hash: &str) -> Result<Option<u64>, GenerateError> {
    let location = dest.store().locate(name);
    let Some(bytes) =
        dest.store().read(name).map_err(|source| GenerateError::Io { location: location.clone(), source })?
    else {
        return Ok(None);
    };
    let reader = match ShardReader::from_bytes(location.clone(), bytes) {
        Ok(r) => r,
        // A damaged file under the final name (a bad disk, a copy gone wrong) is rewritten.
        Err(e) => {
            tracing::warn!(shard = %location, error = %e, "committed shard does not open; regenerating it");
            return Ok(None);
        }
    };
    if reader.meta().config_hash != config_hash {
        return Err(GenerateError::OtherConfig {
            location,
            found: reader.meta().config_hash.clone(),
            expected: config_hash.to_owned(),
        });
    }
    match reader.verify() {
        Ok(stats) => Ok(Some(stats.samples)),
        Err(e) => {
            tracing::warn!(shard = %location, error = %e, "committed shard fails verification; regenerating it");
            Ok(None)
        }
    }
}

/// Generates shard `index` into `dest`, calling `progress(samples_done)` as it goes. A shard
/// already committed by the same config (and verifying) is skipped, so reruns are no-ops. Into a
/// local folder the shard is renamed into place; into an object store it is staged locally and
/// uploaded create-only, so of two attempts exactly one commits and the other exits cleanly.
pub fn generate_shard(
    spec: &GenerationSpec,
    index: u32,
    dest: &Dest,
    progress: impl FnMut(u64),
) -> Result<Outcome, GenerateError> {
    let d = &spec.dataset;
    if index >= d.num_shards {
        return Err(GenerateError::BadIndex { index, num_shards: d.num_shards });
    }
    let name = shard_file_name(index);
    let location = dest.store().locate(&name);
    let hash = spec.generation_hash();
    if let Some(samples) = committed(dest, &name, &hash)? {
        return Ok(Outcome::AlreadyCommitted { location, samples });
    }
    let io = |location: &str| {
        let location = location.to_owned();
        move |source| GenerateError::Io { location, source }
    };
    match dest {
        Dest::Local(dir) => {
            std::fs::create_dir_all(&dir.0).map_err(io(&location))?;
            // A killed attempt at this shard (a Slurm or Kubernetes worker) left its temporary
            // file; a concurrent live attempt keeps its own (it holds the file's lock).
            lodestar_shards::remove_stale_temps(&dir.0, Some(index)).map_err(io(&location))?;
            let (samples, bytes) = write_shard(spec, index, &dir.0, &hash, progress)?;
            Ok(Outcome::Written { location, samples, bytes })
        }
        Dest::Object(store) => {
            let staging = tempfile::tempdir().map_err(io(&location))?;
            let (samples, bytes) = write_shard(spec, index, staging.path(), &hash, progress)?;
            let data = std::fs::read(staging.path().join(&name)).map_err(io(&location))?;
            match store.put_create(&name, &data).map_err(io(&location))? {
                Created::Created => Ok(Outcome::Written { location, samples, bytes }),
                Created::AlreadyExists => {
                    let theirs = dest.store().read(&name).map_err(io(&location))?;
                    if theirs.as_deref() == Some(&data[..]) {
                        Ok(Outcome::LostRace { location, samples })
                    } else {
                        Err(GenerateError::OtherBytes { location })
                    }
                }
            }
        }
    }
}

/// Writes shard `index` into the local folder `dir`; returns (samples, bytes).
fn write_shard(
    spec: &GenerationSpec,
    index: u32,
    dir: &Path,
    hash: &str,
    mut progress: impl FnMut(u64),
) -> Result<(u64, u64), GenerateError> {
    let (d, g) = (&spec.dataset, &spec.generation);
    let crops = if d.crops.is_used() { Some(CropSources::load_sealed(d)?) } else { None };
    let info = ShardInfo {
        dataset_id: d.name.clone(),
        dataset_seed: d.seed,
        shard_index: index,
        num_shards: d.num_shards,
        config_json: spec.generation_json(),
        config_hash: hash.to_owned(),
        code_version: env!("CARGO_PKG_VERSION").to_owned(),
    };
    let opts = ShardOptions::default().chunk_size(g.chunk_size).preview(g.preview);
    let mut writer = ShardWriter::create(dir, info, opts)?;
    let gt = GroundTruthOptions {
        runs: g.runs,
        rrt: RrtOptions {
            step: g.step,
            goal_bias: g.goal_bias,
            goal_radius: g.goal_radius,
            max_iterations: g.max_iterations,
        },
    };
    let params = GenerationParams {
        step: g.step,
        goal_bias: g.goal_bias,
        goal_radius: g.goal_radius,
        runs: g.runs,
        max_iterations: g.max_iterations,
        line_width: g.line_width,
    };
    let mut ordinal = 0u64;
    if g.robot == Robot::Car {
        write_car_maps(spec, crops.as_ref(), index, &params, &mut writer, &mut progress)?;
        let done = writer.finish()?;
        return Ok((done.samples, done.bytes));
    }
    for m in 0..d.maps_per_shard {
        let map = shard_map(spec, crops.as_ref(), index, m)?;
        let checker = CollisionChecker::new(&map.grid);
        let pairs: Vec<_> = map.tasks.iter().map(|t| (t.start, t.goal)).collect();
        let truths = ground_truth_tasks(&checker, &pairs, &gt, d.seed, &[index as u64, m as u64, RUNS]);
        let mut bands = if g.near_optimal {
            // The shortcut RRT paths bound c*, so the band's fronts prune from their first step.
            let upper: Vec<Option<f64>> = truths.iter().map(|t| t.upper_bound(&checker)).collect();
            near_optimal_bands(&map.grid, &pairs, &upper, g.near_optimal_delta)
        } else {
            Vec::new()
        }
        .into_iter();
        for (t, (task, truth)) in map.tasks.iter().zip(truths).enumerate() {
            let sample = Sample {
                dataset_id: d.name.clone(),
                shard_index: index,
                map_index: m,
                task_index: t as u32,
                ordinal,
                map_family: map.family.clone(),
                region: truth.region(d.map_size, d.map_size, g.region_size, g.line_width),
                grid: map.grid.clone(),
                start: task.start,
                goal: task.goal,
                runs_attempted: truth.runs,
                runs_failed: truth.failures,
                paths: truth.polylines,
                params,
                near_optimal: bands.next().map(|band| NearOptimalRegion {
                    region: band.region(&map.grid, g.region_size),
                    delta: g.near_optimal_delta,
                    cost: band.cost,
                }),
                car: None,
            };
            writer.write(&sample)?;
            ordinal += 1;
        }
        progress(ordinal);
    }
    let done = writer.finish()?;
    Ok((done.samples, done.bytes))
}

/// The car branch of [`write_shard`]: every map's tasks with the swept RRT union and, with
/// `generation.near_optimal`, the band over (x, y, θ).
fn write_car_maps(
    spec: &GenerationSpec,
    crops: Option<&CropSources>,
    index: u32,
    params: &GenerationParams,
    writer: &mut ShardWriter,
    progress: &mut impl FnMut(u64),
) -> Result<(), GenerateError> {
    let (d, g) = (&spec.dataset, &spec.generation);
    let gt =
        CarGroundTruthOptions { runs: g.runs, range: g.step, goal_bias: g.goal_bias, max_iterations: g.max_iterations };
    let robot = CarRecord {
        length: g.car.length,
        width: g.car.width,
        reference: g.car.reference.name().to_owned(),
        turning_radius: g.car.turning_radius,
        motion: g.car.motion.name().to_owned(),
    };
    let mut ordinal = 0u64;
    for m in 0..d.maps_per_shard {
        let map = car_shard_map(spec, crops, index, m)?;
        let truths = car_ground_truth_tasks(&map.checker, &map.tasks, &gt, d.seed, &[index as u64, m as u64, RUNS]);
        let mut bands = if g.near_optimal {
            let upper: Vec<Option<f64>> = map
                .tasks
                .par_iter()
                .zip(&truths)
                .enumerate()
                .map(|(t, (&(s, goal), truth))| {
                    let stream_path = [index as u64, m as u64, SHORTCUT, t as u64];
                    car_upper_bound(&map.grid, &map.checker, s, goal, truth, d.seed, &stream_path)
                })
                .collect();
            let band = CarBandOptions::default();
            car_near_optimal_bands(&map.grid, &map.checker, &map.tasks, &upper, g.near_optimal_delta, &band)
        } else {
            Vec::new()
        }
        .into_iter();
        for (t, (&(start, goal), truth)) in map.tasks.iter().zip(truths).enumerate() {
            let band = bands.next();
            if band.as_ref().is_some_and(|b| !b.cost.is_finite()) {
                // Start and goal are joined for a point but no drivable path is known: the task
                // has no band to learn, so it is left out (its index is not reused).
                tracing::debug!(shard = index, map = m, task = t, "no drivable path known; task left out");
                continue;
            }
            let sample = Sample {
                dataset_id: d.name.clone(),
                shard_index: index,
                map_index: m,
                task_index: t as u32,
                ordinal,
                map_family: map.family.clone(),
                region: truth.region(&map.checker, g.region_size),
                grid: map.grid.clone(),
                start: start.point(),
                goal: goal.point(),
                runs_attempted: truth.runs,
                runs_failed: truth.failures,
                paths: truth.polylines(),
                params: *params,
                near_optimal: band.map(|band| NearOptimalRegion {
                    region: band.region(&map.checker, g.region_size),
                    delta: g.near_optimal_delta,
                    cost: band.cost,
                }),
                car: Some(CarTask { robot: robot.clone(), start_heading: start.theta, goal_heading: goal.theta }),
            };
            writer.write(&sample)?;
            ordinal += 1;
        }
        progress(ordinal);
    }
    Ok(())
}

//! The evaluator in SE(2): a checkpoint's regions steering the car planners, scored against the
//! classical car planners on the same tasks in the same run, with the prediction counted.
//!
//! Per task: the prediction (batch 1, one thread, the model loaded, the post-processing
//! included) is timed, and the guided runs start their clock that long before they plan, so
//! their times and their budget include it. Every figure counts failures: a run that missed a
//! target is slower than every run that reached it. The best-known cost of a task is the best
//! any run here found (and the ground truth's bound, where the set has one).

use crate::EvalError;
use crate::config::EvaluationConfig;
use crate::evaluate::{Overlap, PredictionLatency};
use crate::score::{Censored, censored, connectivity};
use crate::tasks::EvalTask;
use lodestar_gan::RegionPredictor;
use lodestar_planner::RegionCells;
use lodestar_planner::car::{
    Car, CarBandOptions, CarGroundTruthOptions, CarPlanResult, CarPlanner, CarQuery, CarRrtOptions, CarSampler,
    FootprintChecker, GoalDistance, HybridAStarOptions, MOTION_RESOLUTION, REGION_GROW, SearchArea, car_ground_truth,
    car_near_optimal_band, car_upper_bound, hybrid_a_star_within, plan_car, sample_car_tasks,
};
use lodestar_shards::{CarRecord, Dataset, DatasetStore};
use lodestar_world::raster::MODEL_SIZE;
use lodestar_world::rng::stream;
use lodestar_world::{Grid, PngImport, Pose, RegionMask, load_map};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// One car task to score.
#[derive(Debug, Clone)]
pub struct CarEvalTask {
    /// `shard-00003.mcap#12` or `arena.map#0`.
    pub name: String,
    pub family: String,
    pub grid: Arc<Grid>,
    pub checker: Arc<FootprintChecker>,
    pub start: Pose,
    pub goal: Pose,
    /// The footprint swept along the ground truth's RRT runs (64×64), when the set has it.
    pub swept: Option<RegionMask>,
    /// The near-optimal band over (x, y, θ) (64×64), when the set has it.
    pub band: Option<RegionMask>,
    /// A cost some path reaches (the ground truth's shortcut best), when known.
    pub upper: Option<f64>,
}

/// A named set of car tasks, all for one robot.
#[derive(Debug, Clone)]
pub struct CarEvalSet {
    pub name: String,
    pub location: String,
    pub digest: String,
    pub car: Car,
    pub tasks: Vec<CarEvalTask>,
}

/// The planner's robot of a sample's record.
pub fn car_of(record: &CarRecord) -> Result<Car, String> {
    let value = serde_json::json!({
        "length": record.length,
        "width": record.width,
        "reference": record.reference,
        "turning_radius": record.turning_radius,
        "motion": record.motion,
    });
    serde_json::from_value(value).map_err(|e| e.to_string())
}

/// Up to `max` car tasks of a dataset made with `generation.robot = "car"` (a seeded subset when
/// it holds more), verified as read.
pub fn car_set_from_dataset(
    name: &str,
    store: Arc<dyn DatasetStore + Send + Sync>,
    max: usize,
    seed: u64,
) -> Result<CarEvalSet, EvalError> {
    let location = store.locate("");
    let dataset = Dataset::open(store)?;
    let ids = crate::tasks::choose_samples(&dataset, max, seed);
    let mut tasks = Vec::with_capacity(ids.len());
    let mut current: Option<(usize, Vec<lodestar_shards::Sample>)> = None;
    let mut maps: BTreeMap<(u32, u32), (Arc<Grid>, Arc<FootprintChecker>)> = BTreeMap::new();
    let mut robot: Option<Car> = None;
    for (shard, ordinal) in ids {
        if current.as_ref().map(|c| c.0) != Some(shard) {
            current = Some((shard, dataset.read_samples(shard)?));
        }
        let s = &current.as_ref().expect("loaded").1[ordinal as usize];
        let file = &dataset.shards()[shard].entry.file;
        let bad = |message: String| EvalError::Input { path: PathBuf::from(dataset.shard_location(shard)), message };
        let car_task = s.car.as_ref().ok_or_else(|| {
            bad(format!(
                "sample {ordinal}: `car`: a point robot's task; a car evaluation needs a car dataset \
                 (generation.robot = \"car\")"
            ))
        })?;
        let car = car_of(&car_task.robot).map_err(|e| bad(format!("sample {ordinal}: `car.robot`: {e}")))?;
        match robot {
            Some(r) if r != car => {
                return Err(bad(format!("sample {ordinal}: `car.robot` is {car:?}, other samples' is {r:?}")));
            }
            _ => robot = Some(car),
        }
        let (grid, checker) = match maps.get(&(s.shard_index, s.map_index)) {
            Some(m) => m.clone(),
            None => {
                let checker = FootprintChecker::new(&s.grid, car, MOTION_RESOLUTION)
                    .map_err(|e| bad(format!("sample {ordinal}: `car.robot`: {e}")))?;
                let entry = (Arc::new(s.grid.clone()), Arc::new(checker));
                maps.insert((s.shard_index, s.map_index), entry.clone());
                entry
            }
        };
        tasks.push(CarEvalTask {
            name: format!("{file}#{ordinal}"),
            family: s.map_family.clone(),
            grid,
            checker,
            start: Pose::new(s.start.x, s.start.y, car_task.start_heading),
            goal: Pose::new(s.goal.x, s.goal.y, car_task.goal_heading),
            swept: Some(s.region.clone()),
            band: s.near_optimal.as_ref().map(|n| n.region.clone()),
            upper: None,
        });
    }
    let digest = lodestar_shards::sha256_hex(format!("car:{}:{}:{max}", dataset.digest(), seed).as_bytes());
    Ok(CarEvalSet { name: name.into(), location, digest, car: robot.unwrap_or_default(), tasks })
}

/// Car tasks drawn with a fixed seed on a folder of imported maps (at full size), `per_map` a
/// map at least half its shorter side apart, each with its ground truth as `pipeline/car.toml`
/// makes it (10 RRT runs; the band at δ = `delta`), so the oracles have a region too.
pub fn car_set_from_maps(
    name: &str,
    dir: &Path,
    car: Car,
    per_map: u32,
    delta: f64,
    seed: u64,
) -> Result<CarEvalSet, EvalError> {
    let files = crate::tasks::map_files(dir)?;
    let gt = CarGroundTruthOptions { runs: 10, max_iterations: 5000, ..CarGroundTruthOptions::default() };
    let mut digest_input = format!("car-maps:{car:?}:{per_map}:{delta}:{seed}").into_bytes();
    let mut maps = Vec::new();
    for (m, path) in files.iter().enumerate() {
        let grid = load_map(path, PngImport::default())
            .map_err(|e| EvalError::Input { path: path.clone(), message: e.to_string() })?;
        digest_input.extend(std::fs::read(path).map_err(|e| EvalError::Io { path: path.clone(), source: e })?);
        let checker = FootprintChecker::new(&grid, car, MOTION_RESOLUTION)
            .map_err(|e| EvalError::Input { path: path.clone(), message: e.to_string() })?;
        let apart = grid.width().min(grid.height()) as f64 / 2.0;
        let pairs =
            sample_car_tasks(&grid, &checker, per_map as usize, apart, &mut stream(seed, &[0x4341_5253, m as u64]));
        if pairs.is_empty() {
            return Err(EvalError::Input { path: path.clone(), message: format!("no car task {apart} cells apart") });
        }
        let file = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let family = path.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        maps.push((m as u64, file, family, Arc::new(grid), Arc::new(checker), pairs));
    }
    // Ground truth per task, in parallel: seconds each on large maps.
    let jobs: Vec<(usize, usize)> =
        maps.iter().enumerate().flat_map(|(i, m)| (0..m.5.len()).map(move |t| (i, t))).collect();
    let tasks = jobs
        .par_iter()
        .map(|&(i, t)| {
            let (m, file, family, grid, checker, pairs) = &maps[i];
            let (s, g) = pairs[t];
            let truth = car_ground_truth(checker, s, g, &gt, seed, &[*m, t as u64]);
            let upper = car_upper_bound(grid, checker, s, g, &truth, seed, &[*m, t as u64, 1]);
            let band = car_near_optimal_band(grid, checker, s, g, delta, upper, &CarBandOptions::default());
            CarEvalTask {
                name: format!("{file}#{t}"),
                family: family.clone(),
                grid: grid.clone(),
                checker: checker.clone(),
                start: s,
                goal: g,
                swept: Some(truth.region(checker, MODEL_SIZE)),
                band: Some(band.region(checker, MODEL_SIZE)),
                upper,
            }
        })
        .collect();
    let digest = lodestar_shards::sha256_hex(&digest_input);
    Ok(CarEvalSet { name: name.into(), location: dir.display().to_string(), digest, car, tasks })
}

/// Where a method's (x, y) samples and confined search come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CarRegion {
    /// The checkpoint's post-processed prediction, its latency counted.
    Predicted,
    /// The network's own output (threshold 0, no repair).
    PredictedRaw,
    /// The ground truth's swept footprint union (oracle: computed, its cost left out).
    Swept,
    /// The ground truth's near-optimal band (oracle).
    Band,
}

impl CarRegion {
    pub fn name(self) -> &'static str {
        match self {
            Self::Predicted => "predicted",
            Self::PredictedRaw => "predicted-raw",
            Self::Swept => "oracle swept",
            Self::Band => "oracle band",
        }
    }
}

/// The planners of the SE(2) comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CarMethod {
    HybridAStar,
    /// Anytime Hybrid A* seeding Informed RRT*: the strongest classical car planner here.
    HybridInformed,
    RrtStar,
    InformedRrtStar,
    /// Hybrid A* confined to the predicted region grown by [`REGION_GROW`] first, its RRT* phase drawing
    /// (x, y) from the region; end to end.
    PredictedHybridInformed,
    /// Informed RRT* drawing (x, y) from the predicted region; end to end.
    PredictedInformedRrtStar,
    OracleSweptHybridInformed,
    OracleBandHybridInformed,
    OracleSweptInformedRrtStar,
    OracleBandInformedRrtStar,
}

impl CarMethod {
    pub const ALL: [CarMethod; 10] = [
        Self::HybridAStar,
        Self::HybridInformed,
        Self::RrtStar,
        Self::InformedRrtStar,
        Self::PredictedHybridInformed,
        Self::PredictedInformedRrtStar,
        Self::OracleSweptHybridInformed,
        Self::OracleBandHybridInformed,
        Self::OracleSweptInformedRrtStar,
        Self::OracleBandInformedRrtStar,
    ];

    pub fn planner(self) -> CarPlanner {
        match self {
            Self::HybridAStar => CarPlanner::HybridAStar,
            Self::RrtStar => CarPlanner::RrtStar,
            Self::InformedRrtStar
            | Self::PredictedInformedRrtStar
            | Self::OracleSweptInformedRrtStar
            | Self::OracleBandInformedRrtStar => CarPlanner::InformedRrtStar,
            Self::HybridInformed
            | Self::PredictedHybridInformed
            | Self::OracleSweptHybridInformed
            | Self::OracleBandHybridInformed => CarPlanner::HybridInformed,
        }
    }

    pub fn region(self) -> Option<CarRegion> {
        match self {
            Self::PredictedHybridInformed | Self::PredictedInformedRrtStar => Some(CarRegion::Predicted),
            Self::OracleSweptHybridInformed | Self::OracleSweptInformedRrtStar => Some(CarRegion::Swept),
            Self::OracleBandHybridInformed | Self::OracleBandInformedRrtStar => Some(CarRegion::Band),
            _ => None,
        }
    }

    pub fn name(self) -> String {
        match self.region() {
            None => self.planner().name().to_owned(),
            Some(CarRegion::Predicted) => format!("{} + predicted, end to end", self.planner().name()),
            Some(r) => format!("{} + {}", self.planner().name(), r.name()),
        }
    }
}

/// Connectivity of a region source, as shares of tasks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CarConnectivity {
    /// A point's RRT in the region alone (the paper's definition).
    pub point_paper: f64,
    /// A point's RRT in the region ∩ free space.
    pub point_strict: f64,
    /// Hybrid A* for the car, confined to the region grown by [`REGION_GROW`] cells, finds a path.
    pub car: f64,
}

/// One target cost (1 + ε times the best-known) for one method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CarReach {
    /// Runs that reached it within the budget.
    pub reached_share: f64,
    /// Failure-aware quartiles of the time to it (end to end for the predicted methods).
    pub seconds: Option<Censored>,
    /// The predicted methods' time with the prediction left out.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planner_only_seconds: Option<Censored>,
    /// The strongest classical method's failure-aware median over this method's (> 1: faster);
    /// `None` when this method's median is a miss.
    pub against_strongest: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CarMethodStats {
    pub runs: usize,
    pub solved_share: f64,
    pub first_seconds: Option<Censored>,
    /// Keyed by ε.
    pub targets: BTreeMap<String, CarReach>,
}

/// The results on one car set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CarSetReport {
    pub name: String,
    pub location: String,
    pub digest: String,
    pub tasks: usize,
    pub planning_tasks: usize,
    pub connectivity: BTreeMap<CarRegion, CarConnectivity>,
    /// IoU and Dice of the prediction against each ground-truth kind (`swept`, `band`).
    pub overlap: BTreeMap<String, Overlap>,
    pub methods: BTreeMap<CarMethod, CarMethodStats>,
    /// Per ε: the classical method (no region) with the lowest failure-aware median time.
    pub strongest: BTreeMap<String, CarMethod>,
    /// The prediction's connectivity and IoU by map family (imported maps: by file).
    #[serde(default)]
    pub per_family: BTreeMap<String, CarFamilyReport>,
}

/// The prediction on one family's tasks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CarFamilyReport {
    pub tasks: usize,
    pub connectivity: CarConnectivity,
    /// Against the swept union, where the set has it.
    pub iou_swept: Option<f64>,
}

/// `car-eval.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CarReport {
    pub format_version: u32,
    pub checkpoint: String,
    pub run: Option<String>,
    pub step: Option<u64>,
    pub preset: String,
    pub conditioning: String,
    /// Equal digests: the same sets under the same config, so comparable numbers.
    pub eval_set_digest: String,
    pub car: Car,
    pub budget_seconds: f64,
    pub seeds: u32,
    pub mu: f64,
    pub epsilons: Vec<f64>,
    pub sets: Vec<CarSetReport>,
    pub prediction: Option<PredictionLatency>,
    pub wall_clock_seconds: f64,
}

impl CarReport {
    /// The end-to-end guided method's speedup over the strongest classical planner at the
    /// loosest ε on the first set, and that planner.
    pub fn headline(&self) -> Option<(f64, CarMethod, f64)> {
        let set = self.sets.first()?;
        let eps = key_of(self.epsilons.iter().copied().fold(0.0, f64::max));
        let strongest = *set.strongest.get(&eps)?;
        let reach = set.methods.get(&CarMethod::PredictedHybridInformed)?.targets.get(&eps)?;
        Some((reach.against_strongest.unwrap_or(0.0), strongest, reach.reached_share))
    }
}

fn key_of(eps: f64) -> String {
    format!("{eps}")
}

/// What to evaluate and where the results go.
#[derive(Debug, Clone)]
pub struct CarEvalOptions {
    pub checkpoint: PathBuf,
    pub out: PathBuf,
    pub config: EvaluationConfig,
    pub label: Option<String>,
}

/// One planner run's outcome: per ε the time to it, the first path's time, and the offset
/// (prediction seconds) included in both.
struct Run {
    first: Option<f64>,
    best: Option<f64>,
    result: CarPlanResult,
    offset: f64,
}

/// Scores a checkpoint on car sets; writes `car-eval.json` and `car-report.md` into `opts.out`.
pub fn evaluate_car(sets: &[CarEvalSet], opts: &CarEvalOptions) -> Result<CarReport, EvalError> {
    let c = &opts.config;
    let started = Instant::now();
    let load_clock = Instant::now();
    let predictor = RegionPredictor::load(&opts.checkpoint)?;
    let load_seconds = load_clock.elapsed().as_secs_f64();
    let meta = predictor.meta.clone();
    let car = sets.first().map_or_else(Car::default, |s| s.car);
    let mut reports = Vec::new();
    let mut latencies = Vec::new();
    for (k, set) in sets.iter().enumerate() {
        if set.car != car {
            return Err(EvalError::Input {
                path: PathBuf::from(&set.location),
                message: format!("the set's robot {:?} is not the first set's {car:?}", set.car),
            });
        }
        let t = Instant::now();
        let mut predicted = Vec::with_capacity(set.tasks.len());
        for (b, chunk) in set.tasks.chunks(32).enumerate() {
            let queries: Vec<_> = chunk.iter().map(|t| (t.grid.as_ref(), t.start, t.goal)).collect();
            let seed = lodestar_world::rng::mix64(c.seed ^ ((k as u64) << 32 | b as u64));
            predicted.extend(predictor.predict_poses(&queries, seed)?);
        }
        tracing::info!(set = %set.name, tasks = set.tasks.len(), seconds = t.elapsed().as_secs_f64(), "predicted");
        let planning = planning_tasks(set, c);
        let latency = car_prediction_latency(&predictor, set, &planning, c.seed)?;
        latencies.extend(latency.iter().copied());
        let report = car_set_report(set, &predicted, &planning, &latency, c)?;
        reports.push(report);
    }
    let prediction = PredictionLatency::of(predictor.preset(), latencies, load_seconds);
    let report = CarReport {
        format_version: 1,
        checkpoint: opts.label.clone().unwrap_or_else(|| opts.checkpoint.display().to_string()),
        run: meta.as_ref().map(|m| m.run.clone()),
        step: meta.as_ref().map(|m| m.step),
        preset: predictor.preset().name().to_owned(),
        conditioning: predictor.conditioning.name().to_owned(),
        eval_set_digest: car_digest(sets, c),
        car,
        budget_seconds: c.car_budget,
        seeds: c.car_runs,
        mu: c.mu,
        epsilons: c.epsilons.clone(),
        sets: reports,
        prediction,
        wall_clock_seconds: started.elapsed().as_secs_f64(),
    };
    std::fs::create_dir_all(&opts.out).map_err(|e| EvalError::Io { path: opts.out.clone(), source: e })?;
    let write = |name: &str, bytes: &[u8]| {
        let path = opts.out.join(name);
        lodestar_world::io::atomic_write(&path, bytes).map_err(|source| EvalError::Io { path, source })
    };
    write(CAR_REPORT_JSON, &serde_json::to_vec_pretty(&report).expect("the report serialises"))?;
    write(CAR_REPORT_MD, car_markdown(&report).as_bytes())?;
    Ok(report)
}

/// The digest of car sets under a config.
pub fn car_digest(sets: &[CarEvalSet], c: &EvaluationConfig) -> String {
    let mut config = serde_json::to_value(c).expect("config serialises");
    // The car keys are left out of a config at their defaults; they decide a car's numbers.
    config["car_budget"] = c.car_budget.into();
    config["car_runs"] = c.car_runs.into();
    let input = format!("car|{}|{config}", sets.iter().map(|s| s.digest.as_str()).collect::<Vec<_>>().join(","));
    lodestar_shards::sha256_hex(input.as_bytes())
}

/// [`evaluate_car`], unless `opts.out` holds a car evaluation of these sets under this config
/// already: the report and whether it was computed now.
pub fn evaluate_car_unless_done(sets: &[CarEvalSet], opts: &CarEvalOptions) -> Result<(CarReport, bool), EvalError> {
    let digest = car_digest(sets, &opts.config);
    let done = std::fs::read(opts.out.join(CAR_REPORT_JSON))
        .ok()
        .and_then(|b| serde_json::from_slice::<CarReport>(&b).ok())
        .filter(|r| r.eval_set_digest == digest);
    match done {
        Some(r) => Ok((r, false)),
        None => Ok((evaluate_car(sets, opts)?, true)),
    }
}

/// The files [`evaluate_car`] writes.
pub const CAR_REPORT_JSON: &str = "car-eval.json";
pub const CAR_REPORT_MD: &str = "car-report.md";

/// The tasks the planners run on: a seeded subset of `evaluation.rrt_star_tasks`, in set order
/// (a set lists a map's tasks together, so its first tasks would be a few maps').
pub fn planning_tasks(set: &CarEvalSet, c: &EvaluationConfig) -> Vec<usize> {
    use rand::seq::SliceRandom;
    let mut all: Vec<usize> = (0..set.tasks.len()).collect();
    all.shuffle(&mut stream(c.seed, &[0x4341_5250, 0x5441_534b]));
    all.truncate(c.rrt_star_tasks);
    all.sort_unstable();
    all
}

/// Each planning task's prediction latency as a user pays it: the median of 3 predictions at
/// batch 1 on a one-thread pool, with the region's sampling table and search area built.
fn car_prediction_latency(
    predictor: &RegionPredictor,
    set: &CarEvalSet,
    planning: &[usize],
    seed: u64,
) -> Result<Vec<f64>, EvalError> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("a one-thread pool");
    let mut out = Vec::with_capacity(planning.len());
    for &t in planning {
        let task = &set.tasks[t];
        let mut times = Vec::with_capacity(3);
        for r in 0..3u64 {
            let clock = Instant::now();
            pool.install(|| -> Result<(), EvalError> {
                let region =
                    predictor.predict_poses(&[(task.grid.as_ref(), task.start, task.goal)], seed ^ r)?.remove(0);
                let (cells, area) = guidance(&region.cells, task);
                std::hint::black_box((&cells, &area));
                Ok(())
            })?;
            times.push(clock.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        out.push(times[1]);
    }
    Ok(out)
}

/// What a planner needs of a region: its cells for sampling and the grown area for Hybrid A*.
fn guidance(cells: &[u32], task: &CarEvalTask) -> (RegionCells, SearchArea) {
    let (w, h) = (task.grid.width(), task.grid.height());
    let (s, g) = (task.start.point(), task.goal.point());
    (RegionCells::new(cells.to_vec(), w, s, g), SearchArea::grown(cells, w, h, REGION_GROW, s, g))
}

fn car_set_report(
    set: &CarEvalSet,
    predicted: &[lodestar_gan::Region],
    planning: &[usize],
    latency: &[f64],
    c: &EvaluationConfig,
) -> Result<CarSetReport, EvalError> {
    // Connectivity and overlap over every task.
    let sources: Vec<(CarRegion, Vec<Option<&RegionMask>>)> = vec![
        (CarRegion::Predicted, predicted.iter().map(|r| Some(&r.mask)).collect()),
        (CarRegion::PredictedRaw, predicted.iter().map(|r| Some(&r.raw)).collect()),
        (CarRegion::Swept, set.tasks.iter().map(|t| t.swept.as_ref()).collect()),
        (CarRegion::Band, set.tasks.iter().map(|t| t.band.as_ref()).collect()),
    ];
    let mut conn = BTreeMap::new();
    let mut predicted_conn: Vec<(bool, bool, bool)> = Vec::new();
    for (source, masks) in &sources {
        if masks.iter().any(Option::is_none) || masks.is_empty() {
            continue;
        }
        let per_task: Vec<(bool, bool, bool)> = set
            .tasks
            .par_iter()
            .zip(masks.par_iter())
            .enumerate()
            .map(|(i, (task, mask))| car_connectivity(mask.expect("checked"), task, c, &[i as u64, *source as u64]))
            .collect();
        conn.insert(*source, connectivity_of(&per_task));
        if *source == CarRegion::Predicted {
            predicted_conn = per_task;
        }
    }
    let mut families: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for (i, t) in set.tasks.iter().enumerate() {
        families.entry(t.family.clone()).or_default().push(i);
    }
    let per_family = families
        .into_iter()
        .map(|(family, idx)| {
            let of: Vec<(bool, bool, bool)> = idx.iter().map(|&i| predicted_conn[i]).collect();
            let ious: Vec<f64> =
                idx.iter().filter_map(|&i| set.tasks[i].swept.as_ref().map(|t| predicted[i].mask.iou(t))).collect();
            let iou_swept = (ious.len() == idx.len()).then(|| ious.iter().sum::<f64>() / ious.len() as f64);
            (family, CarFamilyReport { tasks: idx.len(), connectivity: connectivity_of(&of), iou_swept })
        })
        .collect();
    let mut overlap = BTreeMap::new();
    type Truth = fn(&CarEvalTask) -> Option<&RegionMask>;
    let kinds: [(&str, Truth); 2] = [("swept", |t| t.swept.as_ref()), ("band", |t| t.band.as_ref())];
    for (kind, truth) in kinds {
        let pairs: Vec<(&RegionMask, &RegionMask)> =
            set.tasks.iter().zip(predicted).filter_map(|(t, p)| truth(t).map(|m| (m, &p.mask))).collect();
        if pairs.len() == set.tasks.len() && !pairs.is_empty() {
            let n = pairs.len() as f64;
            overlap.insert(
                kind.to_owned(),
                Overlap {
                    iou: pairs.iter().map(|(t, p)| p.iou(t)).sum::<f64>() / n,
                    dice: pairs.iter().map(|(t, p)| p.dice(t)).sum::<f64>() / n,
                },
            );
        }
    }
    // The planning comparison.
    let methods: Vec<CarMethod> = CarMethod::ALL
        .into_iter()
        .filter(|m| match m.region() {
            Some(CarRegion::Swept) => set.tasks.iter().all(|t| t.swept.is_some()),
            Some(CarRegion::Band) => set.tasks.iter().all(|t| t.band.is_some()),
            _ => true,
        })
        .collect();
    let regions: Vec<[Option<(RegionCells, SearchArea)>; 3]> = planning
        .iter()
        .map(|&t| {
            let task = &set.tasks[t];
            let of = |m: Option<&RegionMask>| m.map(|m| guidance(&m.free_cells(&task.grid), task));
            [of(Some(&predicted[t].mask)), of(task.swept.as_ref()), of(task.band.as_ref())]
        })
        .collect();
    let count = methods.len();
    let runs: Vec<(usize, usize, u32)> = (0..planning.len())
        .flat_map(|p| (0..c.car_runs).flat_map(move |s| (0..count).map(move |m| (m, p, s))))
        .collect();
    let bar = indicatif::ProgressBar::new(runs.len() as u64).with_style(
        indicatif::ProgressStyle::with_template("{prefix} {bar:40} {pos}/{len} car runs {elapsed_precise} (eta {eta})")
            .expect("valid template"),
    );
    bar.set_prefix(format!("eval {}", set.name));
    tracing::info!(set = %set.name, tasks = planning.len(), runs = runs.len(), budget = c.car_budget, "car planning");
    let results: Vec<Run> = runs
        .par_iter()
        .map(|&(m, p, seed)| {
            let method = methods[m];
            let task = &set.tasks[planning[p]];
            let slot = match method.region() {
                Some(CarRegion::Predicted | CarRegion::PredictedRaw) => Some(0),
                Some(CarRegion::Swept) => Some(1),
                Some(CarRegion::Band) => Some(2),
                None => None,
            };
            let guide = slot.and_then(|i| regions[p][i].as_ref());
            let offset = if method.region() == Some(CarRegion::Predicted) { latency[p] } else { 0.0 };
            let sampler =
                guide.map_or(CarSampler::Uniform, |(cells, _)| CarSampler::Region { region: cells, mu: c.mu });
            let q = CarQuery {
                start: task.start,
                goal: task.goal,
                planner: method.planner(),
                budget: c.car_budget,
                hybrid: HybridAStarOptions { heuristic_weight: 1.5, ..HybridAStarOptions::default() },
                rrt: CarRrtOptions::default(),
                sampler,
                area: guide.filter(|_| method.planner() == CarPlanner::HybridInformed).map(|(_, area)| area),
            };
            // The clock started when the query came in: the prediction's time before planning.
            let now = Instant::now();
            let clock = now.checked_sub(Duration::from_secs_f64(offset)).unwrap_or(now);
            let mut rng = stream(c.seed, &[0x4341_5252, planning[p] as u64, seed as u64]);
            let result = plan_car(&task.grid, &task.checker, &q, &mut rng, clock);
            bar.inc(1);
            Run { first: result.history.first().map(|i| i.seconds), best: result.cost, result, offset }
        })
        .collect();
    bar.finish_and_clear();
    // The best-known cost per planning task.
    let mut best: Vec<f64> = planning.iter().map(|&t| set.tasks[t].upper.unwrap_or(f64::INFINITY)).collect();
    for (&(_, p, _), r) in runs.iter().zip(&results) {
        if let Some(cost) = r.best {
            best[p] = best[p].min(cost);
        }
    }
    let mut stats = BTreeMap::new();
    let mut medians: BTreeMap<(CarMethod, String), Option<f64>> = BTreeMap::new();
    for (m, &method) in methods.iter().enumerate() {
        let mine: Vec<(usize, &Run)> =
            runs.iter().zip(&results).filter(|((mm, _, _), _)| *mm == m).map(|(&(_, p, _), r)| (p, r)).collect();
        let n = mine.len().max(1) as f64;
        let mut targets = BTreeMap::new();
        for &eps in &c.epsilons {
            let reach: Vec<Option<f64>> = mine
                .iter()
                .map(|&(p, r)| r.result.first_at_or_below((1.0 + eps) * best[p] + 1e-9).map(|i| i.seconds))
                .collect();
            let planner_only: Vec<Option<f64>> =
                mine.iter().zip(&reach).map(|((_, r), x)| x.map(|s| (s - r.offset).max(0.0))).collect();
            let seconds = censored(&reach);
            medians.insert((method, key_of(eps)), seconds.as_ref().and_then(|s| s.median));
            targets.insert(
                key_of(eps),
                CarReach {
                    reached_share: reach.iter().filter(|x| x.is_some()).count() as f64 / n,
                    seconds,
                    planner_only_seconds: (method.region() == Some(CarRegion::Predicted))
                        .then(|| censored(&planner_only))
                        .flatten(),
                    against_strongest: None,
                },
            );
        }
        let first: Vec<Option<f64>> = mine.iter().map(|(_, r)| r.first).collect();
        stats.insert(
            method,
            CarMethodStats {
                runs: mine.len(),
                solved_share: first.iter().filter(|x| x.is_some()).count() as f64 / n,
                first_seconds: censored(&first),
                targets,
            },
        );
    }
    let mut strongest = BTreeMap::new();
    for &eps in &c.epsilons {
        let key = key_of(eps);
        let classical = methods
            .iter()
            .filter(|m| m.region().is_none())
            .min_by(|a, b| {
                let at = |m: &CarMethod| medians[&(*m, key.clone())].unwrap_or(f64::INFINITY);
                at(a).total_cmp(&at(b))
            })
            .copied();
        let Some(reference) = classical else { continue };
        strongest.insert(key.clone(), reference);
        let base = medians[&(reference, key.clone())];
        for (method, s) in stats.iter_mut() {
            let mine = medians[&(*method, key.clone())];
            if let Some(r) = s.targets.get_mut(&key) {
                r.against_strongest = match (base, mine) {
                    (Some(b), Some(x)) if x > 0.0 => Some(b / x),
                    (None, Some(_)) => Some(f64::INFINITY),
                    _ => None,
                };
            }
        }
    }
    Ok(CarSetReport {
        name: set.name.clone(),
        location: set.location.clone(),
        digest: set.digest.clone(),
        tasks: set.tasks.len(),
        planning_tasks: planning.len(),
        connectivity: conn,
        overlap,
        methods: stats,
        strongest,
        per_family,
    })
}

/// Shares of (point paper, point strict, car) connectivity over tasks.
fn connectivity_of(per_task: &[(bool, bool, bool)]) -> CarConnectivity {
    let n = per_task.len().max(1) as f64;
    let share = |f: fn(&(bool, bool, bool)) -> bool| per_task.iter().filter(|x| f(x)).count() as f64 / n;
    CarConnectivity { point_paper: share(|x| x.0), point_strict: share(|x| x.1), car: share(|x| x.2) }
}

/// (point paper, point strict, car) connectivity of one region for one task.
fn car_connectivity(
    mask: &RegionMask,
    task: &CarEvalTask,
    c: &EvaluationConfig,
    seed_path: &[u64],
) -> (bool, bool, bool) {
    let point = EvalTask {
        name: task.name.clone(),
        family: task.family.clone(),
        grid: task.grid.clone(),
        start: task.start.point(),
        goal: task.goal.point(),
        truth: None,
        near_optimal: None,
        map: None,
    };
    let (paper, strict) = connectivity(mask, &point, c, seed_path);
    let (_, area) = guidance(&mask.free_cells(&task.grid), task);
    let goal_distance = GoalDistance::for_car(&task.grid, &task.checker, task.goal.point());
    let opts =
        HybridAStarOptions { heuristic_weight: 1.5, time_limit: Some(c.car_budget), ..HybridAStarOptions::default() };
    let car =
        hybrid_a_star_within(&task.checker, &goal_distance, task.start, task.goal, &opts, Instant::now(), Some(&area))
            .solved();
    (paper, strict, car)
}

/// `car-report.md`: the tables of [`CarReport`] for a person.
pub fn car_markdown(r: &CarReport) -> String {
    use std::fmt::Write;
    let mut md = String::new();
    let ms = |c: &Option<Censored>| {
        c.as_ref().and_then(|c| c.median).map_or("miss".to_owned(), |s| format!("{:.1}", s * 1e3))
    };
    let _ = writeln!(md, "# Car evaluation: {}\n", r.checkpoint);
    let _ = writeln!(
        md,
        "Step {}, preset `{}`, conditioning `{}`; robot {}×{} ({} reference), radius {}, {}; {} seeds a task, {} s \
         budget, μ = {}. Times are failure-aware medians (a miss is slower than every hit), end to end for the \
         predicted methods (their prediction counted); the best-known cost is the best any run here found.\n",
        r.step.map_or("?".into(), |s| s.to_string()),
        r.preset,
        r.conditioning,
        r.car.length,
        r.car.width,
        r.car.reference.name(),
        r.car.turning_radius,
        r.car.motion.name(),
        r.seeds,
        r.budget_seconds,
        r.mu
    );
    if let Some(p) = &r.prediction {
        let _ = writeln!(
            md,
            "Prediction: p50 {:.2} ms, p99 {:.2} ms per query (batch 1, one thread, post-processing included; \
             loading the model {:.0} ms, once).\n",
            p.p50_seconds * 1e3,
            p.p99_seconds * 1e3,
            p.load_seconds * 1e3
        );
    }
    for s in &r.sets {
        let _ = writeln!(md, "## {} ({} tasks, {} planned; {})\n", s.name, s.tasks, s.planning_tasks, s.location);
        let _ =
            writeln!(md, "| region | point connectivity (paper) | (strict) | car connectivity (confined Hybrid A*) |");
        let _ = writeln!(md, "|---|---|---|---|");
        for (source, c) in &s.connectivity {
            let _ = writeln!(
                md,
                "| {} | {:.1}% | {:.1}% | {:.1}% |",
                source.name(),
                100.0 * c.point_paper,
                100.0 * c.point_strict,
                100.0 * c.car
            );
        }
        for (kind, o) in &s.overlap {
            let _ = writeln!(md, "\nIoU against the {kind}: {:.3} (Dice {:.3})", o.iou, o.dice);
        }
        if !s.per_family.is_empty() {
            let _ =
                writeln!(md, "\n| family | tasks | car connectivity | point connectivity (strict) | IoU vs swept |");
            let _ = writeln!(md, "|---|---|---|---|---|");
            for (family, f) in &s.per_family {
                let _ = writeln!(
                    md,
                    "| {family} | {} | {:.1}% | {:.1}% | {} |",
                    f.tasks,
                    100.0 * f.connectivity.car,
                    100.0 * f.connectivity.point_strict,
                    f.iou_swept.map_or("–".to_owned(), |v| format!("{v:.3}"))
                );
            }
        }
        let _ = writeln!(md);
        let mut header = "| method | runs | solved | first path (ms) |".to_owned();
        let mut rule = "|---|---|---|---|".to_owned();
        for eps in &r.epsilons {
            let _ = write!(header, " reached {} | time to {} (ms) | ×strongest |", 1.0 + eps, 1.0 + eps);
            rule.push_str("---|---|---|");
        }
        let _ = writeln!(md, "{header}\n{rule}");
        for (method, m) in &s.methods {
            let mut row = format!(
                "| {} | {} | {:.0}% | {} |",
                method.name(),
                m.runs,
                100.0 * m.solved_share,
                ms(&m.first_seconds)
            );
            for eps in &r.epsilons {
                match m.targets.get(&key_of(*eps)) {
                    Some(t) => {
                        let time = match &t.planner_only_seconds {
                            Some(p) => format!("{} (planner only {})", ms(&t.seconds), ms(&Some(*p))),
                            None => ms(&t.seconds),
                        };
                        let ratio = t.against_strongest.map_or("—".to_owned(), |x| format!("{x:.2}"));
                        let _ = write!(row, " {:.0}% | {time} | {ratio} |", 100.0 * t.reached_share);
                    }
                    None => row.push_str(" – | – | – |"),
                }
            }
            let _ = writeln!(md, "{row}");
        }
        for (eps, m) in &s.strongest {
            let _ = writeln!(md, "\nStrongest classical planner to (1 + {eps})× best-known: {}.", m.name());
        }
        let _ = writeln!(md);
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use lodestar_planner::car::{Motion, Reference};

    #[test]
    fn a_samples_robot_record_is_the_planners_car() {
        let record = |reference: &str, motion: &str| CarRecord {
            length: 4.0,
            width: 2.0,
            reference: reference.into(),
            turning_radius: 8.0,
            motion: motion.into(),
        };
        let car = car_of(&record("rear-axle", "dubins")).unwrap();
        assert_eq!((car.reference, car.motion, car.turning_radius), (Reference::RearAxle, Motion::Dubins, 8.0));
        assert_eq!(car_of(&record("centre", "reeds-shepp")).unwrap(), Car::default());
        assert!(car_of(&record("centre", "hover")).unwrap_err().contains("hover"));
    }

    #[test]
    fn every_guided_method_names_its_region_and_the_classical_ones_none() {
        for m in CarMethod::ALL {
            let name = m.name();
            match m.region() {
                None => assert_eq!(name, m.planner().name()),
                Some(CarRegion::Predicted) => assert!(name.ends_with("predicted, end to end"), "{name}"),
                Some(r) => assert!(name.contains(r.name()), "{name}"),
            }
        }
        // Keys of the JSON report are the kebab-case variant names, and read back.
        let json = serde_json::to_string(&BTreeMap::from([(CarMethod::PredictedHybridInformed, 1)])).unwrap();
        assert_eq!(json, r#"{"predicted-hybrid-informed":1}"#);
        let back: BTreeMap<CarMethod, i32> = serde_json::from_str(&json).unwrap();
        assert_eq!(back[&CarMethod::PredictedHybridInformed], 1);
    }
}

//! The `[dataset]` and `[generation]` sections: what a generation worker needs, and all it gets
//! (the pool hands workers exactly these two sections, never a path to a file it could re-read).

use lodestar_planner::car::Car;
use lodestar_world::MapFamily;
use serde::{Deserialize, Serialize};

/// The robot a dataset's tasks are planned for.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Robot {
    /// A point (the paper's): RRT paths and the fast-marching band.
    #[default]
    Point,
    /// A car-like robot (`generation.car`): SE(2) RRT paths with the footprint's swept cells, and
    /// the band over (x, y, θ).
    Car,
}

/// `[dataset]`: what to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DatasetConfig {
    /// The dataset's id, recorded in every shard.
    pub name: String,
    pub seed: u64,
    pub num_shards: u32,
    pub maps_per_shard: u32,
    /// Families to draw maps from, uniformly.
    pub families: Vec<MapFamily>,
    /// Map side in cells (the paper: 201).
    pub map_size: u32,
    /// Windows of real maps for a share of the map slots (none by default; left out of a
    /// dataset's hash while unused, so datasets without crops keep theirs).
    #[serde(skip_serializing_if = "CropsConfig::is_unused")]
    pub crops: CropsConfig,
}

/// `[dataset.crops]`: windows cut from real maps ([`crate::crops`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CropsConfig {
    /// The source maps (`.yaml` ROS map_server, `.map` MovingAI, `.png`); relative paths are
    /// taken from the config file's folder.
    pub maps: Vec<String>,
    /// The share of map slots that are crops; the others draw from `dataset.families`.
    pub share: f64,
    /// Source cells per dataset cell along a side: a crop is `map_size × downsample` source
    /// cells, an obstacle wherever any of its source cells is one.
    pub downsample: u32,
    /// SHA-256 of the source maps' names and cells: filled in when the config is read (so the
    /// dataset's hash covers the maps' contents) and checked by every worker. Given, it is checked.
    pub digest: String,
}

impl Default for CropsConfig {
    fn default() -> Self {
        Self { maps: Vec::new(), share: 0.5, downsample: 1, digest: String::new() }
    }
}

impl CropsConfig {
    /// Whether the table is left at its default (no crops at all).
    pub fn is_unused(&self) -> bool {
        *self == Self::default()
    }

    /// Whether map slots draw crops.
    pub fn is_used(&self) -> bool {
        !self.is_unused()
    }
}

/// `[generation]`: how tasks and ground truth are made and stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GenerationConfig {
    pub min_tasks: u32,
    pub max_tasks: u32,
    /// Least start–goal distance, in cells.
    pub min_distance: f64,
    pub max_attempts_per_task: u32,
    /// RRT runs per task (the paper: 50).
    pub runs: u32,
    pub step: f64,
    pub goal_bias: f64,
    pub goal_radius: f64,
    pub max_iterations: u32,
    /// Side of the region image (the model's 64).
    pub region_size: u32,
    /// Width in region pixels of each path when rasterised.
    pub line_width: u32,
    /// Uncompressed bytes per MCAP chunk.
    pub chunk_size: u64,
    /// Write Foxglove preview channels.
    pub preview: bool,
    /// Also store each task's near-optimal band ([`RegionKind::NearOptimal`]) beside the paper's
    /// RRT union, so one dataset trains either target.
    ///
    /// [`RegionKind::NearOptimal`]: lodestar_shards::RegionKind::NearOptimal
    pub near_optimal: bool,
    /// δ of the band: the cells some start–goal path of cost ≤ (1 + δ)·c* crosses.
    pub near_optimal_delta: f64,
    /// The robot the tasks are for. A car's ground truth takes `runs`, `goal_bias` and
    /// `max_iterations` as a point's does, and `step` as its RRT's steering range.
    pub robot: Robot,
    /// The car (`robot = "car"`): footprint, reference point, turning radius and motion model.
    pub car: Car,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            name: "default".into(),
            seed: 1,
            num_shards: 4,
            maps_per_shard: 4,
            families: MapFamily::ALL.to_vec(),
            map_size: lodestar_world::DEFAULT_SIZE,
            crops: CropsConfig::default(),
        }
    }
}

/// The paper's generation: 20–50 tasks a map, the union of 50 RRT runs of step 5.
impl Default for GenerationConfig {
    fn default() -> Self {
        Self {
            min_tasks: 20,
            max_tasks: 50,
            min_distance: 50.0,
            max_attempts_per_task: 1000,
            runs: 50,
            step: 5.0,
            goal_bias: 0.05,
            goal_radius: 5.0,
            max_iterations: 20_000,
            region_size: lodestar_world::MODEL_SIZE,
            line_width: 1,
            chunk_size: 256 * 1024,
            preview: true,
            near_optimal: false,
            // TransPath's path-probability cut: paths within 5% of the optimum.
            near_optimal_delta: 0.05,
            robot: Robot::Point,
            car: Car::default(),
        }
    }
}

/// The two sections together: a worker's whole input, and the TOML the local engine gives it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GenerationSpec {
    pub dataset: DatasetConfig,
    pub generation: GenerationConfig,
}

impl GenerationSpec {
    /// The first key out of range: (key, value, what was expected).
    pub fn check_sections(d: &DatasetConfig, g: &GenerationConfig) -> Result<(), (&'static str, String, &'static str)> {
        // The name is a folder under shards/: "." and ".." would land elsewhere.
        if d.name.is_empty()
            || d.name.starts_with('.')
            || !d.name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        {
            return Err((
                "dataset.name",
                format!("{:?}", d.name),
                "a non-empty name of letters, digits, - _ . not starting with .",
            ));
        }
        if !(1..=lodestar_shards::manifest::MAX_SHARDS).contains(&d.num_shards) {
            return Err(("dataset.num_shards", d.num_shards.to_string(), "1..=1000000"));
        }
        if !(1..=100_000).contains(&d.maps_per_shard) {
            return Err(("dataset.maps_per_shard", d.maps_per_shard.to_string(), "1..=100000"));
        }
        if d.families.is_empty() {
            return Err(("dataset.families", "[]".into(), "at least one family"));
        }
        if !(32..=4096).contains(&d.map_size) {
            return Err(("dataset.map_size", d.map_size.to_string(), "32..=4096"));
        }
        if d.crops.is_used() {
            let c = &d.crops;
            if c.maps.is_empty() || c.maps.len() > 10_000 {
                return Err(("dataset.crops.maps", format!("{} maps", c.maps.len()), "1..=10000 map files"));
            }
            if !(c.share > 0.0 && c.share <= 1.0) {
                return Err(("dataset.crops.share", c.share.to_string(), "a share in (0, 1]"));
            }
            if !(1..=16).contains(&c.downsample) {
                return Err(("dataset.crops.downsample", c.downsample.to_string(), "1..=16 source cells per cell"));
            }
            if !(c.digest.is_empty() || c.digest.len() == 64 && c.digest.bytes().all(|b| b.is_ascii_hexdigit())) {
                return Err(("dataset.crops.digest", format!("{:?}", c.digest), "64 hex digits, or left out"));
            }
        }
        if g.min_tasks == 0 || g.min_tasks > g.max_tasks || g.max_tasks > 10_000 {
            return Err((
                "generation.min_tasks",
                format!("{}..{}", g.min_tasks, g.max_tasks),
                "1 ≤ min_tasks ≤ max_tasks ≤ 10000",
            ));
        }
        if !(g.min_distance >= 0.0 && g.min_distance < d.map_size as f64) {
            return Err(("generation.min_distance", g.min_distance.to_string(), "0 ≤ min_distance < map_size"));
        }
        if !(1..=1_000_000).contains(&g.max_attempts_per_task) {
            return Err(("generation.max_attempts_per_task", g.max_attempts_per_task.to_string(), "1..=1000000"));
        }
        if !(1..=10_000).contains(&g.runs) {
            return Err(("generation.runs", g.runs.to_string(), "1..=10000"));
        }
        if !(g.step >= 0.01 && g.step <= d.map_size as f64) {
            return Err(("generation.step", g.step.to_string(), "0.01 ≤ step ≤ map_size cells"));
        }
        if !(0.0..=1.0).contains(&g.goal_bias) {
            return Err(("generation.goal_bias", g.goal_bias.to_string(), "a probability in [0, 1]"));
        }
        if !(g.goal_radius > 0.0 && g.goal_radius.is_finite()) {
            return Err(("generation.goal_radius", g.goal_radius.to_string(), "a positive number of cells"));
        }
        // With the step, this bounds a run's time (a step of 1e-9 once ran for ever).
        if !(1..=10_000_000).contains(&g.max_iterations) {
            return Err(("generation.max_iterations", g.max_iterations.to_string(), "1..=10000000"));
        }
        if !(8..=lodestar_shards::sample::MAX_REGION_SIDE).contains(&g.region_size) {
            return Err(("generation.region_size", g.region_size.to_string(), "8..=1024"));
        }
        if !(1..=16).contains(&g.line_width) {
            return Err(("generation.line_width", g.line_width.to_string(), "1..=16"));
        }
        if !(4096..=lodestar_shards::reader::MAX_CHUNK_BYTES / 2).contains(&g.chunk_size) {
            return Err(("generation.chunk_size", g.chunk_size.to_string(), "4096..=33554432 bytes"));
        }
        if !(g.near_optimal_delta > 0.0 && g.near_optimal_delta <= 1.0) {
            return Err(("generation.near_optimal_delta", g.near_optimal_delta.to_string(), "a share in (0, 1]"));
        }
        if g.robot == Robot::Car
            && let Err(e) = g.car.validate_for(d.map_size, d.map_size)
        {
            return Err(("generation.car", e.to_string(), "a footprint and turning radius in cells that fit the map"));
        }
        Ok(())
    }

    pub fn check(&self) -> Result<(), (&'static str, String, &'static str)> {
        Self::check_sections(&self.dataset, &self.generation)
    }

    /// The sections that decide a dataset's bytes, as canonical JSON.
    pub fn json_of(d: &DatasetConfig, g: &GenerationConfig) -> String {
        let mut generation = serde_json::to_value(g).expect("config serialises");
        let keys = generation.as_object_mut().expect("a struct serialises to an object");
        if !g.near_optimal {
            // Datasets without the band keep the hash they had before the band existed.
            keys.remove("near_optimal");
            keys.remove("near_optimal_delta");
        }
        if g.robot == Robot::Point {
            // Point datasets keep the hash they had before cars existed.
            keys.remove("robot");
            keys.remove("car");
        }
        let mut dataset = serde_json::to_value(d).expect("config serialises");
        if let Some(crops) = dataset.get_mut("crops").and_then(|c| c.as_object_mut()) {
            // The digest covers the maps' names and cells; where a host mounts them does not
            // change the bytes.
            crops.remove("maps");
        }
        serde_json::to_string(&serde_json::json!({ "dataset": dataset, "generation": generation }))
            .expect("config serialises")
    }

    pub fn generation_json(&self) -> String {
        Self::json_of(&self.dataset, &self.generation)
    }

    /// SHA-256 (hex) of [`GenerationSpec::generation_json`]: shards record it, so a shard made by
    /// another config is recognised.
    pub fn generation_hash(&self) -> String {
        lodestar_shards::sha256_hex(self.generation_json().as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_dataset_keeps_its_hash_and_a_car_dataset_has_its_own() {
        let point = GenerationSpec::default();
        let json = point.generation_json();
        assert!(!json.contains("\"robot\"") && !json.contains("\"car\""), "{json}");
        // The default point config's hash, as it was before cars existed.
        assert_eq!(point.generation_hash(), "574ad5da0d514dacf52f21ba094859703b22910fd06cff77cc4aa026c4cdbcc8");
        let mut car = point.clone();
        car.generation.robot = Robot::Car;
        assert!(car.generation_json().contains("\"turning_radius\":8.0"));
        let mut wider = car.clone();
        wider.generation.car.width = 3.0;
        assert_ne!(car.generation_hash(), point.generation_hash());
        assert_ne!(car.generation_hash(), wider.generation_hash());
        // The car is checked only when it is used.
        let mut huge = point.clone();
        huge.generation.car.length = 500.0;
        assert!(huge.check().is_ok());
        huge.generation.robot = Robot::Car;
        let (key, value, _) = huge.check().unwrap_err();
        assert_eq!(key, "generation.car");
        assert!(value.contains("does not fit"), "{value}");
    }

    #[test]
    fn a_car_table_may_give_only_what_differs() {
        let spec: GenerationSpec = toml::from_str(
            "[generation]\nrobot = \"car\"\n[generation.car]\nturning_radius = 5.0\nmotion = \"dubins\"\n",
        )
        .unwrap();
        assert_eq!(spec.generation.car.turning_radius, 5.0);
        assert_eq!(spec.generation.car.length, 4.0);
        let bad = toml::from_str::<GenerationSpec>("[generation.car]\nradius = 5.0\n").unwrap_err();
        assert!(bad.to_string().contains("radius"), "{bad}");
    }
}

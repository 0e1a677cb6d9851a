//! The decoded sample and its protobuf form.

use crate::error::SampleError;
use crate::proto;
use lodestar_world::{Grid, Point, RegionMask};
use prost::Message;
use serde::{Deserialize, Serialize};

/// Fixed-point units per cell of stored paths (1/8 cell).
pub const PATH_SCALE: u32 = 8;

/// Largest map side a sample may declare; bounds allocation when decoding hostile input.
pub const MAX_MAP_SIDE: u32 = 8192;
/// Largest region side a sample may declare.
pub const MAX_REGION_SIDE: u32 = 1024;

/// The generation parameters that decide a sample's content.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GenerationParams {
    pub step: f64,
    pub goal_bias: f64,
    pub goal_radius: f64,
    pub runs: u32,
    pub max_iterations: u32,
    pub line_width: u32,
}

/// Which ground-truth region a model learns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RegionKind {
    /// The paper's: the union of the successful RRT paths (`Sample::region`).
    #[default]
    RrtUnion,
    /// The cells some path within (1 + δ)·c* crosses (`Sample::near_optimal`).
    NearOptimal,
}

impl RegionKind {
    pub const ALL: [RegionKind; 2] = [RegionKind::RrtUnion, RegionKind::NearOptimal];

    pub fn name(self) -> &'static str {
        match self {
            Self::RrtUnion => "rrt-union",
            Self::NearOptimal => "near-optimal",
        }
    }
}

impl std::fmt::Display for RegionKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A sample's near-optimal band (see [`RegionKind::NearOptimal`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NearOptimalRegion {
    pub region: RegionMask,
    pub delta: f64,
    /// The distance fields' shortest start–goal cost.
    pub cost: f64,
}

/// The car a sample's task was planned for (the planner's `Car`, recorded by name so that this
/// crate, which must not plan, can hold it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CarRecord {
    pub length: f64,
    pub width: f64,
    /// `centre` or `rear-axle`.
    pub reference: String,
    pub turning_radius: f64,
    /// `dubins` or `reeds-shepp`.
    pub motion: String,
}

/// The reference-point names a [`CarRecord`] may carry.
pub const CAR_REFERENCES: [&str; 2] = ["centre", "rear-axle"];
/// The motion-model names a [`CarRecord`] may carry.
pub const CAR_MOTIONS: [&str; 2] = ["dubins", "reeds-shepp"];

/// What a car's sample adds to a point's: the robot and the two headings (radians).
#[derive(Debug, Clone, PartialEq)]
pub struct CarTask {
    pub robot: CarRecord,
    pub start_heading: f64,
    pub goal_heading: f64,
}

/// One ground-truth sample: a task on a map, its successful RRT paths and the region.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub dataset_id: String,
    pub shard_index: u32,
    pub map_index: u32,
    pub task_index: u32,
    /// Position in the shard; also the MCAP `log_time`.
    pub ordinal: u64,
    pub map_family: String,
    pub grid: Grid,
    pub start: Point,
    pub goal: Point,
    /// Successful paths, in cells (stored to 1/[`PATH_SCALE`] of a cell).
    pub paths: Vec<Vec<Point>>,
    pub runs_attempted: u32,
    pub runs_failed: u32,
    pub region: RegionMask,
    pub params: GenerationParams,
    /// The near-optimal band, when the dataset makes it (same side as `region`).
    pub near_optimal: Option<NearOptimalRegion>,
    /// Set for a car's task: then `start` and `goal` are the reference point's, `paths` its
    /// polylines, and `region` the cells the footprint sweeps.
    pub car: Option<CarTask>,
}

fn pack_bits(bits: impl ExactSizeIterator<Item = bool>) -> Vec<u8> {
    let mut out = vec![0u8; bits.len().div_ceil(8)];
    for (i, b) in bits.enumerate() {
        if b {
            out[i / 8] |= 1 << (i % 8);
        }
    }
    out
}

/// The eight bits of every byte value, least significant first.
const BYTE_BITS: [[bool; 8]; 256] = {
    let mut t = [[false; 8]; 256];
    let mut v = 0;
    while v < 256 {
        let mut k = 0;
        while k < 8 {
            t[v][k] = v & (1 << k) != 0;
            k += 1;
        }
        v += 1;
    }
    t
};

fn unpack_bits(bytes: &[u8], n: usize) -> Vec<bool> {
    let mut out = Vec::with_capacity(bytes.len() * 8);
    for &b in bytes {
        out.extend_from_slice(&BYTE_BITS[b as usize]);
    }
    out.truncate(n);
    out
}

fn quantize(v: f64) -> i32 {
    (v * PATH_SCALE as f64).round() as i32
}

fn encode_polyline(points: &[Point]) -> proto::Polyline {
    let q: Vec<(i32, i32)> = points.iter().map(|p| (quantize(p.x), quantize(p.y))).collect();
    let (x0, y0) = q.first().copied().unwrap_or((0, 0));
    let deltas = q.windows(2).flat_map(|w| [w[1].0 - w[0].0, w[1].1 - w[0].1]).collect();
    proto::Polyline { x0, y0, deltas }
}

fn decode_polyline(p: &proto::Polyline) -> Result<Vec<Point>, SampleError> {
    if !p.deltas.len().is_multiple_of(2) {
        return Err(SampleError::Field { field: "paths.deltas", message: "odd number of coordinates".into() });
    }
    let s = PATH_SCALE as f64;
    let (mut x, mut y) = (p.x0 as i64, p.y0 as i64);
    let mut out = Vec::with_capacity(1 + p.deltas.len() / 2);
    out.push(Point::new(x as f64 / s, y as f64 / s));
    for d in p.deltas.chunks_exact(2) {
        x += d[0] as i64;
        y += d[1] as i64;
        out.push(Point::new(x as f64 / s, y as f64 / s));
    }
    Ok(out)
}

impl Sample {
    /// The region of a kind, if the sample carries it.
    pub fn target(&self, kind: RegionKind) -> Option<&RegionMask> {
        match kind {
            RegionKind::RrtUnion => Some(&self.region),
            RegionKind::NearOptimal => self.near_optimal.as_ref().map(|n| &n.region),
        }
    }

    /// The sample as it reads back: paths rounded to the stored fixed point.
    pub fn quantized(mut self) -> Self {
        let s = PATH_SCALE as f64;
        for path in &mut self.paths {
            for p in path.iter_mut() {
                *p = Point::new(quantize(p.x) as f64 / s, quantize(p.y) as f64 / s);
            }
        }
        self
    }

    /// Protobuf bytes (the `/lodestar/sample` message).
    pub fn encode(&self) -> Vec<u8> {
        let to_point = |p: Point| proto::Point2 { x: p.x, y: p.y };
        proto::Sample {
            dataset_id: self.dataset_id.clone(),
            shard_index: self.shard_index,
            map_index: self.map_index,
            task_index: self.task_index,
            ordinal: self.ordinal,
            map_family: self.map_family.clone(),
            map_width: self.grid.width(),
            map_height: self.grid.height(),
            occupancy: pack_bits(self.grid.cells().iter().copied()),
            start: Some(to_point(self.start)),
            goal: Some(to_point(self.goal)),
            path_scale: PATH_SCALE,
            paths: self.paths.iter().map(|p| encode_polyline(p)).collect(),
            runs_attempted: self.runs_attempted,
            runs_failed: self.runs_failed,
            region_size: self.region.size(),
            region: pack_bits(self.region.bits().iter().copied()),
            params: Some(proto::GenerationParams {
                step: self.params.step,
                goal_bias: self.params.goal_bias,
                goal_radius: self.params.goal_radius,
                runs: self.params.runs,
                max_iterations: self.params.max_iterations,
                line_width: self.params.line_width,
            }),
            near_optimal_region: self
                .near_optimal
                .as_ref()
                .map_or_else(Vec::new, |n| pack_bits(n.region.bits().iter().copied())),
            near_optimal_delta: self.near_optimal.as_ref().map_or(0.0, |n| n.delta),
            near_optimal_cost: self.near_optimal.as_ref().map_or(0.0, |n| n.cost),
            car: self.car.as_ref().map(|c| proto::CarRobot {
                length: c.robot.length,
                width: c.robot.width,
                reference: c.robot.reference.clone(),
                turning_radius: c.robot.turning_radius,
                motion: c.robot.motion.clone(),
            }),
            start_heading: self.car.as_ref().map_or(0.0, |c| c.start_heading),
            goal_heading: self.car.as_ref().map_or(0.0, |c| c.goal_heading),
        }
        .encode_to_vec()
    }

    /// Decodes and validates protobuf bytes; sizes are bounded before anything is allocated.
    pub fn decode(bytes: &[u8]) -> Result<Self, SampleError> {
        Self::decode_within(bytes, MAX_MAP_SIDE)
    }

    /// [`Sample::decode`] with maps at most `max_side` a side (a shard's `dataset.map_size`):
    /// a zero-filled 8192² occupancy compresses to almost nothing but decodes to 67 MB.
    pub fn decode_within(bytes: &[u8], max_side: u32) -> Result<Self, SampleError> {
        let m = proto::Sample::decode(bytes)?;
        let field = |field: &'static str, message: String| SampleError::Field { field, message };
        let max_side = max_side.min(MAX_MAP_SIDE);
        if m.map_width == 0 || m.map_height == 0 || m.map_width > max_side || m.map_height > max_side {
            return Err(field("map_width", format!("{}×{} is outside 1..={max_side}", m.map_width, m.map_height)));
        }
        let cells = m.map_width as usize * m.map_height as usize;
        if m.occupancy.len() != cells.div_ceil(8) {
            return Err(field("occupancy", format!("{} bytes, expected {}", m.occupancy.len(), cells.div_ceil(8))));
        }
        if m.region_size == 0 || m.region_size > MAX_REGION_SIDE {
            return Err(field("region_size", format!("{} is outside 1..={MAX_REGION_SIDE}", m.region_size)));
        }
        let rcells = (m.region_size * m.region_size) as usize;
        if m.region.len() != rcells.div_ceil(8) {
            return Err(field("region", format!("{} bytes, expected {}", m.region.len(), rcells.div_ceil(8))));
        }
        if m.path_scale != PATH_SCALE {
            return Err(field("path_scale", format!("{} (this reader knows {PATH_SCALE})", m.path_scale)));
        }
        let point = |p: Option<proto::Point2>, name: &'static str| {
            p.map(|p| Point::new(p.x, p.y)).ok_or_else(|| field(name, "missing".into()))
        };
        let params = m.params.ok_or_else(|| field("params", "missing".into()))?;
        let grid = Grid::from_cells(m.map_width, m.map_height, unpack_bits(&m.occupancy, cells)).expect("sized above");
        let region = RegionMask::from_bits(m.region_size, unpack_bits(&m.region, rcells)).expect("sized above");
        let near_optimal = if m.near_optimal_region.is_empty() {
            None
        } else {
            if m.near_optimal_region.len() != rcells.div_ceil(8) {
                let (found, expected) = (m.near_optimal_region.len(), rcells.div_ceil(8));
                return Err(field("near_optimal_region", format!("{found} bytes, expected {expected}")));
            }
            if !(m.near_optimal_delta > 0.0 && m.near_optimal_delta <= 10.0) {
                return Err(field("near_optimal_delta", format!("{} is outside (0, 10]", m.near_optimal_delta)));
            }
            if !(m.near_optimal_cost.is_finite() && m.near_optimal_cost >= 0.0) {
                return Err(field("near_optimal_cost", format!("{} is not a finite cost", m.near_optimal_cost)));
            }
            let bits = unpack_bits(&m.near_optimal_region, rcells);
            Some(NearOptimalRegion {
                region: RegionMask::from_bits(m.region_size, bits).expect("sized above"),
                delta: m.near_optimal_delta,
                cost: m.near_optimal_cost,
            })
        };
        let car = match m.car {
            None => None,
            Some(robot) => {
                for (name, value) in [
                    ("car.length", robot.length),
                    ("car.width", robot.width),
                    ("car.turning_radius", robot.turning_radius),
                ] {
                    if !(value.is_finite() && value > 0.0 && value <= MAX_MAP_SIDE as f64) {
                        return Err(field(name, format!("{value} is not a positive number of cells")));
                    }
                }
                if !CAR_REFERENCES.contains(&robot.reference.as_str()) {
                    return Err(field(
                        "car.reference",
                        format!("{:?}, expected one of {CAR_REFERENCES:?}", robot.reference),
                    ));
                }
                if !CAR_MOTIONS.contains(&robot.motion.as_str()) {
                    return Err(field("car.motion", format!("{:?}, expected one of {CAR_MOTIONS:?}", robot.motion)));
                }
                for (name, value) in [("start_heading", m.start_heading), ("goal_heading", m.goal_heading)] {
                    if !(value.is_finite() && value.abs() <= std::f64::consts::PI + 1e-9) {
                        return Err(field(name, format!("{value} is not a heading in radians")));
                    }
                }
                Some(CarTask {
                    robot: CarRecord {
                        length: robot.length,
                        width: robot.width,
                        reference: robot.reference,
                        turning_radius: robot.turning_radius,
                        motion: robot.motion,
                    },
                    start_heading: m.start_heading,
                    goal_heading: m.goal_heading,
                })
            }
        };
        Ok(Self {
            dataset_id: m.dataset_id,
            shard_index: m.shard_index,
            map_index: m.map_index,
            task_index: m.task_index,
            ordinal: m.ordinal,
            map_family: m.map_family,
            grid,
            start: point(m.start, "start")?,
            goal: point(m.goal, "goal")?,
            paths: m.paths.iter().map(decode_polyline).collect::<Result<_, _>>()?,
            runs_attempted: m.runs_attempted,
            runs_failed: m.runs_failed,
            region,
            params: GenerationParams {
                step: params.step,
                goal_bias: params.goal_bias,
                goal_radius: params.goal_radius,
                runs: params.runs,
                max_iterations: params.max_iterations,
                line_width: params.line_width,
            },
            near_optimal,
            car,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point_sample() -> Sample {
        let mut region = RegionMask::empty(8);
        region.set(1, 2);
        Sample {
            dataset_id: "d".into(),
            shard_index: 0,
            map_index: 1,
            task_index: 2,
            ordinal: 3,
            map_family: "rooms".into(),
            grid: Grid::new(40, 40),
            start: Point::new(2.5, 3.5),
            goal: Point::new(30.25, 20.0),
            paths: vec![vec![Point::new(2.5, 3.5), Point::new(30.25, 20.0)]],
            runs_attempted: 1,
            runs_failed: 0,
            region,
            params: GenerationParams {
                step: 5.0,
                goal_bias: 0.05,
                goal_radius: 5.0,
                runs: 1,
                max_iterations: 10,
                line_width: 1,
            },
            near_optimal: None,
            car: None,
        }
    }

    fn car_task() -> CarTask {
        CarTask {
            robot: CarRecord {
                length: 4.0,
                width: 2.0,
                reference: "centre".into(),
                turning_radius: 8.0,
                motion: "reeds-shepp".into(),
            },
            start_heading: 0.5,
            goal_heading: -3.0,
        }
    }

    #[test]
    fn a_car_sample_round_trips_and_a_point_sample_keeps_its_bytes() {
        let point = point_sample();
        let car = Sample { car: Some(car_task()), ..point.clone() };
        assert_eq!(Sample::decode(&car.encode()).unwrap(), car);
        let decoded = Sample::decode(&point.encode()).unwrap();
        assert_eq!(decoded.car, None);
        // The car fields are new field numbers: a point sample encodes exactly as before them.
        let bytes = point.encode();
        let old = proto::Sample::decode(&bytes[..]).unwrap();
        assert!(old.car.is_none() && old.start_heading == 0.0 && old.goal_heading == 0.0);
        assert!(car.encode().len() > bytes.len());
    }

    #[test]
    fn a_bad_car_field_is_named() {
        let point = point_sample();
        type Spoil = fn(&mut CarTask);
        let cases: [(&str, Spoil); 5] = [
            ("car.length", |c| c.robot.length = -1.0),
            ("car.turning_radius", |c| c.robot.turning_radius = f64::NAN),
            ("car.reference", |c| c.robot.reference = "front".into()),
            ("car.motion", |c| c.robot.motion = "tank".into()),
            ("goal_heading", |c| c.goal_heading = f64::INFINITY),
        ];
        for (name, spoil) in cases {
            let mut task = car_task();
            spoil(&mut task);
            let bad = Sample { car: Some(task), ..point.clone() };
            match Sample::decode(&bad.encode()) {
                Err(SampleError::Field { field, .. }) => assert_eq!(field, name),
                other => panic!("{name}: {other:?}"),
            }
        }
    }
}

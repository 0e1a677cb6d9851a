//! The world lodestar plans in: occupancy grids, the seeded map families, map import and export
//! (PNG, MovingAI `.map`, ROS map_server PGM+YAML), start/goal task sampling, and rasterising
//! maps, points and regions into the model's 64×64 images.
//!
//! This crate owns geometry and pictures of the world. It must not plan paths and must not know
//! about shard files or models.

pub mod error_kind;
pub mod families;
pub mod geometry;
pub mod grid;
pub mod io;
pub mod picture;
pub mod raster;
pub mod repair;
pub mod rng;
pub mod tasks;

pub use error_kind::{Classify, ErrorKind};
pub use families::{FamilyMix, MapFamily};
pub use geometry::{Point, Pose, normalize_angle};
pub use grid::{Components, DEFAULT_SIZE, Grid};
pub use io::{
    MapError, PngImport, ResizeRule, RosMapSpec, atomic_write, decode_png_map, decode_region_png, load_map,
    load_region_png, parse_movingai, parse_ros_yaml, resize, save_png, save_region_png,
};
pub use picture::Canvas;
pub use raster::{MODEL_SIZE, ModelImage, RegionMask};
pub use repair::{Repair, connect_region};
pub use tasks::{Task, TaskError, TaskOptions, sample_tasks};

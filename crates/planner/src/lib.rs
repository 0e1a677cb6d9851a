//! Planning on occupancy grids: exact segment collision checking, a nearest-neighbour index,
//! RRT, RRT*, Informed RRT* and their heuristic forms (sampling a region with probability
//! 1 − μ, widened while the cost stalls; a region may arrive mid-run), per-run statistics,
//! the exact optimum of a task (visibility graph, its work counted and capped), one point query
//! whichever planner answers it ([`plan_point`]), and the ground truth of a task (the union of
//! many RRT paths).
//!
//! For a car-like robot ([`car`]): Dubins and Reeds–Shepp steering, footprint checking along
//! curves, Hybrid A* and RRT* / Informed RRT* in SE(2).
//!
//! This crate owns planning. It must not know about GANs, models or shard files.

pub mod car;
pub mod collision;
pub mod ground_truth;
pub mod near_optimal;
pub mod nn;
pub mod optimal;
pub mod query;
pub mod rrt;
pub mod sampling;

pub use collision::CollisionChecker;
pub use ground_truth::{GroundTruth, GroundTruthOptions, ground_truth, ground_truth_tasks, shortcut_cost};
pub use near_optimal::{
    NearOptimalBand, distance_field, near_optimal_band, near_optimal_band_within, near_optimal_bands,
};
pub use nn::BucketIndex;
pub use optimal::{OPTIMUM_WORK, Optimum, OptimumTooCostly, QUERY_WORK, optimal_path, optimal_path_within};
pub use query::{PointPlan, PointPlanner, PointQuery, plan_point};
pub use rrt::{
    Arrival, Improvement, PlanResult, RrtOptions, RrtStarOptions, RrtStarRun, RrtWorkspace, STALL_MIN_ITERATIONS,
    Sampler, kf_gamma, rrt, rrt_in, rrt_star, stalled_uniform_share,
};
pub use sampling::{Ellipse, RegionCells, default_range};

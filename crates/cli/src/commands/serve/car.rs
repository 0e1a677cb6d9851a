//! A car's query to `lodestar serve`: the request's `robot` and `[x, y, θ]` poses, answered by
//! `lodestar_planner::car::plan_car` as `lodestar plan --robot car` answers it, with a served
//! model's region (its prediction counted in the query's clock and budget).

use super::{PlanRequest, Refusal, Service, bad, check_budget, served};
use axum::http::StatusCode;
use lodestar_gan::RegionPredictor;
use lodestar_planner::RegionCells;
use lodestar_planner::car::{
    Car, CarPlanner, CarQuery, CarRrtOptions, CarSampler, FootprintChecker, HybridAStarOptions, MOTION_RESOLUTION,
    REGION_GROW, SearchArea, plan_car,
};
use lodestar_world::Pose;
use lodestar_world::rng::stream;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;

/// A car request whose every field was checked, with the footprint checker of its map.
pub(super) struct CarChecked {
    map: String,
    model_name: Option<String>,
    model: Option<Arc<RegionPredictor>>,
    planner: CarPlanner,
    car: Car,
    checker: FootprintChecker,
    start: Pose,
    goal: Pose,
    time: f64,
    seed: u64,
    target_cost: Option<f64>,
    mu: f64,
}

impl CarChecked {
    pub(super) fn of(s: &Service, r: PlanRequest, car: Car) -> Result<Self, Refusal> {
        let (map, model) = served(s, &r)?;
        let planner = match &r.planner {
            None => CarPlanner::HybridInformed,
            Some(name) => CarPlanner::from_name(name).ok_or_else(|| {
                let names: Vec<&str> = CarPlanner::ALL.iter().map(|p| p.name()).collect();
                bad(format!("`planner`: {name:?} is not a car planner ({})", names.join(", ")))
            })?,
        };
        let checker = FootprintChecker::new(&map.grid, car, MOTION_RESOLUTION)
            .map_err(|e| bad(format!("`robot`: {e} (map {:?})", r.map)))?;
        let pose = |field: &str, v: &[f64]| -> Result<Pose, Refusal> {
            let [x, y, theta] = *v else {
                return Err(bad(format!("`{field}`: a car takes [x, y, θ] (θ in radians), got {} numbers", v.len())));
            };
            if !v.iter().all(|c| c.is_finite()) {
                return Err(bad(format!("`{field}`: [{x}, {y}, {theta}] is not three finite numbers")));
            }
            let p = Pose::new(x, y, theta);
            if !checker.pose_free_grown(p) {
                return Err(Refusal(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    format!(
                        "`{field}`: the {}×{} footprint at [{x}, {y}, {theta}] touches an obstacle of {:?} or leaves it",
                        car.length, car.width, r.map
                    ),
                ));
            }
            Ok(p)
        };
        let (start, goal) = (pose("start", &r.start)?, pose("goal", &r.goal)?);
        check_budget(s, &r)?;
        Ok(Self {
            map: r.map,
            model_name: r.model,
            model,
            planner,
            car,
            checker,
            start,
            goal,
            time: r.time,
            seed: r.seed,
            target_cost: r.target_cost,
            mu: r.mu,
        })
    }

    /// Predicts the region first when a model is named (so its time counts against the
    /// budget), then plans.
    pub(super) fn plan(self, s: &Service) -> serde_json::Value {
        let grid = &s.maps[&self.map].grid;
        let clock = Instant::now();
        let (s_pt, g_pt) = (self.start.point(), self.goal.point());
        let region = self.model.as_ref().and_then(|model| {
            match model.predict_poses(&[(grid, self.start, self.goal)], self.seed) {
                Ok(mut r) => Some(r.remove(0).cells),
                Err(e) => {
                    tracing::warn!("the prediction failed; the query was planned without a region: {e}");
                    None
                }
            }
        });
        let predict_seconds = region.as_ref().map(|_| clock.elapsed().as_secs_f64());
        if predict_seconds.is_some() {
            s.metrics.predictions.fetch_add(1, Ordering::Relaxed);
        }
        let guide = region.map(|cells| {
            let area = SearchArea::grown(&cells, grid.width(), grid.height(), REGION_GROW, s_pt, g_pt);
            (RegionCells::new(cells, grid.width(), s_pt, g_pt), area)
        });
        let sampler =
            guide.as_ref().map_or(CarSampler::Uniform, |(cells, _)| CarSampler::Region { region: cells, mu: self.mu });
        let query = CarQuery {
            start: self.start,
            goal: self.goal,
            planner: self.planner,
            budget: self.time,
            hybrid: HybridAStarOptions::default(),
            rrt: CarRrtOptions { stop_at_cost: self.target_cost, ..CarRrtOptions::default() },
            sampler,
            area: guide.as_ref().map(|(_, area)| area),
        };
        let r = plan_car(grid, &self.checker, &query, &mut stream(self.seed, &[]), clock);
        let poses =
            r.path.as_ref().map(|p| p.poses(MOTION_RESOLUTION).iter().map(|q| [q.x, q.y, q.theta]).collect::<Vec<_>>());
        serde_json::json!({
            "found": r.path.is_some(),
            "poses": poses,
            "poses_every_cells": MOTION_RESOLUTION,
            "cost": r.cost,
            "reverses": r.path.as_ref().map(|p| p.reverses()),
            "planner": self.planner.name(),
            "robot": self.car,
            "model": self.model_name,
            "predict_seconds": predict_seconds,
            // The planner's own time, as a point query reports it; `total_seconds` has the rest.
            "plan_seconds": r.seconds - predict_seconds.unwrap_or(0.0),
            "iterations": r.iterations,
            "nodes": r.nodes,
        })
    }
}

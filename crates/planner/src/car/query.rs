//! One car query, whichever planner answers it: the entry point `lodestar plan --robot car` and
//! the car benchmark share, so the two cannot diverge.

use super::CarPlanResult;
use super::footprint::FootprintChecker;
use super::hybrid::{
    AnytimeHybrid, GoalDistance, HybridAStarOptions, SearchArea, anytime_hybrid_a_star, hybrid_a_star_within,
};
use super::rrt::{CarRrtOptions, CarRrtRun, CarSampler, car_rrt_star_timed};
use lodestar_world::{Grid, Pose};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The car planners, named as `lodestar plan --planner` names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CarPlanner {
    /// Hybrid A* at the options' weight, then shortcut: one path.
    HybridAStar,
    /// Hybrid A* at weights 1.5, 1.2 and 1 within the budget, the best path kept.
    HybridAnytime,
    /// Anytime Hybrid A*'s path seeding Informed RRT* for the rest of the budget (the strongest).
    HybridInformed,
    /// RRT* in SE(2).
    RrtStar,
    /// Informed RRT* in SE(2).
    InformedRrtStar,
}

impl CarPlanner {
    pub const ALL: [CarPlanner; 5] =
        [Self::HybridAStar, Self::HybridAnytime, Self::HybridInformed, Self::RrtStar, Self::InformedRrtStar];

    pub fn name(self) -> &'static str {
        match self {
            Self::HybridAStar => "hybrid-a-star",
            Self::HybridAnytime => "hybrid-anytime",
            Self::HybridInformed => "hybrid-informed",
            Self::RrtStar => "rrt-star",
            Self::InformedRrtStar => "informed-rrt-star",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }
}

/// Start, goal and how to plan. `hybrid.time_limit` and `rrt.time_limit` are overridden by
/// `budget`, which counts from `clock`.
#[derive(Debug, Clone, Copy)]
pub struct CarQuery<'a> {
    pub start: Pose,
    pub goal: Pose,
    pub planner: CarPlanner,
    pub budget: f64,
    pub hybrid: HybridAStarOptions,
    pub rrt: CarRrtOptions,
    /// Where the RRT* planners draw (x, y) from.
    pub sampler: CarSampler<'a>,
    /// Where Hybrid A* searches first (a grown region); the whole map when it misses the way.
    pub area: Option<&'a SearchArea>,
}

/// Answers one car query on `grid`; every time in the result counts from `clock`.
pub fn plan_car(
    grid: &Grid,
    checker: &FootprintChecker,
    q: &CarQuery<'_>,
    rng: &mut impl Rng,
    clock: Instant,
) -> CarPlanResult {
    let hybrid = HybridAStarOptions { time_limit: Some(q.budget), ..q.hybrid };
    let rrt = CarRrtOptions { time_limit: Some(q.budget), ..q.rrt };
    let anytime =
        || anytime_hybrid_a_star(grid, checker, &AnytimeHybrid::new(q.start, q.goal, hybrid).area(q.area), clock);
    let rrt_star = |opts: &CarRrtOptions, seed, rng: &mut _| {
        car_rrt_star_timed(checker, &CarRrtRun::new(q.start, q.goal, *opts).sampler(q.sampler).seed(seed), rng, clock)
    };
    match q.planner {
        CarPlanner::HybridAStar => {
            let goal_distance = GoalDistance::for_car(grid, checker, q.goal.point());
            let search = |area| hybrid_a_star_within(checker, &goal_distance, q.start, q.goal, &hybrid, clock, area);
            let confined = search(q.area);
            if q.area.is_some() && !confined.solved() {
                let mut whole = search(None);
                whole.iterations += confined.iterations;
                whole.nodes += confined.nodes;
                whole
            } else {
                confined
            }
        }
        CarPlanner::HybridAnytime => anytime(),
        CarPlanner::HybridInformed => {
            let seed = anytime();
            let mut r = rrt_star(&rrt, seed.path.as_ref(), rng);
            // The seed's own improvements (its searches and shortcuts) came first.
            let mut history = seed.history.clone();
            for i in &r.history {
                if history.last().is_none_or(|l| i.cost < l.cost - 1e-9) {
                    history.push(*i);
                }
            }
            r.history = history;
            r.iterations += seed.iterations;
            r
        }
        CarPlanner::RrtStar => rrt_star(&CarRrtOptions { informed: false, ..rrt }, None, rng),
        CarPlanner::InformedRrtStar => rrt_star(&CarRrtOptions { informed: true, ..rrt }, None, rng),
    }
}

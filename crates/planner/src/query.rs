//! One point-robot query, whichever planner answers it: the entry point `lodestar plan`, the
//! planning service and the evaluator's exact baseline share, so they cannot diverge.

use crate::collision::CollisionChecker;
use crate::optimal::optimal_path_within;
use crate::rrt::{Improvement, PlanResult, RrtOptions, RrtStarOptions, RrtStarRun, Sampler, rrt, rrt_star};
use lodestar_world::Point;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The point planners, named as `lodestar plan --planner` names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PointPlanner {
    /// The exact shortest path (visibility graph + A*) within the query's work budget; Informed
    /// RRT* when the map needs more.
    Exact,
    /// RRT: the first path found.
    Rrt,
    /// RRT*, uniform samples.
    RrtStar,
    /// Informed RRT*.
    InformedRrtStar,
    /// RRT* sampling the region with probability 1 − μ (the paper's planner).
    HeuristicRrtStar,
    /// Informed RRT* sampling the region's cells inside the ellipse with probability 1 − μ.
    HeuristicInformedRrtStar,
}

impl PointPlanner {
    pub const ALL: [PointPlanner; 6] = [
        Self::Exact,
        Self::Rrt,
        Self::RrtStar,
        Self::InformedRrtStar,
        Self::HeuristicRrtStar,
        Self::HeuristicInformedRrtStar,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Exact => "exact",
            Self::Rrt => "rrt",
            Self::RrtStar => "rrt-star",
            Self::InformedRrtStar => "informed-rrt-star",
            Self::HeuristicRrtStar => "heuristic-rrt-star",
            Self::HeuristicInformedRrtStar => "heuristic-informed-rrt-star",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Samples a region (and so needs one).
    pub fn heuristic(self) -> bool {
        matches!(self, Self::HeuristicRrtStar | Self::HeuristicInformedRrtStar)
    }

    /// Samples the ellipse of the best path once it has one (the exact planner's fallback too).
    pub fn informed(self) -> bool {
        matches!(self, Self::Exact | Self::InformedRrtStar | Self::HeuristicInformedRrtStar)
    }
}

/// Start, goal and how to plan. `star.informed` is set from the planner.
#[derive(Debug, Clone, Copy)]
pub struct PointQuery<'a> {
    pub start: Point,
    pub goal: Point,
    pub planner: PointPlanner,
    pub opts: RrtOptions,
    pub star: RrtStarOptions,
    /// What the RRT* planners sample (a heuristic planner without a region samples uniformly).
    pub sampler: Sampler<'a>,
    /// The exact planner's budget in node pairs examined ([`crate::QUERY_WORK`] is ~20 ms).
    pub exact_work: u64,
    /// Keep the tree's edges (for pictures).
    pub keep_tree: bool,
}

/// What answered a query.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointPlan {
    pub result: PlanResult,
    /// The planner that produced `result` (Informed RRT* when the exact planner fell back).
    pub used: PointPlanner,
    /// Why the exact planner handed the query on.
    pub fell_back: Option<String>,
    /// The exact search's own time, when it ran.
    pub exact_seconds: Option<f64>,
}

/// Answers one query; the result's times count from the call (a fallback's include the exact
/// search before it).
pub fn plan_point(checker: &CollisionChecker, q: &PointQuery<'_>, rng: &mut impl Rng) -> PointPlan {
    let star = RrtStarOptions { informed: q.planner.informed(), ..q.star };
    let run =
        |sampler| RrtStarRun { start: q.start, goal: q.goal, opts: q.opts, star, sampler, keep_tree: q.keep_tree };
    let sampling = |planner: PointPlanner, rng: &mut _| match planner {
        PointPlanner::Rrt => rrt(checker, q.start, q.goal, &q.opts, q.keep_tree, rng),
        PointPlanner::HeuristicRrtStar | PointPlanner::HeuristicInformedRrtStar => {
            rrt_star(checker, &run(q.sampler), rng)
        }
        _ => rrt_star(checker, &run(Sampler::Uniform), rng),
    };
    if q.planner != PointPlanner::Exact {
        return PointPlan { result: sampling(q.planner, rng), used: q.planner, fell_back: None, exact_seconds: None };
    }
    let clock = Instant::now();
    let found = optimal_path_within(checker, q.start, q.goal, q.exact_work);
    let seconds = clock.elapsed().as_secs_f64();
    let why = match found {
        Ok(Some(o)) => {
            let nodes = o.path.len() as u32;
            let result = PlanResult {
                history: vec![Improvement { iteration: 0, nodes, seconds, cost: o.cost }],
                nodes,
                cost: Some(o.cost),
                path: Some(o.path),
                iterations: 0,
                seconds,
                tree: None,
                region_arrived: None,
            };
            return PointPlan { result, used: PointPlanner::Exact, fell_back: None, exact_seconds: Some(seconds) };
        }
        Ok(None) => "the visibility graph joins no path".to_owned(),
        Err(e) => format!("{e} (after {:.1} ms)", seconds * 1e3),
    };
    let mut result = sampling(PointPlanner::InformedRrtStar, rng);
    // The fallback's clock starts after the exact search: count that search in every time.
    result.seconds += seconds;
    for i in &mut result.history {
        i.seconds += seconds;
    }
    PointPlan { result, used: PointPlanner::InformedRrtStar, fell_back: Some(why), exact_seconds: Some(seconds) }
}

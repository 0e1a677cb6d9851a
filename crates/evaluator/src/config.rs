//! `[evaluation]` of the pipeline config.

use serde::{Deserialize, Serialize};

/// How checkpoints are scored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvaluationConfig {
    /// Seeds the task subsets, the noise and every planner run.
    pub seed: u64,
    /// At most this many tasks of an eval set are scored for connectivity and IoU.
    pub max_tasks: usize,
    /// Tasks of the RRT* comparison (a seeded subset).
    pub rrt_star_tasks: usize,
    /// Runs per task and method in the RRT* comparison (the paper: 50).
    pub runs: u32,
    /// Iteration cap of each RRT* run at the range (every run also stops at the tightest ε).
    pub rrt_star_iterations: u32,
    /// Iteration cap of the paper-setting runs (step 5). Its iterations cost less, so the default
    /// caps (5,000 at the range, 10,000 at step 5) give both about the same wall time here (~10 ms).
    #[serde(default = "default_paper_iterations")]
    pub paper_iterations: u32,
    /// Wall-clock cap of each RRT* run, in seconds (`None`: iterations only, so reruns give the
    /// same numbers; a run cut by this cap is a miss whose iteration count depends on the machine).
    #[serde(default)]
    pub rrt_star_seconds: Option<f64>,
    /// Edge length of the planners at the range (`None`: OMPL's rule, a fifth of the map's
    /// diagonal, 56.85 cells on 201×201). The paper-setting methods use `step`.
    #[serde(default)]
    pub range: Option<f64>,
    /// Iteration cap of the connectivity RRT.
    pub connectivity_iterations: u32,
    /// Share of uniform samples in heuristic RRT* (the paper's μ).
    pub mu: f64,
    /// Near-optimal means cost ≤ (1 + ε)·c*; each ε is reported.
    pub epsilons: Vec<f64>,
    /// The paper's RRT step: the connectivity RRT and the paper-setting RRT* methods.
    pub step: f64,
    pub goal_bias: f64,
    pub goal_radius: f64,
    /// Width in model pixels of the straight start–goal corridor (the floor baseline).
    pub corridor_width: u32,
    /// Tasks drawn per imported map (`--data-unseen MAPS_DIR`).
    pub tasks_per_map: u32,
    /// Least start–goal distance on imported maps, as a share of the map's diagonal.
    pub min_distance_share: f64,
    /// Example predictions drawn in `plots/predictions.png`.
    pub examples: usize,
    /// Shards of the held-out evaluation dataset `lodestar run` generates (its seed derived from
    /// dataset.seed).
    pub eval_shards: u32,
    /// A car evaluation's budget per planner run, in seconds, the prediction included.
    /// Left out of the serialised form at its default, as `car_runs` is, so a point
    /// evaluation's config (and its digest) keeps its bytes.
    #[serde(default = "default_car_budget", skip_serializing_if = "is_default_car_budget")]
    pub car_budget: f64,
    /// A car evaluation's runs per task and method (each runs the whole budget).
    #[serde(default = "default_car_runs", skip_serializing_if = "is_default_car_runs")]
    pub car_runs: u32,
}

impl Default for EvaluationConfig {
    fn default() -> Self {
        Self {
            seed: 17,
            max_tasks: 200,
            rrt_star_tasks: 20,
            runs: 50,
            rrt_star_iterations: 5_000,
            paper_iterations: default_paper_iterations(),
            rrt_star_seconds: None,
            range: None,
            connectivity_iterations: 20_000,
            mu: 0.1,
            epsilons: vec![0.05, 0.01],
            step: 5.0,
            goal_bias: 0.05,
            goal_radius: 5.0,
            corridor_width: 3,
            tasks_per_map: 5,
            min_distance_share: 0.25,
            examples: 6,
            eval_shards: 1,
            car_budget: default_car_budget(),
            car_runs: default_car_runs(),
        }
    }
}

fn default_car_budget() -> f64 {
    1.0
}

fn default_car_runs() -> u32 {
    3
}

fn is_default_car_budget(v: &f64) -> bool {
    *v == default_car_budget()
}

fn is_default_car_runs(v: &u32) -> bool {
    *v == default_car_runs()
}

fn default_paper_iterations() -> u32 {
    10_000
}

impl EvaluationConfig {
    /// The first key out of range: (key, value, what was expected).
    pub fn check(&self) -> Result<(), (&'static str, String, &'static str)> {
        let positive = |v: f64| v > 0.0 && v.is_finite();
        if !(1..=1_000_000).contains(&self.max_tasks) {
            return Err(("evaluation.max_tasks", self.max_tasks.to_string(), "1..=1000000"));
        }
        if self.rrt_star_tasks > 1_000_000 {
            return Err(("evaluation.rrt_star_tasks", self.rrt_star_tasks.to_string(), "0..=1000000"));
        }
        if self.runs == 0 || self.runs > 10_000 {
            return Err(("evaluation.runs", self.runs.to_string(), "1..=10000"));
        }
        for (key, v) in [
            ("evaluation.rrt_star_iterations", self.rrt_star_iterations),
            ("evaluation.paper_iterations", self.paper_iterations),
            ("evaluation.connectivity_iterations", self.connectivity_iterations),
        ] {
            if !(1..=10_000_000).contains(&v) {
                return Err((key, v.to_string(), "1..=10000000 iterations"));
            }
        }
        if let Some(r) = self.range
            && !(positive(r) && r <= 100_000.0)
        {
            return Err(("evaluation.range", r.to_string(), "a positive edge length in cells, at most 100000"));
        }
        if let Some(t) = self.rrt_star_seconds
            && !(positive(t) && t <= 3600.0)
        {
            return Err(("evaluation.rrt_star_seconds", t.to_string(), "positive seconds, at most 3600"));
        }
        if !(0.0..=1.0).contains(&self.mu) {
            return Err(("evaluation.mu", self.mu.to_string(), "a probability in [0, 1]"));
        }
        if self.epsilons.is_empty() || !self.epsilons.iter().all(|&e| positive(e)) {
            return Err(("evaluation.epsilons", format!("{:?}", self.epsilons), "one or more positive numbers"));
        }
        if !positive(self.step) || !positive(self.goal_radius) {
            return Err(("evaluation.step", self.step.to_string(), "positive step and goal_radius, in cells"));
        }
        if !(0.0..=1.0).contains(&self.goal_bias) {
            return Err(("evaluation.goal_bias", self.goal_bias.to_string(), "a probability in [0, 1]"));
        }
        if !(1..=32).contains(&self.corridor_width) {
            return Err(("evaluation.corridor_width", self.corridor_width.to_string(), "1..=32 pixels"));
        }
        if !(0.0..1.0).contains(&self.min_distance_share) {
            return Err(("evaluation.min_distance_share", self.min_distance_share.to_string(), "a share in [0, 1)"));
        }
        if self.examples > 64 {
            return Err(("evaluation.examples", self.examples.to_string(), "0..=64 rows"));
        }
        if !(1..=1_000).contains(&self.tasks_per_map) {
            return Err(("evaluation.tasks_per_map", self.tasks_per_map.to_string(), "1..=1000"));
        }
        if !(positive(self.car_budget) && self.car_budget <= 600.0) {
            return Err(("evaluation.car_budget", self.car_budget.to_string(), "positive seconds, at most 600"));
        }
        if !(1..=1_000).contains(&self.car_runs) {
            return Err(("evaluation.car_runs", self.car_runs.to_string(), "1..=1000"));
        }
        if !(1..=100_000).contains(&self.eval_shards) {
            return Err(("evaluation.eval_shards", self.eval_shards.to_string(), "1..=100000"));
        }
        Ok(())
    }

    /// The smallest ε: RRT* runs stop once within it.
    pub fn tightest_epsilon(&self) -> f64 {
        self.epsilons.iter().copied().fold(f64::INFINITY, f64::min)
    }
}

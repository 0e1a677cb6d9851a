//! Start/goal task sampling.

use crate::geometry::Point;
use crate::grid::Grid;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// One planning query on a map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Task {
    pub start: Point,
    pub goal: Point,
}

/// How tasks are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TaskOptions {
    /// Fewest tasks per map (the paper: 20).
    pub min_tasks: u32,
    /// Most tasks per map (the paper: 50).
    pub max_tasks: u32,
    /// Least straight-line distance between start and goal, in cells.
    pub min_distance: f64,
    /// Draws allowed per task before the map is given up on; bounds the work on a bad map.
    pub max_attempts_per_task: u32,
}

impl Default for TaskOptions {
    fn default() -> Self {
        Self { min_tasks: 20, max_tasks: 50, min_distance: 50.0, max_attempts_per_task: 1000 }
    }
}

/// Why a map did not yield its tasks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TaskError {
    #[error("map has no free cells")]
    NoFreeSpace,
    #[error(
        "found {found} of {wanted} tasks in {attempts} draws (start and goal free, at least {min_distance} cells apart, connected)"
    )]
    Exhausted { found: u32, wanted: u32, attempts: u64, min_distance: f64 },
    #[error("min_tasks {min} is greater than max_tasks {max}")]
    BadRange { min: u32, max: u32 },
}

/// Draws between `min_tasks` and `max_tasks` tasks: start and goal uniform over free space,
/// far enough apart, and joined by a continuous path. At most
/// `max_tasks × max_attempts_per_task` pairs are drawn, so a map with too little connected free
/// space fails with [`TaskError::Exhausted`] instead of spinning.
pub fn sample_tasks(grid: &Grid, opts: &TaskOptions, rng: &mut impl Rng) -> Result<Vec<Task>, TaskError> {
    if opts.min_tasks > opts.max_tasks {
        return Err(TaskError::BadRange { min: opts.min_tasks, max: opts.max_tasks });
    }
    let free: Vec<u32> = (0..grid.cells().len() as u32).filter(|&i| !grid.cells()[i as usize]).collect();
    if free.is_empty() {
        return Err(TaskError::NoFreeSpace);
    }
    let comps = grid.components();
    let wanted = rng.random_range(opts.min_tasks..=opts.max_tasks);
    let w = grid.width();
    let draw = |rng: &mut dyn rand::RngCore| {
        let i = free[rng.random_range(0..free.len())];
        Point::new((i % w) as f64 + rng.random::<f64>(), (i / w) as f64 + rng.random::<f64>())
    };
    let mut tasks = Vec::with_capacity(wanted as usize);
    let budget = wanted as u64 * opts.max_attempts_per_task as u64;
    let mut attempts = 0u64;
    while (tasks.len() as u32) < wanted {
        if attempts == budget {
            return Err(TaskError::Exhausted {
                found: tasks.len() as u32,
                wanted,
                attempts,
                min_distance: opts.min_distance,
            });
        }
        attempts += 1;
        let (start, goal) = (draw(rng), draw(rng));
        if start.distance(goal) >= opts.min_distance && comps.connected(start, goal) {
            tasks.push(Task { start, goal });
        }
    }
    Ok(tasks)
}

impl crate::Classify for TaskError {
    /// The map or the task settings cannot give the tasks asked for.
    fn kind(&self) -> crate::ErrorKind {
        crate::ErrorKind::BadInput
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::families::MapFamily;
    use crate::rng::stream;

    #[test]
    fn tasks_are_free_far_and_connected() {
        for family in MapFamily::ALL {
            let g = family.generate(201, 201, &mut stream(7, &[0]));
            let tasks = sample_tasks(&g, &TaskOptions::default(), &mut stream(7, &[1])).unwrap();
            assert!((20..=50).contains(&tasks.len()));
            let comps = g.components();
            for t in &tasks {
                assert!(g.is_free_point(t.start) && g.is_free_point(t.goal));
                assert!(t.start.distance(t.goal) >= 50.0);
                assert!(comps.connected(t.start, t.goal));
            }
        }
    }

    #[test]
    fn split_map_exhausts_instead_of_spinning() {
        let mut g = Grid::new(100, 100);
        g.fill_rect(0, 0, 100, 100, true);
        g.fill_rect(0, 0, 10, 10, false);
        let opts = TaskOptions { min_distance: 50.0, max_attempts_per_task: 10, ..TaskOptions::default() };
        assert!(matches!(sample_tasks(&g, &opts, &mut stream(1, &[])), Err(TaskError::Exhausted { .. })));
    }
}

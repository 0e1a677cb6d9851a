//! `lodestar maps sample`: draw a random map of a family with its tasks.

use anyhow::Context;
use clap::{Args, Subcommand};
use lodestar_world::picture::{BLUE, Canvas, GREY, RED};
use lodestar_world::rng::stream;
use lodestar_world::{MapFamily, TaskOptions, sample_tasks, save_png};
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum MapsCommand {
    /// Generate one map of a family and write a picture of it with its tasks.
    Sample(SampleArgs),
}

#[derive(Debug, Args)]
pub struct SampleArgs {
    /// Map family: rectangles, disks, corridors, rooms or clutter.
    #[arg(long)]
    family: MapFamily,
    /// Seed of the map's random stream.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Map side in cells.
    #[arg(long, default_value_t = lodestar_world::DEFAULT_SIZE)]
    size: u32,
    /// Picture of the map with its tasks (start red, goal blue, joined by a grey line).
    #[arg(long)]
    png: PathBuf,
    /// Also write the bare map (black obstacles on white), readable by `lodestar plan --map`.
    #[arg(long)]
    map_out: Option<PathBuf>,
    /// Write the tasks as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(cmd: MapsCommand) -> anyhow::Result<()> {
    let MapsCommand::Sample(a) = cmd;
    if !(16..=4096).contains(&a.size) {
        return Err(crate::exit::bad_input(format!("--size {} is outside 16..=4096", a.size)));
    }
    let grid = a.family.generate(a.size, a.size, &mut stream(a.seed, &[0]));
    let opts =
        TaskOptions { min_distance: TaskOptions::default().min_distance * a.size as f64 / 201.0, ..Default::default() };
    let tasks = sample_tasks(&grid, &opts, &mut stream(a.seed, &[1]))
        .with_context(|| format!("sampling tasks on {} map seed {}", a.family, a.seed))?;
    let mut canvas = Canvas::of_map(&grid, 804);
    for t in &tasks {
        canvas.line(t.start, t.goal, GREY, 1);
    }
    for t in &tasks {
        canvas.disc(t.start, 4.0, RED);
        canvas.disc(t.goal, 4.0, BLUE);
    }
    canvas.save(&a.png)?;
    if let Some(path) = &a.map_out {
        save_png(&grid, path)?;
    }
    if let Some(path) = &a.json {
        let doc = serde_json::json!({
            "family": a.family, "seed": a.seed, "width": a.size, "height": a.size,
            "obstacle_fraction": grid.obstacle_fraction(), "tasks": tasks,
        });
        lodestar_world::atomic_write(path, serde_json::to_string_pretty(&doc)?.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    println!(
        "{} map, seed {}, {}×{}, {:.1}% obstacles, {} tasks → {}",
        a.family,
        a.seed,
        a.size,
        a.size,
        100.0 * grid.obstacle_fraction(),
        tasks.len(),
        a.png.display()
    );
    Ok(())
}

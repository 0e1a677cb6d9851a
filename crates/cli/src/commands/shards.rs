//! `lodestar shards inspect|verify|export|index`: look into datasets and check them.

use crate::exit::{VerifyFailed, bad_input};
use anyhow::Context;
use clap::{Args, Subcommand};
use lodestar_generate::{Dest, redact};
use lodestar_shards::{Manifest, ShardReader, list_shards, verify_store};
use lodestar_world::picture::{Canvas, GREEN, ORANGE};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, Subcommand)]
pub enum ShardsCommand {
    /// Counts, families, sizes and config of a dataset folder or one shard.
    Inspect {
        /// A dataset folder or one shard file.
        path: PathBuf,
    },
    /// Check every shard (footer, chunk CRCs, sample count, size, hash, config) against the
    /// manifest; one line per bad shard, exit code 4 if any. DIR may be an object-store URL.
    Verify {
        /// The dataset folder or object-store URL.
        dir: String,
    },
    /// Draw one sample: map, region, every path, start and goal.
    Export(ExportArgs),
    /// Build or refresh manifest.json from the committed shards (e.g. after many machines wrote
    /// them). DIR may be an object-store URL.
    Index {
        /// The dataset folder or object-store URL.
        dir: String,
    },
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The shard file.
    file: PathBuf,
    /// Sample ordinal within the shard.
    #[arg(long)]
    sample: u64,
    /// Where to write the picture.
    #[arg(long)]
    png: PathBuf,
}

pub fn run(cmd: ShardsCommand) -> anyhow::Result<()> {
    match cmd {
        ShardsCommand::Inspect { path } => inspect(&path),
        ShardsCommand::Verify { dir } => verify(&dir),
        ShardsCommand::Export(a) => export(&a),
        ShardsCommand::Index { dir } => {
            let dest = Dest::parse(&dir).map_err(|e| bad_input(e.to_string()))?;
            let manifest = Manifest::build_in(dest.store())?;
            // The manifest job runs after every worker: what killed workers left can go.
            if let Some(local) = dest.local() {
                lodestar_generate::pool::remove_stale_temp_files(local);
            }
            let path = manifest.write_to(dest.store())?;
            println!(
                "{}: {} shards, {} samples, config {}",
                path, manifest.num_shards, manifest.total_samples, &manifest.config_hash
            );
            Ok(())
        }
    }
}

fn inspect(path: &Path) -> anyhow::Result<()> {
    let files: Vec<PathBuf> = if path.is_dir() {
        match Manifest::load(path) {
            Ok(m) => {
                println!("dataset {} (seed {}), config {}", m.dataset_id, m.dataset_seed, m.config_hash);
                println!("config: {}", serde_json::to_string(&m.config)?);
            }
            Err(e) => println!("no valid manifest ({e})"),
        }
        list_shards(path)?.into_values().collect()
    } else {
        vec![path.to_owned()]
    };
    let (mut samples, mut bytes, mut maps, mut paths, mut failed) = (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut families: BTreeMap<String, u64> = BTreeMap::new();
    for file in &files {
        let r = ShardReader::open(file)?;
        let stats = r.verify()?;
        println!(
            "{}: {} samples, {} maps, {} chunks, {} bytes ({:.0} B/sample), shard {} of {}",
            file.display(),
            stats.samples,
            stats.maps,
            stats.chunks,
            r.bytes().len(),
            r.bytes().len() as f64 / stats.samples.max(1) as f64,
            r.meta().shard_index,
            r.meta().num_shards
        );
        samples += stats.samples;
        bytes += r.bytes().len() as u64;
        maps += stats.maps;
        paths += stats.paths;
        failed += stats.runs_failed;
        for (f, n) in stats.families {
            *families.entry(f).or_default() += n;
        }
        if files.len() == 1 {
            println!("config: {}", r.meta().config_json);
        }
    }
    println!(
        "total: {} shards, {samples} samples, {maps} maps, {bytes} bytes ({:.0} B/sample), {paths} paths, {failed} failed runs",
        files.len(),
        bytes as f64 / samples.max(1) as f64
    );
    let fams: Vec<String> = families.iter().map(|(f, n)| format!("{f} {n}")).collect();
    println!("families: {}", fams.join(", "));
    Ok(())
}

fn verify(dir: &str) -> anyhow::Result<()> {
    let dest = Dest::parse(dir).map_err(|e| bad_input(e.to_string()))?;
    let report = verify_store(dest.store());
    for p in &report.problems {
        println!("dataset: {p}");
    }
    for s in report.bad_shards() {
        println!("BAD {}: {}", s.file, s.problems.join("; "));
    }
    let good = report.shards.iter().filter(|s| s.problems.is_empty()).count();
    let samples: u64 = report.shards.iter().filter_map(|s| s.stats.as_ref()).map(|s| s.samples).sum();
    println!("{good} of {} shards good, {samples} samples checked", report.shards.len());
    if report.ok() {
        Ok(())
    } else {
        let bad = report.bad_shards().count();
        Err(VerifyFailed(format!("{}: {bad} bad shards, {} dataset problems", redact(dir), report.problems.len()))
            .into())
    }
}

fn export(a: &ExportArgs) -> anyhow::Result<()> {
    let r = ShardReader::open(&a.file)?;
    let s = r.get(a.sample)?;
    let mut canvas = Canvas::of_map(&s.grid, 804);
    canvas.region(&s.region, GREEN);
    for p in &s.paths {
        canvas.polyline(p, ORANGE, 1);
    }
    canvas.start_goal(s.start, s.goal);
    canvas.save(&a.png).with_context(|| format!("writing {}", a.png.display()))?;
    println!(
        "{} sample {}: {} map {} task {}, {} paths ({} of {} runs failed), region {} cells → {}",
        a.file.display(),
        s.ordinal,
        s.map_family,
        s.map_index,
        s.task_index,
        s.paths.len(),
        s.runs_failed,
        s.runs_attempted,
        s.region.count(),
        a.png.display()
    );
    Ok(())
}

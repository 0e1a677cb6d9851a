//! `lodestar shards inspect|verify|export|index`: look into datasets and check them.

use crate::exit::{bad_input, verify_failed};
use anyhow::Context;
use clap::{Args, Subcommand};
use lodestar_shards::{Manifest, ShardReader, list_shards, shard_names, verify_store};
use lodestar_store::{Dest, is_url, redact};
use lodestar_world::picture::{Canvas, GREEN, ORANGE};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, Subcommand)]
pub enum ShardsCommand {
    /// Counts, families, sizes and config of a dataset folder or one shard.
    Inspect {
        /// A dataset folder or one shard file, or the object-store URL of either.
        path: String,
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
    /// The shard file, or its object-store URL.
    file: String,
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
            let dest = Dest::parse(&dir)?;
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

/// Opens one shard: a local file, or an object (`s3://bucket/data/shard-00000.mcap`).
fn open_shard(location: &str) -> anyhow::Result<ShardReader> {
    if !is_url(location) {
        return Ok(ShardReader::open(Path::new(location))?);
    }
    let (parent, name) = location
        .rsplit_once('/')
        .filter(|(_, name)| !name.is_empty())
        .ok_or_else(|| bad_input(format!("{}: expected the URL of a shard object", redact(location))))?;
    let dest = Dest::parse(parent)?;
    let store = dest.store();
    let bytes = store.read(name).with_context(|| store.locate(name))?;
    let bytes = bytes.ok_or_else(|| bad_input(format!("{}: no such object", store.locate(name))))?;
    Ok(ShardReader::from_bytes(store.locate(name), bytes)?)
}

/// Whether a location names one shard rather than a dataset folder.
fn is_shard(location: &str) -> bool {
    if is_url(location) {
        location.trim_end_matches('/').rsplit('/').next().is_some_and(|n| n.ends_with(".mcap"))
    } else {
        !Path::new(location).is_dir()
    }
}

fn print_manifest(manifest: Result<Manifest, lodestar_shards::ManifestError>) -> anyhow::Result<()> {
    match manifest {
        Ok(m) => {
            println!("dataset {} (seed {}), config {}", m.dataset_id, m.dataset_seed, m.config_hash);
            println!("config: {}", serde_json::to_string(&m.config)?);
        }
        Err(e) => println!("no valid manifest ({e})"),
    }
    Ok(())
}

fn inspect(path: &str) -> anyhow::Result<()> {
    let files: Vec<String> = if is_shard(path) {
        vec![path.to_owned()]
    } else if is_url(path) {
        let dest = Dest::parse(path)?;
        print_manifest(Manifest::load_from(dest.store()))?;
        let base = path.trim_end_matches('/');
        shard_names(dest.store())?.into_values().map(|n| format!("{base}/{n}")).collect()
    } else {
        print_manifest(Manifest::load(Path::new(path)))?;
        list_shards(Path::new(path))?.into_values().map(|p| p.display().to_string()).collect()
    };
    let (mut samples, mut bytes, mut maps, mut paths, mut failed) = (0u64, 0u64, 0u64, 0u64, 0u64);
    let mut families: BTreeMap<String, u64> = BTreeMap::new();
    for file in &files {
        let r = open_shard(file)?;
        let stats = r.verify()?;
        println!(
            "{}: {} samples, {} maps, {} chunks, {} bytes ({:.0} B/sample), shard {} of {}",
            r.name(),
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
    let dest = Dest::parse(dir)?;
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
        Err(verify_failed(format!("{}: {bad} bad shards, {} dataset problems", redact(dir), report.problems.len())))
    }
}

fn export(a: &ExportArgs) -> anyhow::Result<()> {
    let r = open_shard(&a.file)?;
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
        r.name(),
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

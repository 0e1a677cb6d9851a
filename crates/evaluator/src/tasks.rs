//! Evaluation sets: tasks from a dataset of shards (with their ground truth), or tasks drawn with
//! a fixed seed on a folder of imported maps (MovingAI `.map`, ROS `.yaml`, `.png`).

use crate::EvalError;
use lodestar_shards::{Dataset, DatasetStore};
use lodestar_world::rng::stream;
use lodestar_world::{Grid, PngImport, Point, RegionMask, TaskOptions, load_map, sample_tasks};
use rand::seq::SliceRandom;
use std::path::Path;
use std::sync::Arc;

/// One task to score.
#[derive(Debug, Clone)]
pub struct EvalTask {
    /// `shard-00003.mcap#12` or `maps/arena.map#2`.
    pub name: String,
    pub family: String,
    pub grid: Arc<Grid>,
    pub start: Point,
    pub goal: Point,
    /// The paper's ground-truth region (64×64, the RRT union), when the set has one.
    pub truth: Option<RegionMask>,
    /// The near-optimal band (64×64): the evaluator computes it with the checkpoint's δ.
    pub near_optimal: Option<RegionMask>,
    /// The imported map file it was drawn on (imported sets only).
    pub map: Option<String>,
}

/// A named set of tasks and the digest that identifies it.
#[derive(Debug, Clone)]
pub struct EvalSet {
    pub name: String,
    pub location: String,
    pub digest: String,
    pub tasks: Vec<EvalTask>,
}

/// Up to `max` tasks of a dataset (a seeded subset when it holds more), verified as read.
pub fn from_dataset(
    name: &str,
    store: Arc<dyn DatasetStore + Send + Sync>,
    max: usize,
    seed: u64,
) -> Result<EvalSet, EvalError> {
    let location = store.locate("");
    let dataset = Dataset::open(store)?;
    let ids = choose_samples(&dataset, max, seed);
    let mut tasks = Vec::with_capacity(ids.len());
    let mut current: Option<(usize, Vec<lodestar_shards::Sample>)> = None;
    let mut grids: std::collections::HashMap<(u32, u32), Arc<Grid>> = Default::default();
    for (shard, ordinal) in ids {
        if current.as_ref().map(|c| c.0) != Some(shard) {
            current = Some((shard, dataset.read_samples(shard)?));
        }
        // read_samples checked the shard holds as many samples as the manifest says.
        let s = &current.as_ref().expect("loaded").1[ordinal as usize];
        let grid = grids.entry((s.shard_index, s.map_index)).or_insert_with(|| Arc::new(s.grid.clone())).clone();
        tasks.push(EvalTask {
            name: format!("{}#{}", dataset.shards()[shard].entry.file, ordinal),
            family: s.map_family.clone(),
            grid,
            start: s.start,
            goal: s.goal,
            truth: Some(s.region.clone()),
            near_optimal: None,
            map: None,
        });
    }
    let digest = lodestar_shards::sha256_hex(format!("{}:{}:{max}", dataset.digest(), seed).as_bytes());
    Ok(EvalSet { name: name.into(), location, digest, tasks })
}

/// Up to `max` (shard, ordinal) pairs, sorted: a seeded shuffle of every sample while the
/// dataset is small enough to list (the choice every evaluation so far made), otherwise Floyd's
/// sampling of `max` distinct ones, so a dataset's declared size never decides the memory used.
pub(crate) fn choose_samples(dataset: &Dataset, max: usize, seed: u64) -> Vec<(usize, u64)> {
    const LISTED: u64 = 4_000_000;
    let shards = dataset.shards();
    let total: u64 = shards.iter().map(|s| s.entry.samples).sum();
    let mut rng = stream(seed, &[0x4556_414c, 0]);
    let mut ids: Vec<(usize, u64)> = if total <= LISTED {
        let mut all: Vec<(usize, u64)> =
            shards.iter().enumerate().flat_map(|(i, s)| (0..s.entry.samples).map(move |o| (i, o))).collect();
        all.shuffle(&mut rng);
        all.truncate(max);
        all
    } else {
        use rand::Rng;
        let want = (max as u64).min(total);
        let mut picked = std::collections::BTreeSet::new();
        for j in total - want..total {
            let t = rng.random_range(0..=j);
            if !picked.insert(t) {
                picked.insert(j);
            }
        }
        // Global sample numbers to (shard, ordinal), walking the shards once.
        let mut out = Vec::with_capacity(picked.len());
        let (mut shard, mut first) = (0usize, 0u64);
        for g in picked {
            while g >= first + shards[shard].entry.samples {
                first += shards[shard].entry.samples;
                shard += 1;
            }
            out.push((shard, g - first));
        }
        out
    };
    ids.sort();
    ids
}

/// Tasks drawn on every map of a folder (sorted by file name), `per_map` each, with a fixed seed.
/// The map files of a folder (`.map`, `.png`, `.yaml`), sorted; none is an error naming it.
pub(crate) fn map_files(dir: &Path) -> Result<Vec<std::path::PathBuf>, EvalError> {
    let io = |e: std::io::Error| EvalError::Io { path: dir.to_owned(), source: e };
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| matches!(p.extension().and_then(|e| e.to_str()), Some("map" | "png" | "yaml" | "yml")))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(EvalError::Input {
            path: dir.to_owned(),
            message: "no .map, .png or .yaml map in the folder".into(),
        });
    }
    Ok(files)
}

pub fn from_maps(
    name: &str,
    dir: &Path,
    per_map: u32,
    min_distance_share: f64,
    seed: u64,
) -> Result<EvalSet, EvalError> {
    let files = map_files(dir)?;
    let families = read_families(dir)?;
    let mut tasks = Vec::new();
    let mut digest_input = Vec::new();
    if let Some(listed) = &families {
        digest_input.extend(format!("{listed:?}").into_bytes());
    }
    for (i, path) in files.iter().enumerate() {
        let grid = load_map(path, PngImport::default())
            .map_err(|e| EvalError::Input { path: path.clone(), message: e.to_string() })?;
        digest_input.extend(std::fs::read(path).map_err(|e| EvalError::Io { path: path.clone(), source: e })?);
        let diagonal = ((grid.width() as f64).powi(2) + (grid.height() as f64).powi(2)).sqrt();
        let opts = TaskOptions {
            min_tasks: per_map,
            max_tasks: per_map,
            min_distance: diagonal * min_distance_share,
            max_attempts_per_task: 2000,
        };
        let drawn = sample_tasks(&grid, &opts, &mut stream(seed, &[0x4d41_5053, i as u64]))
            .map_err(|e| EvalError::Input { path: path.clone(), message: format!("cannot draw tasks: {e}") })?;
        let grid = Arc::new(grid);
        let file = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let family = match &families {
            Some(listed) => listed.get(&file).cloned().ok_or_else(|| EvalError::Input {
                path: dir.join(FAMILIES_FILE),
                message: format!("no family for {file}: every map of the folder needs an entry"),
            })?,
            None => family_of(&file),
        };
        for (k, t) in drawn.into_iter().enumerate() {
            tasks.push(EvalTask {
                name: format!("{file}#{k}"),
                family: format!("imported:{family}"),
                grid: grid.clone(),
                start: t.start,
                goal: t.goal,
                truth: None,
                near_optimal: None,
                map: Some(file.clone()),
            });
        }
    }
    let digest = lodestar_shards::sha256_hex(
        &[digest_input, format!(":{per_map}:{min_distance_share}:{seed}").into_bytes()].concat(),
    );
    Ok(EvalSet { name: name.into(), location: dir.display().to_string(), digest, tasks })
}

/// The file in a maps folder that names each map's family (`"file.map" = "family"` lines).
pub const FAMILIES_FILE: &str = "families.toml";

/// The family of a map file named `family_NN.ext` (`corridors_07.png` → `corridors`); any other
/// name is a family of its own (its stem).
pub fn family_of(file: &str) -> String {
    let stem = file.rsplit_once('.').map_or(file, |(s, _)| s);
    match stem.rsplit_once('_') {
        Some((family, n)) if !family.is_empty() && !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()) => {
            family.to_owned()
        }
        _ => stem.to_owned(),
    }
}

/// `families.toml` of a maps folder, if it has one: map file name → family.
fn read_families(dir: &Path) -> Result<Option<std::collections::BTreeMap<String, String>>, EvalError> {
    let path = dir.join(FAMILIES_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(EvalError::Io { path, source: e }),
    };
    if text.len() > 1 << 20 {
        return Err(EvalError::Input { path, message: "larger than 1 MiB".into() });
    }
    toml::from_str(&text).map(Some).map_err(|e| EvalError::Input {
        path,
        message: format!("expected lines of \"map file\" = \"family\": {}", e.message()),
    })
}

#[cfg(test)]
mod tests {
    use super::family_of;

    #[test]
    fn maps_named_family_nn_group_under_their_family() {
        assert_eq!(family_of("corridors_07.png"), "corridors");
        assert_eq!(family_of("big_rooms_12.map"), "big_rooms");
        assert_eq!(family_of("Archipelago.map"), "Archipelago");
        assert_eq!(family_of("room_a.map"), "room_a");
        assert_eq!(family_of("_3.map"), "_3");
    }
}

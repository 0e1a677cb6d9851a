//! Crops of real maps (`[dataset.crops]`): windows cut from maps lodestar imports (ROS
//! map_server YAML + PGM, MovingAI `.map`, PNG), drawn for a share of a dataset's map slots
//! beside the procedural families.
//!
//! A dataset's bytes depend on the source maps' contents, so the config is *sealed* when it is
//! read: the paths become absolute and `dataset.crops.digest` records the maps' names and cells.
//! The digest enters the dataset's hash (the paths do not, so hosts that mount the maps elsewhere
//! make the same bytes), and every worker checks the files it reads against it.

use crate::config::{CropsConfig, DatasetConfig};
use lodestar_world::{Grid, MapError, PngImport, ResizeRule, load_map, resize};
use rand::Rng;
use std::path::{Path, PathBuf};

/// A source map that cannot be cropped as configured; the message names the key and the file.
#[derive(Debug, thiserror::Error)]
pub enum CropError {
    #[error("dataset.crops.maps: {0}")]
    Map(#[from] MapError),
    #[error(
        "dataset.crops.maps: {path} is {width}×{height} cells; a crop needs {need}×{need} \
         (dataset.map_size {map_size} × dataset.crops.downsample {downsample})"
    )]
    TooSmall { path: String, width: u32, height: u32, need: u64, map_size: u32, downsample: u32 },
    #[error("dataset.crops.maps: {path}: {source}")]
    Path { path: String, source: std::io::Error },
    #[error(
        "dataset.crops.digest: the source maps read here hash to {found}, the config was sealed with \
         {expected}; the maps changed since, or this host holds other files. Restore them, or remove \
         the digest to seal the config anew (a new dataset)"
    )]
    Digest { expected: String, found: String },
}

/// The loaded source maps of `[dataset.crops]`, in the config's order.
#[derive(Debug, Clone)]
pub struct CropSources {
    maps: Vec<(String, Grid)>,
    map_size: u32,
    downsample: u32,
}

impl CropSources {
    /// Reads the maps of `d.crops` (relative paths from `base`) and checks each holds a window.
    pub fn load(d: &DatasetConfig, base: &Path) -> Result<Self, CropError> {
        let c = &d.crops;
        let need = d.map_size as u64 * c.downsample as u64;
        let mut maps = Vec::with_capacity(c.maps.len());
        for path in &c.maps {
            let path = base.join(path);
            let grid = load_map(&path, PngImport::default())?;
            if (grid.width() as u64) < need || (grid.height() as u64) < need {
                return Err(CropError::TooSmall {
                    path: path.display().to_string(),
                    width: grid.width(),
                    height: grid.height(),
                    need,
                    map_size: d.map_size,
                    downsample: c.downsample,
                });
            }
            maps.push((source_name(&path), grid));
        }
        Ok(Self { maps, map_size: d.map_size, downsample: c.downsample })
    }

    /// Reads the maps and checks them against the sealed digest (a worker's check).
    pub fn load_sealed(d: &DatasetConfig) -> Result<Self, CropError> {
        let sources = Self::load(d, Path::new("."))?;
        let found = sources.digest();
        if found != d.crops.digest {
            return Err(CropError::Digest { expected: d.crops.digest.clone(), found });
        }
        Ok(sources)
    }

    /// SHA-256 (hex) over each map's name, sides and cells (a bit each), in order.
    pub fn digest(&self) -> String {
        let mut bytes = Vec::new();
        for (name, grid) in &self.maps {
            bytes.extend((name.len() as u64).to_le_bytes());
            bytes.extend(name.as_bytes());
            bytes.extend(grid.width().to_le_bytes());
            bytes.extend(grid.height().to_le_bytes());
            bytes.extend(grid.cells().chunks(8).map(|c| c.iter().rev().fold(0u8, |b, &o| b << 1 | o as u8)));
        }
        lodestar_shards::sha256_hex(&bytes)
    }

    pub fn len(&self) -> usize {
        self.maps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.maps.is_empty()
    }

    /// The family name samples of source `i` carry: `crop:` and the file's stem.
    pub fn family(&self, i: usize) -> String {
        format!("crop:{}", self.maps[i].0)
    }

    /// A window of source `i` at an offset drawn from `rng`, downsampled to the map size
    /// (an obstacle wherever any of its source cells is one, so a path on it is valid on the source).
    pub fn window(&self, i: usize, rng: &mut impl Rng) -> Grid {
        let grid = &self.maps[i].1;
        let side = self.map_size * self.downsample;
        let x0 = rng.random_range(0..=grid.width() - side);
        let y0 = rng.random_range(0..=grid.height() - side);
        let window = grid.window(x0, y0, side, side);
        if self.downsample == 1 {
            window
        } else {
            resize(&window, self.map_size, self.map_size, ResizeRule::AnyObstacle)
        }
    }
}

/// Makes `d.crops`' paths absolute (relative ones from `base`, the config file's folder) and
/// fills in its digest, or checks the one given. A config without crops is left as it is.
pub fn seal(d: &mut DatasetConfig, base: &Path) -> Result<(), CropError> {
    if !d.crops.is_used() {
        return Ok(());
    }
    let sources = CropSources::load(d, base)?;
    let found = sources.digest();
    if !d.crops.digest.is_empty() && d.crops.digest != found {
        return Err(CropError::Digest { expected: d.crops.digest.clone(), found });
    }
    let mut absolute = Vec::with_capacity(d.crops.maps.len());
    for path in &d.crops.maps {
        let joined = base.join(path);
        let abs: PathBuf = std::path::absolute(&joined)
            .map_err(|source| CropError::Path { path: joined.display().to_string(), source })?;
        let Some(text) = abs.to_str() else {
            let source = std::io::Error::other("the path is not UTF-8");
            return Err(CropError::Path { path: abs.display().to_string(), source });
        };
        absolute.push(text.to_owned());
    }
    d.crops = CropsConfig { maps: absolute, digest: found, ..d.crops.clone() };
    Ok(())
}

/// A source's name: its file stem, or `map` for a name without one.
fn source_name(path: &Path) -> String {
    path.file_stem().and_then(|s| s.to_str()).unwrap_or("map").to_owned()
}

impl lodestar_world::Classify for CropError {
    /// The maps a config names, or their digest: the same on every retry.
    fn kind(&self) -> lodestar_world::ErrorKind {
        lodestar_world::ErrorKind::BadInput
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lodestar_world::rng::stream;

    fn movingai(dir: &Path, name: &str, width: u32, height: u32) -> String {
        let mut text = format!("type octile\nheight {height}\nwidth {width}\nmap\n");
        for y in 0..height {
            let row: String = (0..width).map(|x| if (x + 3 * y) % 11 == 0 { '@' } else { '.' }).collect();
            text.push_str(&row);
            text.push('\n');
        }
        std::fs::write(dir.join(name), text).unwrap();
        name.to_owned()
    }

    fn dataset(maps: Vec<String>, map_size: u32, downsample: u32) -> DatasetConfig {
        DatasetConfig {
            map_size,
            crops: CropsConfig { maps, downsample, ..CropsConfig::default() },
            ..DatasetConfig::default()
        }
    }

    #[test]
    fn sealing_makes_paths_absolute_and_records_the_maps_contents() {
        let dir = tempfile::tempdir().unwrap();
        let a = movingai(dir.path(), "hall.map", 80, 70);
        let mut d = dataset(vec![a.clone()], 64, 1);
        seal(&mut d, dir.path()).unwrap();
        assert!(Path::new(&d.crops.maps[0]).is_absolute());
        assert_eq!(d.crops.digest.len(), 64);
        let sources = CropSources::load_sealed(&d).unwrap();
        assert_eq!(sources.family(0), "crop:hall");
        // Sealing again (a worker reading the sealed spec) keeps the digest.
        let mut again = d.clone();
        seal(&mut again, Path::new("/elsewhere")).unwrap();
        assert_eq!(again, d);
        // A changed file is refused by the digest, naming the key.
        let text = std::fs::read_to_string(dir.path().join(&a)).unwrap().replacen("..", "@@", 1);
        std::fs::write(dir.path().join(&a), text).unwrap();
        let e = CropSources::load_sealed(&d).unwrap_err().to_string();
        assert!(e.starts_with("dataset.crops.digest") && e.contains(&d.crops.digest), "{e}");
        assert!(seal(&mut d.clone(), dir.path()).is_err());
    }

    #[test]
    fn a_map_too_small_for_a_window_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let a = movingai(dir.path(), "small.map", 100, 60);
        let e = seal(&mut dataset(vec![a], 32, 2), dir.path()).unwrap_err().to_string();
        assert!(e.contains("small.map is 100×60 cells") && e.contains("64×64"), "{e}");
        let e = seal(&mut dataset(vec!["absent.map".into()], 32, 1), dir.path()).unwrap_err().to_string();
        assert!(e.starts_with("dataset.crops.maps") && e.contains("absent.map"), "{e}");
    }

    #[test]
    fn a_window_is_a_crop_of_its_source_downsampled_conservatively() {
        let dir = tempfile::tempdir().unwrap();
        let a = movingai(dir.path(), "yard.map", 90, 75);
        let mut d = dataset(vec![a.clone()], 32, 2);
        seal(&mut d, dir.path()).unwrap();
        let sources = CropSources::load_sealed(&d).unwrap();
        let source = load_map(&dir.path().join(&a), PngImport::default()).unwrap();
        let w = sources.window(0, &mut stream(5, &[1]));
        assert_eq!((w.width(), w.height()), (32, 32));
        // The same stream gives the same window, and some offset reproduces it from the source.
        assert_eq!(w, sources.window(0, &mut stream(5, &[1])));
        let found = (0..=90 - 64).any(|x0| {
            (0..=75 - 64).any(|y0| resize(&source.window(x0, y0, 64, 64), 32, 32, ResizeRule::AnyObstacle) == w)
        });
        assert!(found);
    }
}

//! Map import (PNG, MovingAI `.map`, ROS map_server PGM+YAML), export (PNG) and resizing.

use crate::grid::Grid;
use image::{GrayImage, Luma};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Why a map could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a readable image: {source}")]
    Image { path: PathBuf, source: image::ImageError },
    #[error("{path}:{line}: {message}")]
    MovingAi { path: PathBuf, line: usize, message: String },
    #[error("{path}: field `{field}`: {message}")]
    RosYaml { path: PathBuf, field: String, message: String },
    #[error("{path}: unknown map format (expected .png, .map (MovingAI) or .yaml (ROS map_server))")]
    UnknownFormat { path: PathBuf },
    #[error("{path}: map has zero width or height")]
    Empty { path: PathBuf },
    #[error("{path}: {width}×{height} pixels is larger than the {max}×{max} {what} may be")]
    TooLarge { path: PathBuf, width: u32, height: u32, max: u32, what: &'static str },
}

/// The largest side of a map (PNG, ROS image or MovingAI `.map`), in cells.
pub const MAX_MAP_SIDE: u32 = 16_384;
/// The largest side of a region picture (regions are 64×64; any resolution up to this is read).
pub const MAX_REGION_SIDE: u32 = 4_096;

/// The largest image file read (a 16384² 8-bit PNG of noise is about 270 MB).
pub const MAX_IMAGE_FILE_BYTES: u64 = 512 << 20;

/// Reads an image file (at most [`MAX_IMAGE_FILE_BYTES`]) and decodes it with [`decode_bounded`].
fn open_bounded(path: &Path, max: u32, what: &'static str) -> Result<image::DynamicImage, MapError> {
    let io = |source| MapError::Io { path: path.to_owned(), source };
    let len = std::fs::metadata(path).map_err(io)?.len();
    if len > MAX_IMAGE_FILE_BYTES {
        return Err(io(std::io::Error::other(format!("{len} bytes; an image may be at most {MAX_IMAGE_FILE_BYTES}"))));
    }
    decode_bounded(&std::fs::read(path).map_err(io)?, path, max, what)
}

/// Decodes an image after checking its header's size against `max`, so no file can make the
/// decoder allocate more than a `max × max` picture. `path` names it in errors.
pub fn decode_bounded(
    bytes: &[u8],
    path: &Path,
    max: u32,
    what: &'static str,
) -> Result<image::DynamicImage, MapError> {
    let image_err = |source| MapError::Image { path: path.to_owned(), source };
    let reader = || {
        image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|source| MapError::Io { path: path.to_owned(), source })
    };
    let (width, height) = reader()?.into_dimensions().map_err(image_err)?;
    if width > max || height > max {
        return Err(MapError::TooLarge { path: path.to_owned(), width, height, max, what });
    }
    let mut reader = reader()?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(max);
    limits.max_image_height = Some(max);
    reader.limits(limits);
    reader.decode().map_err(image_err)
}

/// How to turn a grayscale PNG into obstacles.
#[derive(Debug, Clone, Copy)]
pub struct PngImport {
    /// Pixels with luma strictly below this are obstacles (0–255).
    pub threshold: u8,
}

impl Default for PngImport {
    fn default() -> Self {
        Self { threshold: 128 }
    }
}

/// Reads a map by its extension: `.png`, `.map` (MovingAI) or `.yaml`/`.yml` (ROS map_server).
pub fn load_map(path: &Path, png: PngImport) -> Result<Grid, MapError> {
    match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("png") => load_png(path, png),
        Some("map") => load_movingai(path),
        Some("yaml" | "yml") => load_ros(path),
        _ => Err(MapError::UnknownFormat { path: path.to_owned() }),
    }
}

/// A text map file's bytes, at most `max` of them (a `.map` of the largest side is about 270 MB).
fn read_to_string(path: &Path, max: u64) -> Result<String, MapError> {
    let io = |source| MapError::Io { path: path.to_owned(), source };
    let len = std::fs::metadata(path).map_err(io)?.len();
    if len > max {
        return Err(io(std::io::Error::other(format!("{len} bytes; expected at most {max}"))));
    }
    std::fs::read_to_string(path).map_err(io)
}

/// A black/white (or grayscale) PNG: dark pixels are obstacles.
pub fn load_png(path: &Path, opts: PngImport) -> Result<Grid, MapError> {
    png_grid(open_bounded(path, MAX_MAP_SIDE, "a map")?, path, opts)
}

/// [`load_png`] on a picture's bytes (`path` names it in errors).
pub fn decode_png_map(bytes: &[u8], path: &Path, opts: PngImport) -> Result<Grid, MapError> {
    png_grid(decode_bounded(bytes, path, MAX_MAP_SIDE, "a map")?, path, opts)
}

fn png_grid(img: image::DynamicImage, path: &Path, opts: PngImport) -> Result<Grid, MapError> {
    let gray = img.to_luma8();
    grid_from_gray(&gray, |v| v < opts.threshold).ok_or_else(|| MapError::Empty { path: path.to_owned() })
}

fn grid_from_gray(gray: &GrayImage, obstacle: impl Fn(u8) -> bool) -> Option<Grid> {
    let cells = gray.pixels().map(|p| obstacle(p.0[0])).collect();
    Grid::from_cells(gray.width(), gray.height(), cells)
}

/// A MovingAI benchmark map (octile format). `.`, `G`, `S` are free; `@`, `O`, `T`, `W` are not.
pub fn load_movingai(path: &Path) -> Result<Grid, MapError> {
    parse_movingai(&read_to_string(path, (MAX_MAP_SIDE as u64 + 2) * (MAX_MAP_SIDE as u64 + 2) + 4096)?, path)
}

/// Parses MovingAI text; `path` is only used in errors.
pub fn parse_movingai(text: &str, path: &Path) -> Result<Grid, MapError> {
    let err = |line: usize, message: String| MapError::MovingAi { path: path.to_owned(), line, message };
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim_end_matches('\r')));
    let mut header = |key: &str| -> Result<String, MapError> {
        let (n, line) = lines.next().ok_or_else(|| err(0, format!("file ends before the `{key}` line")))?;
        let mut parts = line.split_whitespace();
        match parts.next() {
            Some(k) if k == key => Ok(parts.collect::<Vec<_>>().join(" ")),
            _ => Err(err(n, format!("expected `{key} …`, found {line:?}"))),
        }
    };
    let kind = header("type")?;
    if kind != "octile" {
        return Err(err(1, format!("expected `type octile`, found type {kind:?}")));
    }
    let dim = |v: String, key: &str, line: usize| -> Result<u32, MapError> {
        v.parse::<u32>()
            .ok()
            .filter(|&d| (1..=MAX_MAP_SIDE).contains(&d))
            .ok_or_else(|| err(line, format!("`{key}` must be an integer in 1..={MAX_MAP_SIDE}, found {v:?}")))
    };
    let height = dim(header("height")?, "height", 2)?;
    let width = dim(header("width")?, "width", 3)?;
    header("map")?;
    // The header is bounded, but a short file need not get its whole claimed size up front.
    let mut cells = Vec::with_capacity((width as usize * height as usize).min(text.len()));
    for row in 0..height as usize {
        let (n, line) = lines.next().ok_or_else(|| err(5 + row, format!("expected {height} map rows, found {row}")))?;
        if line.chars().count() != width as usize {
            return Err(err(n, format!("row has {} characters, expected width {width}", line.chars().count())));
        }
        for (col, c) in line.chars().enumerate() {
            cells.push(match c {
                '.' | 'G' | 'S' => false,
                '@' | 'O' | 'T' | 'W' => true,
                other => {
                    return Err(err(
                        n,
                        format!("column {}: unknown terrain {other:?} (expected one of . G S @ O T W)", col + 1),
                    ));
                }
            });
        }
    }
    Grid::from_cells(width, height, cells).ok_or_else(|| MapError::Empty { path: path.to_owned() })
}

#[derive(Debug, Deserialize)]
struct RosMapYaml {
    image: Option<String>,
    negate: Option<serde_yaml_ng::Value>,
    occupied_thresh: Option<f64>,
    free_thresh: Option<f64>,
    mode: Option<String>,
}

/// A ROS map_server map: the YAML names the PGM/PNG image and the thresholds.
///
/// Occupancy is `p = (255 − v)/255` (or `v/255` with `negate: 1`); `p > occupied_thresh` is an
/// obstacle, `p < free_thresh` is free, and cells in between (unknown) count as obstacles, so a
/// plan never crosses unexplored space.
pub fn load_ros(path: &Path) -> Result<Grid, MapError> {
    let spec = parse_ros_yaml(&read_to_string(path, 1 << 20)?, path)?;
    let image_path = path.parent().unwrap_or(Path::new(".")).join(&spec.image);
    let img = open_bounded(&image_path, MAX_MAP_SIDE, "a map")?;
    let gray = img.to_luma8();
    grid_from_gray(&gray, |v| {
        let p = if spec.negate { v as f64 / 255.0 } else { (255 - v) as f64 / 255.0 };
        p >= spec.free_thresh // occupied (p > occupied_thresh) and unknown are both obstacles
    })
    .ok_or(MapError::Empty { path: image_path })
}

/// What a ROS map_server YAML says, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct RosMapSpec {
    /// The image, relative to the YAML's folder and inside it.
    pub image: PathBuf,
    pub free_thresh: f64,
    pub occupied_thresh: f64,
    pub negate: bool,
}

/// Parses and checks a ROS map_server YAML (`path` names it in errors).
pub fn parse_ros_yaml(text: &str, path: &Path) -> Result<RosMapSpec, MapError> {
    let field_err =
        |field: &str, message: String| MapError::RosYaml { path: path.to_owned(), field: field.to_owned(), message };
    let y: RosMapYaml = serde_yaml_ng::from_str(text).map_err(|e| field_err("(document)", e.to_string()))?;
    let image = y.image.ok_or_else(|| field_err("image", "missing; expected the image file name".into()))?;
    let occupied =
        y.occupied_thresh.ok_or_else(|| field_err("occupied_thresh", "missing; expected a number in [0, 1]".into()))?;
    let free = y.free_thresh.ok_or_else(|| field_err("free_thresh", "missing; expected a number in [0, 1]".into()))?;
    if !(0.0..=1.0).contains(&occupied) {
        return Err(field_err("occupied_thresh", format!("{occupied} is outside [0, 1]")));
    }
    if !(0.0..=1.0).contains(&free) || free > occupied {
        return Err(field_err("free_thresh", format!("{free} must be in [0, occupied_thresh]")));
    }
    let negate = match y.negate {
        None => false,
        Some(serde_yaml_ng::Value::Number(n)) if n.as_i64() == Some(0) => false,
        Some(serde_yaml_ng::Value::Number(n)) if n.as_i64() == Some(1) => true,
        Some(serde_yaml_ng::Value::Bool(b)) => b,
        Some(other) => return Err(field_err("negate", format!("expected 0 or 1, found {other:?}"))),
    };
    if let Some(mode) = y.mode.as_deref()
        && !matches!(mode, "trinary" | "scale" | "raw")
    {
        return Err(field_err("mode", format!("expected trinary, scale or raw, found {mode:?}")));
    }
    // Like map_server's relative `image:`, but never outside the map's folder: a map file from
    // elsewhere must not make lodestar read an arbitrary file.
    let relative = Path::new(&image);
    if relative.is_absolute() || relative.components().any(|c| !matches!(c, std::path::Component::Normal(_))) {
        return Err(field_err(
            "image",
            format!("{image:?} must name a file in the map's own folder (no absolute path, no `..`)"),
        ));
    }
    Ok(RosMapSpec { image: relative.to_owned(), free_thresh: free, occupied_thresh: occupied, negate })
}

/// Writes the map as a PNG (obstacles black, free white); the file appears complete or not at all.
pub fn save_png(grid: &Grid, path: &Path) -> Result<(), MapError> {
    save_image_atomic(&image::DynamicImage::ImageLuma8(to_gray_image(grid)), path)
}

/// Writes an RGB picture as PNG, atomically.
pub fn save_rgb_atomic(img: &image::RgbImage, path: &Path) -> Result<(), MapError> {
    save_image_atomic(&image::DynamicImage::ImageRgb8(img.clone()), path)
}

fn save_image_atomic(img: &image::DynamicImage, path: &Path) -> Result<(), MapError> {
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|source| MapError::Image { path: path.to_owned(), source })?;
    atomic_write(path, bytes.get_ref()).map_err(|source| MapError::Io { path: path.to_owned(), source })
}

/// Writes `bytes` to `path` through a temporary file in the same folder, fsynced, renamed and
/// the folder fsynced, so a reader never sees a partial file under the final name and the new
/// file survives a crash. The file's mode follows the umask, like `File::create`'s.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::Builder::new().prefix(".tmp-").permissions(umask_default()).tempfile_in(dir)?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    // The rename is durable only once the folder's entry is on disk.
    std::fs::File::open(dir)?.sync_all()
}

/// The mode a plain `File::create` gets: 0666 less the process umask (tempfile's own default
/// is 0600, which locks out the other users of a shared cluster folder).
pub fn umask_default() -> std::fs::Permissions {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::Permissions::from_mode(0o666)
    }
    #[cfg(not(unix))]
    {
        std::fs::File::open(".").and_then(|f| f.metadata()).map(|m| m.permissions()).expect("the current folder")
    }
}

pub fn to_gray_image(grid: &Grid) -> GrayImage {
    GrayImage::from_fn(grid.width(), grid.height(), |x, y| {
        Luma([if grid.is_obstacle(x as i64, y as i64) { 0 } else { 255 }])
    })
}

/// Reads a region picture: green pixels (G ≥ 128, R and B < 128) are in the region, as in the
/// region images lodestar writes. A non-square picture is resampled (nearest) to a square of its
/// longer side.
pub fn load_region_png(path: &Path) -> Result<crate::RegionMask, MapError> {
    region_of(open_bounded(path, MAX_REGION_SIDE, "a region picture")?, path)
}

/// [`load_region_png`] on a picture's bytes (`path` names it in errors).
pub fn decode_region_png(bytes: &[u8], path: &Path) -> Result<crate::RegionMask, MapError> {
    region_of(decode_bounded(bytes, path, MAX_REGION_SIDE, "a region picture")?, path)
}

fn region_of(img: image::DynamicImage, path: &Path) -> Result<crate::RegionMask, MapError> {
    let img = img.to_rgb8();
    let (w, h) = img.dimensions();
    let side = w.max(h);
    // Either side zero (a 3×0 PNM, found by the fuzzer) has no pixel to resample.
    if w == 0 || h == 0 {
        return Err(MapError::Empty { path: path.to_owned() });
    }
    let side64 = side as u64;
    let bits = (0..side64 * side64)
        .map(|i| {
            let (x, y) = ((i % side64) * w as u64 / side64, (i / side64) * h as u64 / side64);
            let p = img.get_pixel(x as u32, y as u32).0;
            p[1] >= 128 && p[0] < 128 && p[2] < 128
        })
        .collect();
    Ok(crate::RegionMask::from_bits(side, bits).expect("side² bits"))
}

/// Writes a region as a picture at its own resolution: green on white (readable by
/// [`load_region_png`]).
pub fn save_region_png(region: &crate::RegionMask, path: &Path) -> Result<(), MapError> {
    let s = region.size();
    let img = image::RgbImage::from_fn(s, s, |x, y| {
        image::Rgb(if region.get(x, y) { crate::raster::REGION_RGB } else { [255, 255, 255] })
    });
    save_rgb_atomic(&img, path)
}

/// How resizing decides a target cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ResizeRule {
    /// An obstacle if any source cell it overlaps is one: a path planned on the result is valid
    /// on the original. The default.
    #[default]
    AnyObstacle,
    /// The source cell under the target cell's centre (what PathGAN used).
    Nearest,
}

/// Resizes a grid to `width × height`.
pub fn resize(grid: &Grid, width: u32, height: u32, rule: ResizeRule) -> Grid {
    let (sw, sh) = (grid.width() as u64, grid.height() as u64);
    let mut out = Grid::new(width, height);
    for y in 0..height as u64 {
        for x in 0..width as u64 {
            let obstacle = match rule {
                ResizeRule::Nearest => {
                    let sx = ((2 * x + 1) * sw / (2 * width as u64)) as i64;
                    let sy = ((2 * y + 1) * sh / (2 * height as u64)) as i64;
                    grid.is_obstacle(sx, sy)
                }
                ResizeRule::AnyObstacle => {
                    let (x0, x1) = (x * sw / width as u64, ((x + 1) * sw).div_ceil(width as u64));
                    let (y0, y1) = (y * sh / height as u64, ((y + 1) * sh).div_ceil(height as u64));
                    (y0..y1).any(|sy| (x0..x1).any(|sx| grid.is_obstacle(sx as i64, sy as i64)))
                }
            };
            out.set(x as u32, y as u32, obstacle);
        }
    }
    out
}

impl crate::Classify for MapError {
    /// A map the user named: reading it again gives the same answer.
    fn kind(&self) -> crate::ErrorKind {
        crate::ErrorKind::BadInput
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn movingai_parses_and_reports_bad_line() {
        let ok = "type octile\nheight 2\nwidth 3\nmap\n.@T\nGSW\n";
        let g = parse_movingai(ok, Path::new("x.map")).unwrap();
        assert_eq!((g.width(), g.height()), (3, 2));
        assert!(!g.is_obstacle(0, 0) && g.is_obstacle(1, 0) && g.is_obstacle(2, 0));
        assert!(!g.is_obstacle(0, 1) && !g.is_obstacle(1, 1) && g.is_obstacle(2, 1));
        let bad = "type octile\nheight 2\nwidth 3\nmap\n.@T\nG?W\n";
        let e = parse_movingai(bad, Path::new("x.map")).unwrap_err().to_string();
        assert!(e.contains("x.map:6") && e.contains("column 2"), "{e}");
        let short = "type octile\nheight 3\nwidth 3\nmap\n...\n";
        let e = parse_movingai(short, Path::new("x.map")).unwrap_err().to_string();
        assert!(e.contains("expected 3 map rows"), "{e}");
    }

    #[test]
    fn hostile_pictures_get_named_errors_not_gigabytes_or_panics() {
        let dir = tempfile::tempdir().unwrap();
        // 1 × 70,000 pixels: as a region it would expand to 70,000² bits (and overflowed u32).
        let thin = dir.path().join("thin.png");
        image::RgbImage::from_pixel(1, 70_000, image::Rgb([0, 255, 0])).save(&thin).unwrap();
        let e = load_region_png(&thin).unwrap_err().to_string();
        assert!(e.contains("thin.png") && e.contains("1×70000") && e.contains("4096×4096"), "{e}");
        // A map wider than any map may be.
        let wide = dir.path().join("wide.png");
        GrayImage::from_pixel(20_000, 1, Luma([255])).save(&wide).unwrap();
        let e = load_map(&wide, PngImport::default()).unwrap_err().to_string();
        assert!(e.contains("wide.png") && e.contains("20000×1") && e.contains("16384×16384"), "{e}");
        // A ROS map may not point outside its folder.
        for image in ["../outside.pgm", "/etc/passwd"] {
            let yaml = dir.path().join("map.yaml");
            std::fs::write(&yaml, format!("image: {image}\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")).unwrap();
            let e = load_map(&yaml, PngImport::default()).unwrap_err().to_string();
            assert!(e.contains("field `image`") && e.contains("own folder"), "{e}");
        }
        // A 3×0 picture (the fuzzer's first find: it indexed a pixel of a zero-height image).
        let flat = dir.path().join("flat.pnm");
        std::fs::write(&flat, b"P5\n3 0\n255\n").unwrap();
        let e = decode_region_png(&std::fs::read(&flat).unwrap(), &flat).unwrap_err().to_string();
        assert!(e.contains("flat.pnm"), "{e}");
        // A MovingAI header claiming 16384² cells with no rows: an error, no 256 MB up front.
        let e = parse_movingai("type octile\nheight 16384\nwidth 16384\nmap\n", Path::new("big.map"));
        assert!(e.unwrap_err().to_string().contains("expected 16384 map rows"));
    }

    #[test]
    fn any_obstacle_resize_keeps_thin_walls() {
        let mut g = Grid::new(10, 10);
        g.fill_rect(5, 0, 6, 10, true);
        let small = resize(&g, 3, 3, ResizeRule::AnyObstacle);
        assert!((0..3).all(|y| small.is_obstacle(1, y)));
    }
}

//! PNG charts for the trainer's loss curves and the evaluator's report: line charts and box
//! plots drawn with `plotters` onto a bitmap. The font (DejaVu Sans, `fonts/`) is embedded, so
//! charts render the same on any machine, with no fontconfig.
//!
//! This crate only draws what it is given; it must not compute metrics. Files are written
//! through `lodestar_world`'s atomic write, the one every other file of the workspace uses.

use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot draw the chart: {message}")]
pub struct PlotError {
    pub path: PathBuf,
    pub message: String,
}

impl lodestar_world::Classify for PlotError {
    /// A picture that could not be drawn or written: the data behind it is fine.
    fn kind(&self) -> lodestar_world::ErrorKind {
        lodestar_world::ErrorKind::Failed
    }
}

const FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font is valid; a failure here would be a build defect.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// A named series of (x, y) points.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

impl Series {
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self { name: name.into(), points }
    }
}

/// Axis labels and title of a chart.
#[derive(Debug, Clone, Default)]
pub struct Labels {
    pub title: String,
    pub x: String,
    pub y: String,
}

impl Labels {
    pub fn new(title: &str, x: &str, y: &str) -> Self {
        Self { title: title.into(), x: x.into(), y: y.into() }
    }
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError { path: path.to_owned(), message: e.to_string() }
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = (hi - lo) * 0.05;
    (lo - pad, hi + pad)
}

/// One line per series on shared axes, written as a PNG (through a temporary name, so a reader
/// never sees a half-drawn file).
pub fn line_chart(path: &Path, labels: &Labels, series: &[Series], size: (u32, u32)) -> Result<(), PlotError> {
    register_font();
    let mut buf = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let (x0, x1) = bounds(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
        let (y0, y1) = bounds(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
        let mut chart = ChartBuilder::on(&root)
            .caption(&labels.title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc(&labels.x)
            .y_desc(&labels.y)
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| err(path, e))?;
        for (i, s) in series.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let pts: Vec<(f64, f64)> =
                s.points.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(|e| err(path, e))?
                .label(&s.name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(|e| err(path, e))?;
        root.present().map_err(|e| err(path, e))?;
    }
    write_png(path, buf, size)
}

/// One box (quartiles, whiskers at 1.5 IQR) per named group of values, groups left to right.
pub fn box_plot(
    path: &Path,
    labels: &Labels,
    groups: &[(String, Vec<f64>)],
    size: (u32, u32),
) -> Result<(), PlotError> {
    register_font();
    let mut buf = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let names: Vec<String> = groups.iter().map(|g| g.0.clone()).collect();
        let (y0, y1) = bounds(groups.iter().flat_map(|g| g.1.iter().copied()));
        let mut chart = ChartBuilder::on(&root)
            .caption(&labels.title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(names.into_segmented(), (y0 as f32)..(y1 as f32))
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc(&labels.x)
            .y_desc(&labels.y)
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| err(path, e))?;
        for (i, (name, values)) in groups.iter().enumerate() {
            let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
            if finite.is_empty() {
                continue;
            }
            let q = Quartiles::new(&finite);
            let color = PALETTE[i % PALETTE.len()];
            chart
                .draw_series(std::iter::once(
                    Boxplot::new_vertical(SegmentValue::CenterOf(name), &q).width(30).style(color.stroke_width(2)),
                ))
                .map_err(|e| err(path, e))?;
        }
        root.present().map_err(|e| err(path, e))?;
    }
    write_png(path, buf, size)
}

/// Encodes an RGB buffer as PNG and writes it with the workspace's one atomic write
/// (`lodestar_world::atomic_write`: a temporary file, fsync, rename, the folder fsynced), so a
/// reader never sees a half-written chart and a crash leaves the old one or the new one.
fn write_png(path: &Path, rgb: Vec<u8>, (w, h): (u32, u32)) -> Result<(), PlotError> {
    let img = image::RgbImage::from_raw(w, h, rgb).ok_or_else(|| err(path, "the drawing buffer has the wrong size"))?;
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png).map_err(|e| err(path, e))?;
    lodestar_world::atomic_write(path, png.get_ref()).map_err(|e| err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn charts_are_valid_pngs_with_ink() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("lines.png");
        let s = vec![
            Series::new("a", (0..50).map(|i| (i as f64, (i as f64 / 5.0).sin())).collect()),
            Series::new("b", vec![(0.0, 0.0), (49.0, 1.0)]),
        ];
        line_chart(&p, &Labels::new("t", "x", "y"), &s, (640, 360)).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (640, 360));
        assert!(img.pixels().filter(|px| px.0 != [255, 255, 255]).count() > 2000);
        let b = dir.path().join("box.png");
        box_plot(
            &b,
            &Labels::new("t", "", "v"),
            &[("u".into(), vec![1.0, 2.0, 3.0, 9.0]), ("h".into(), vec![0.5])],
            (400, 300),
        )
        .unwrap();
        image::open(&b).unwrap();
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2, "no temporary file is left");
    }
}

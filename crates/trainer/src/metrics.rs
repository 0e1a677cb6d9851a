//! The run's metrics: one JSON line per logging interval (`"kind": "train"`) and per validation
//! pass (`"kind": "val"`) in `metrics.jsonl`, the same scalars and each validation's predictions
//! sheet in a TensorBoard event file, and the loss and validation curves as PNGs.

use crate::loader::Item;
use crate::tensorboard::{EventLog, record_scalars};
use crate::train::TrainError;
use lodestar_plot::{Labels, Series, line_chart};
use lodestar_world::picture::{GREEN, ORANGE};
use lodestar_world::{Canvas, Grid, MODEL_SIZE, Point, RegionMask};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Means over one logging interval.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainRecord {
    pub step: u64,
    /// Seconds since the Unix epoch when the interval ended (0 in logs older than the field).
    #[serde(default)]
    pub wall_time: f64,
    pub epoch: u64,
    pub loss_d_map: f64,
    pub loss_d_point: f64,
    pub loss_g: f64,
    pub adv_map: f64,
    pub adv_point: f64,
    pub pixel: f64,
    pub alpha1: f64,
    pub alpha2: f64,
    /// Share of real samples both discriminators call real, and of fakes they call fake.
    pub acc_real: f64,
    pub acc_fake: f64,
    pub samples_per_s: f64,
    pub data_wait_s: f64,
    pub data_wait_share: f64,
    pub lr_g: f64,
    pub lr_d: f64,
}

impl TrainRecord {
    pub fn summary(&self) -> String {
        format!(
            "step {} epoch {}: D_map {:.4} D_point {:.4} G {:.4} (α1 {:.2} α2 {:.2}) acc real {:.2} fake {:.2}, {:.1} samples/s, data wait {:.1}%",
            self.step,
            self.epoch,
            self.loss_d_map,
            self.loss_d_point,
            self.loss_g,
            self.alpha1,
            self.alpha2,
            self.acc_real,
            self.acc_fake,
            self.samples_per_s,
            100.0 * self.data_wait_share
        )
    }
}

/// A validation pass.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ValRecord {
    pub step: u64,
    /// Seconds since the Unix epoch when the pass ended (0 in logs older than the field).
    #[serde(default)]
    pub wall_time: f64,
    pub iou: f64,
    pub dice: f64,
    pub samples: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Record {
    Train(TrainRecord),
    Val(ValRecord),
}

impl Record {
    pub fn step(&self) -> u64 {
        match self {
            Record::Train(r) => r.step,
            Record::Val(r) => r.step,
        }
    }

    pub fn wall_time(&self) -> f64 {
        match self {
            Record::Train(r) => r.wall_time,
            Record::Val(r) => r.wall_time,
        }
    }
}

/// The append-only log of a run.
#[derive(Debug)]
pub struct MetricsLog {
    path: PathBuf,
    records: Vec<Record>,
    events: EventLog,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io { path: path.to_owned(), source }
}

impl MetricsLog {
    /// Opens the log of a run resumed at `step`: lines past it (written after the checkpoint
    /// being resumed) are dropped, as that work is about to be redone.
    pub fn open(path: PathBuf, step: u64) -> Result<Self, TrainError> {
        let dir = path.parent().map(Path::to_owned).unwrap_or_default();
        let events =
            EventLog::open(&dir, step).map_err(|source| TrainError::Io { path: dir.join("tensorboard"), source })?;
        let mut records = Vec::new();
        match std::fs::read_to_string(&path) {
            Ok(text) => {
                for line in text.lines().filter(|l| !l.trim().is_empty()) {
                    // A torn last line (a kill mid-write) is dropped with the rest past `step`.
                    if let Ok(r) = serde_json::from_str::<Record>(line)
                        && r.step() <= step
                        && !(step == 0 && matches!(r, Record::Val(_)))
                    {
                        records.push(r);
                    }
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(TrainError::Io { path, source: e }),
        }
        let mut text = String::new();
        for r in &records {
            text.push_str(&serde_json::to_string(r).expect("record serialises"));
            text.push('\n');
        }
        lodestar_world::atomic_write(&path, text.as_bytes()).map_err(io(&path))?;
        Ok(Self { path, records, events })
    }

    pub fn records(&self) -> &[Record] {
        &self.records
    }

    fn append(&mut self, r: Record) -> Result<(), TrainError> {
        let mut line = serde_json::to_string(&r).expect("record serialises");
        line.push('\n');
        let mut f = std::fs::OpenOptions::new().append(true).create(true).open(&self.path).map_err(io(&self.path))?;
        f.write_all(line.as_bytes()).map_err(io(&self.path))?;
        self.events.scalars(r.step(), r.wall_time(), &record_scalars(&r)).map_err(io(self.events.path()))?;
        self.records.push(r);
        Ok(())
    }

    pub fn train(&mut self, r: TrainRecord) -> Result<(), TrainError> {
        self.append(Record::Train(r))
    }

    /// A validation pass, with its predictions sheet for TensorBoard (`val/predictions`).
    pub fn val(&mut self, r: ValRecord, sheet: &image::RgbImage) -> Result<(), TrainError> {
        self.events.image(r.step, r.wall_time, "val/predictions", sheet).map_err(io(self.events.path()))?;
        self.append(Record::Val(r))
    }

    /// Redraws `losses.png` and `val_iou.png` in `dir`.
    pub fn plot(&self, dir: &Path) -> Result<(), TrainError> {
        let train: Vec<&TrainRecord> =
            self.records.iter().filter_map(|r| if let Record::Train(t) = r { Some(t) } else { None }).collect();
        let series = |name: &str, f: fn(&TrainRecord) -> f64| {
            Series::new(name, train.iter().map(|r| (r.step as f64, f(r))).collect())
        };
        let losses = [
            series("D_map", |r| r.loss_d_map),
            series("D_point", |r| r.loss_d_point),
            series("G (total)", |r| r.loss_g),
        ];
        let to_err = |e: lodestar_plot::PlotError| TrainError::Io {
            path: e.path.clone(),
            source: std::io::Error::other(e.message),
        };
        line_chart(&dir.join("losses.png"), &Labels::new("Training losses", "step", "loss"), &losses, (800, 450))
            .map_err(to_err)?;
        let val: Vec<(f64, f64)> = self
            .records
            .iter()
            .filter_map(|r| if let Record::Val(v) = r { Some((v.step as f64, v.iou)) } else { None })
            .collect();
        line_chart(
            &dir.join("val_iou.png"),
            &Labels::new("Validation IoU", "step", "IoU"),
            &[Series::new("IoU", val)],
            (800, 450),
        )
        .map_err(to_err)
    }
}

/// Rows of (map with start and goal, the target's ground truth in green, the prediction in
/// orange) at the model's resolution, three pixels a cell.
pub fn predictions_sheet(items: &[Item], predicted: &[RegionMask]) -> image::RgbImage {
    let s = MODEL_SIZE;
    let (tile, gap) = (3 * s, 4);
    let rows = items.len().min(predicted.len()) as u32;
    let mut sheet =
        image::RgbImage::from_pixel(3 * tile + 2 * gap, (rows * (tile + gap)).max(1), image::Rgb([255, 255, 255]));
    for (row, (item, pred)) in items.iter().zip(predicted).enumerate() {
        // The map image's first channel is -1 on obstacles and 1 on free pixels.
        let cells = item.map_image[..(s * s) as usize].iter().map(|&v| v < 0.0).collect();
        let grid = Grid::from_cells(s, s, cells).expect("a model image has MODEL_SIZE² pixels");
        let (sx, sy) = (s as f64 / item.map_size.0 as f64, s as f64 / item.map_size.1 as f64);
        let at = |p: Point| Point { x: p.x * sx, y: p.y * sy };
        for (col, region) in [None, Some((&item.region, GREEN)), Some((pred, ORANGE))].into_iter().enumerate() {
            let mut canvas = Canvas::of_map(&grid, tile);
            if let Some((r, rgb)) = region {
                canvas.region(r, rgb);
            }
            canvas.start_goal(at(item.start), at(item.goal));
            let (x, y) = (col as u32 * (tile + gap), row as u32 * (tile + gap));
            image::imageops::replace(&mut sheet, canvas.image(), x as i64, y as i64);
        }
    }
    sheet
}

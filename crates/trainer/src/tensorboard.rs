//! TensorBoard event files: the scalars of `metrics.jsonl` and each validation's predictions
//! sheet, in the format TensorBoard, `tbparse` and MLflow's importer read (TFRecord-framed
//! `tensorflow.Event` protobufs).
//!
//! A run keeps one file, `tensorboard/events.out.tfevents.0.lodestar`. Resuming truncates it to
//! the checkpoint's step, as `metrics.jsonl` is, so a redone step never shows twice.

use prost::Message;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The file's name: TensorBoard finds any name containing `tfevents`; a fixed one keeps a run
/// to one file across resumes.
pub const EVENT_FILE: &str = "events.out.tfevents.0.lodestar";
const FILE_VERSION: &str = "brain.Event:2";
/// A record longer than this is not one this module wrote: reading stops there.
const MAX_RECORD: u64 = 64 << 20;

/// `tensorflow.Event` (tensorflow/core/util/event.proto), the fields used here.
#[derive(Clone, PartialEq, Message)]
pub struct Event {
    #[prost(double, tag = "1")]
    pub wall_time: f64,
    #[prost(int64, tag = "2")]
    pub step: i64,
    #[prost(string, optional, tag = "3")]
    pub file_version: Option<String>,
    #[prost(message, optional, tag = "5")]
    pub summary: Option<Summary>,
}

/// `tensorflow.Summary`.
#[derive(Clone, PartialEq, Message)]
pub struct Summary {
    #[prost(message, repeated, tag = "1")]
    pub value: Vec<SummaryValue>,
}

/// `tensorflow.Summary.Value`: a scalar (`simple_value`) or an image.
#[derive(Clone, PartialEq, Message)]
pub struct SummaryValue {
    #[prost(string, tag = "1")]
    pub tag: String,
    #[prost(float, optional, tag = "2")]
    pub simple_value: Option<f32>,
    #[prost(message, optional, tag = "4")]
    pub image: Option<SummaryImage>,
}

/// `tensorflow.Summary.Image`: an encoded PNG.
#[derive(Clone, PartialEq, Message)]
pub struct SummaryImage {
    #[prost(int32, tag = "1")]
    pub height: i32,
    #[prost(int32, tag = "2")]
    pub width: i32,
    #[prost(int32, tag = "3")]
    pub colorspace: i32,
    #[prost(bytes = "vec", tag = "4")]
    pub encoded_image_string: Vec<u8>,
}

const fn crc32c_table() -> [u32; 256] {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 { 0x82F6_3B78 ^ (c >> 1) } else { c >> 1 };
            k += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}
static CRC32C: [u32; 256] = crc32c_table();

/// CRC-32C (Castagnoli), the checksum TFRecord frames carry.
pub fn crc32c(bytes: &[u8]) -> u32 {
    !bytes.iter().fold(!0u32, |c, &b| CRC32C[((c ^ b as u32) & 0xff) as usize] ^ (c >> 8))
}

/// TFRecord's masked CRC: a CRC over data that holds CRCs is weak, so the stored one is rotated.
fn masked_crc(bytes: &[u8]) -> u32 {
    let c = crc32c(bytes);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

/// One TFRecord frame: length, its masked CRC, the data, its masked CRC.
pub fn frame(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
    out
}

/// The events of a TFRecord stream, up to the first frame that is torn, fails its CRC or does
/// not decode (a kill mid-append leaves a torn tail; what precedes it is kept).
pub fn read_events(mut bytes: &[u8]) -> Vec<Event> {
    let mut events = Vec::new();
    while bytes.len() >= 12 {
        let (len_bytes, rest) = bytes.split_at(8);
        let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes"));
        let len_crc = u32::from_le_bytes(rest[..4].try_into().expect("4 bytes"));
        if len_crc != masked_crc(len_bytes) || len > MAX_RECORD || (rest.len() as u64) < 4 + len + 4 {
            break;
        }
        let data = &rest[4..4 + len as usize];
        let data_crc = u32::from_le_bytes(rest[4 + len as usize..8 + len as usize].try_into().expect("4 bytes"));
        match (data_crc == masked_crc(data)).then(|| Event::decode(data)) {
            Some(Ok(event)) => events.push(event),
            _ => break,
        }
        bytes = &rest[8 + len as usize..];
    }
    events
}

/// Seconds since the Unix epoch, as TensorBoard's `wall_time` and `metrics.jsonl` carry it.
pub fn wall_time() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// The append-only event file of a run.
#[derive(Debug)]
pub struct EventLog {
    path: PathBuf,
}

impl EventLog {
    /// Opens `dir/tensorboard/` for a run resumed at `step`: events past it are dropped (at step
    /// 0, all of them: the run starts over), the rest rewritten atomically.
    pub fn open(dir: &Path, step: u64) -> std::io::Result<Self> {
        let folder = dir.join("tensorboard");
        std::fs::create_dir_all(&folder)?;
        let path = folder.join(EVENT_FILE);
        let kept: Vec<Event> = match std::fs::read(&path) {
            Ok(bytes) if step > 0 => read_events(&bytes)
                .into_iter()
                .filter(|e| e.file_version.is_none() && e.step >= 0 && e.step as u64 <= step)
                .collect(),
            Ok(_) => Vec::new(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(e),
        };
        let header = Event { wall_time: wall_time(), file_version: Some(FILE_VERSION.into()), ..Default::default() };
        let mut bytes = frame(&header.encode_to_vec());
        for e in &kept {
            bytes.extend(frame(&e.encode_to_vec()));
        }
        lodestar_world::atomic_write(&path, &bytes)?;
        Ok(Self { path })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn append(&self, event: &Event) -> std::io::Result<()> {
        let mut f = std::fs::OpenOptions::new().append(true).open(&self.path)?;
        f.write_all(&frame(&event.encode_to_vec()))
    }

    /// Scalars at a step; non-finite values are left out (`metrics.jsonl` writes them as null).
    pub fn scalars(&self, step: u64, wall_time: f64, values: &[(String, f64)]) -> std::io::Result<()> {
        let value = values
            .iter()
            .filter(|(_, v)| v.is_finite())
            .map(|(tag, v)| SummaryValue { tag: tag.clone(), simple_value: Some(*v as f32), image: None })
            .collect();
        self.append(&Event { wall_time, step: step as i64, file_version: None, summary: Some(Summary { value }) })
    }

    /// An RGB image at a step, stored as PNG.
    pub fn image(&self, step: u64, wall_time: f64, tag: &str, image: &image::RgbImage) -> std::io::Result<()> {
        let mut png = Vec::new();
        image.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).map_err(std::io::Error::other)?;
        let value = vec![SummaryValue {
            tag: tag.into(),
            simple_value: None,
            image: Some(SummaryImage {
                height: image.height() as i32,
                width: image.width() as i32,
                colorspace: 3,
                encoded_image_string: png,
            }),
        }];
        self.append(&Event { wall_time, step: step as i64, file_version: None, summary: Some(Summary { value }) })
    }
}

/// The scalars of a `metrics.jsonl` record as TensorBoard tags `<kind>/<field>`: every number
/// but the step and the wall time.
pub fn record_scalars(record: &crate::metrics::Record) -> Vec<(String, f64)> {
    let value = serde_json::to_value(record).expect("record serialises");
    let kind = value["kind"].as_str().unwrap_or("metrics").to_owned();
    value
        .as_object()
        .into_iter()
        .flatten()
        .filter(|(k, _)| !matches!(k.as_str(), "kind" | "step" | "wall_time"))
        .filter_map(|(k, v)| v.as_f64().map(|v| (format!("{kind}/{k}"), v)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn frames_round_trip_and_a_torn_tail_is_dropped() {
        let events: Vec<Event> = (0..3)
            .map(|i| Event {
                wall_time: 1.5 + i as f64,
                step: i,
                file_version: None,
                summary: Some(Summary {
                    value: vec![SummaryValue { tag: "train/x".into(), simple_value: Some(i as f32), image: None }],
                }),
            })
            .collect();
        let mut bytes: Vec<u8> = events.iter().flat_map(|e| frame(&e.encode_to_vec())).collect();
        assert_eq!(read_events(&bytes), events);
        bytes.truncate(bytes.len() - 3);
        assert_eq!(read_events(&bytes), events[..2]);
        let flipped = bytes.len() / 2;
        bytes[flipped] ^= 0xff;
        assert!(read_events(&bytes).len() < 2);
    }

    #[test]
    fn reopening_keeps_events_up_to_the_resumed_step() {
        let dir = tempfile::tempdir().unwrap();
        let log = EventLog::open(dir.path(), 0).unwrap();
        for step in [10, 20, 30] {
            log.scalars(step, 0.0, &[("train/loss".into(), step as f64), ("val/iou".into(), f64::NAN)]).unwrap();
        }
        log.image(20, 0.0, "val/predictions", &image::RgbImage::new(4, 3)).unwrap();
        let reopened = EventLog::open(dir.path(), 20).unwrap();
        let events = read_events(&std::fs::read(reopened.path()).unwrap());
        assert_eq!(events[0].file_version.as_deref(), Some(FILE_VERSION));
        let steps: Vec<i64> = events[1..].iter().map(|e| e.step).collect();
        assert_eq!(steps, [10, 20, 20]);
        let first = &events[1].summary.as_ref().unwrap().value;
        assert_eq!(first.len(), 1, "NaN is left out");
        let image = events[3].summary.as_ref().unwrap().value[0].image.as_ref().unwrap();
        assert_eq!((image.width, image.height), (4, 3));
        assert!(image.encoded_image_string.starts_with(b"\x89PNG"));
        let fresh = EventLog::open(dir.path(), 0).unwrap();
        assert_eq!(read_events(&std::fs::read(fresh.path()).unwrap()).len(), 1);
    }
}

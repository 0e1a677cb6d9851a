//! Foxglove channels beside the samples: a picture of each sample and its start/goal/path
//! annotations, so a shard opens in Foxglove as a browsable sequence.

use crate::sample::Sample;
use foxglove::messages::{CircleAnnotation, Color, ImageAnnotations, Point2, PointsAnnotation, RawImage, Timestamp};
use lodestar_world::geometry::polyline_length;

pub const IMAGE_TOPIC: &str = "/lodestar/preview";
pub const ANNOTATIONS_TOPIC: &str = "/lodestar/annotations";

fn timestamp(ordinal: u64) -> Timestamp {
    // Sample ordinals as nanoseconds: Foxglove orders by it, and it never comes from a clock.
    Timestamp::new((ordinal / 1_000_000_000) as u32, (ordinal % 1_000_000_000) as u32)
}

/// The sample as the model sees it, at the region's resolution (64×64 by default), in 8-bit
/// gray: obstacles 0, region 150, free 255. Raw pixels let zstd share the map between the
/// samples of a map, which a PNG per sample would not.
pub fn raw_image_message(sample: &Sample) -> RawImage {
    let size = sample.region.size();
    let map = lodestar_world::resize(&sample.grid, size, size, lodestar_world::ResizeRule::AnyObstacle);
    raw_image_with_map(sample, &map)
}

/// [`raw_image_message`] with the map already downsampled to the region's size (the samples of
/// one map share it, so the writer downsamples once per map).
pub fn raw_image_with_map(sample: &Sample, map: &lodestar_world::Grid) -> RawImage {
    let size = sample.region.size();
    let mut data = Vec::with_capacity((size * size) as usize);
    for y in 0..size {
        for x in 0..size {
            data.push(if map.is_obstacle(x as i64, y as i64) {
                0
            } else if sample.region.get(x, y) {
                150
            } else {
                255
            });
        }
    }
    RawImage {
        timestamp: Some(timestamp(sample.ordinal)),
        frame_id: "map".into(),
        width: size,
        height: size,
        encoding: "mono8".into(),
        step: size,
        data: data.into(),
    }
}

fn color(r: f64, g: f64, b: f64) -> Option<Color> {
    Some(Color { r, g, b, a: 1.0 })
}

/// Start (red) and goal (blue) discs and the shortest of the sample's paths as a line strip, in
/// preview pixels (all paths are in the region tint; every path is in the sample message).
pub fn annotations_message(sample: &Sample) -> ImageAnnotations {
    let (sx, sy) = (
        sample.region.size() as f64 / sample.grid.width() as f64,
        sample.region.size() as f64 / sample.grid.height() as f64,
    );
    let px = |p: lodestar_world::Point| Point2 { x: p.x * sx, y: p.y * sy };
    // Only the message carries a timestamp; Foxglove needs no more, and each costs bytes.
    let circle = |p, c| CircleAnnotation {
        timestamp: None,
        position: Some(px(p)),
        diameter: 3.0,
        thickness: 1.0,
        fill_color: c,
        outline_color: c,
        metadata: Vec::new(),
    };
    let shortest = sample.paths.iter().min_by(|a, b| polyline_length(a).total_cmp(&polyline_length(b)));
    let points = shortest
        .map(|path| PointsAnnotation {
            timestamp: None,
            r#type: foxglove::messages::points_annotation::Type::LineStrip as i32,
            points: path.iter().map(|p| px(*p)).collect(),
            outline_color: color(1.0, 0.55, 0.0),
            outline_colors: Vec::new(),
            fill_color: None,
            thickness: 0.5,
            metadata: Vec::new(),
        })
        .into_iter()
        .collect();
    ImageAnnotations {
        timestamp: Some(timestamp(sample.ordinal)),
        circles: vec![circle(sample.start, color(0.9, 0.1, 0.1)), circle(sample.goal, color(0.1, 0.2, 0.9))],
        points,
        texts: Vec::new(),
        metadata: Vec::new(),
    }
}

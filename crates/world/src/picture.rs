//! Pictures for people: a map scaled up, with regions, trees, paths and markers drawn on it.

use crate::geometry::Point;
use crate::grid::Grid;
use crate::raster::RegionMask;
use image::{Rgb, RgbImage};
use std::path::Path;

/// An RGB picture of a map at `scale` pixels per cell.
#[derive(Debug, Clone)]
pub struct Canvas {
    image: RgbImage,
    scale: f64,
}

pub const BLACK: [u8; 3] = [0, 0, 0];
pub const GREY: [u8; 3] = [150, 150, 150];
pub const RED: [u8; 3] = [220, 20, 20];
pub const BLUE: [u8; 3] = [20, 60, 230];
pub const GREEN: [u8; 3] = [0, 170, 0];
pub const ORANGE: [u8; 3] = [255, 140, 0];

impl Canvas {
    /// The map, obstacles black on white, scaled so its longer side is about `target_px`.
    pub fn of_map(grid: &Grid, target_px: u32) -> Self {
        let scale = (target_px as f64 / grid.width().max(grid.height()) as f64).max(1.0).floor();
        let (w, h) = ((grid.width() as f64 * scale) as u32, (grid.height() as f64 * scale) as u32);
        let image = RgbImage::from_fn(w, h, |x, y| {
            let (cx, cy) = ((x as f64 / scale) as i64, (y as f64 / scale) as i64);
            if grid.is_obstacle(cx, cy) { Rgb(BLACK) } else { Rgb([255, 255, 255]) }
        });
        Self { image, scale }
    }

    pub fn image(&self) -> &RgbImage {
        &self.image
    }

    /// Tints the free pixels under a region (any resolution; it is stretched over the map).
    pub fn region(&mut self, region: &RegionMask, rgb: [u8; 3]) {
        let (w, h) = self.image.dimensions();
        let s = region.size() as u64;
        for y in 0..h {
            for x in 0..w {
                let (rx, ry) = ((x as u64 * s / w as u64) as u32, (y as u64 * s / h as u64) as u32);
                let px = self.image.get_pixel_mut(x, y);
                if region.get(rx, ry) && px.0 != BLACK {
                    *px = Rgb([
                        ((px.0[0] as u16 + 2 * rgb[0] as u16) / 3) as u8,
                        ((px.0[1] as u16 + 2 * rgb[1] as u16) / 3) as u8,
                        ((px.0[2] as u16 + 2 * rgb[2] as u16) / 3) as u8,
                    ]);
                }
            }
        }
    }

    fn put(&mut self, x: i64, y: i64, rgb: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < self.image.width() && (y as u32) < self.image.height() {
            self.image.put_pixel(x as u32, y as u32, Rgb(rgb));
        }
    }

    /// A line between two map points, `width` pixels thick.
    pub fn line(&mut self, a: Point, b: Point, rgb: [u8; 3], width: u32) {
        let (ax, ay, bx, by) = (a.x * self.scale, a.y * self.scale, b.x * self.scale, b.y * self.scale);
        let steps = ((bx - ax).abs().max((by - ay).abs()).ceil() as i64).max(1);
        let r = (width as i64 - 1) / 2;
        for i in 0..=steps {
            let t = i as f64 / steps as f64;
            let (x, y) = ((ax + (bx - ax) * t) as i64, (ay + (by - ay) * t) as i64);
            for dy in -r..=r {
                for dx in -r..=r {
                    self.put(x + dx, y + dy, rgb);
                }
            }
        }
    }

    pub fn polyline(&mut self, points: &[Point], rgb: [u8; 3], width: u32) {
        for w in points.windows(2) {
            self.line(w[0], w[1], rgb, width);
        }
    }

    /// A filled disc of `radius_px` pixels at a map point.
    pub fn disc(&mut self, p: Point, radius_px: f64, rgb: [u8; 3]) {
        let (cx, cy) = (p.x * self.scale, p.y * self.scale);
        let r = radius_px.ceil() as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                if (dx * dx + dy * dy) as f64 <= radius_px * radius_px {
                    self.put(cx as i64 + dx, cy as i64 + dy, rgb);
                }
            }
        }
    }

    /// Start (red) and goal (blue) markers, as in the model's point image.
    pub fn start_goal(&mut self, start: Point, goal: Point) {
        let r = (self.scale * 2.5).max(4.0);
        self.disc(start, r, RED);
        self.disc(goal, r, BLUE);
    }

    /// Writes the picture; the file appears complete or not at all.
    pub fn save(&self, path: &Path) -> Result<(), crate::MapError> {
        crate::io::save_rgb_atomic(&self.image, path)
    }
}

//! Seeded random map families.

use crate::grid::Grid;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// A kind of random map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MapFamily {
    /// Scattered axis-aligned rectangles.
    Rectangles,
    /// Scattered disks.
    Disks,
    /// Long walls across the map, each with one or two gaps.
    Corridors,
    /// A grid of rooms joined by doors.
    Rooms,
    /// Dense clutter of small squares.
    Clutter,
    /// A car park: double rows of stalls, most of them taken by parked cars, between driving
    /// aisles, with a cross aisle through some rows.
    ParkingLot,
    /// A warehouse: long racks in parallel rows, broken by cross aisles, with a few pallets left
    /// in the aisles.
    Warehouse,
}

impl MapFamily {
    /// The five families of the paper-style datasets (`dataset.families`' default).
    pub const ALL: [MapFamily; 5] = [Self::Rectangles, Self::Disks, Self::Corridors, Self::Rooms, Self::Clutter];
    /// Every family, the car layouts included (opt-in by name, so the default datasets keep
    /// their bytes).
    pub const EVERY: [MapFamily; 7] =
        [Self::Rectangles, Self::Disks, Self::Corridors, Self::Rooms, Self::Clutter, Self::ParkingLot, Self::Warehouse];

    pub fn name(self) -> &'static str {
        match self {
            Self::Rectangles => "rectangles",
            Self::Disks => "disks",
            Self::Corridors => "corridors",
            Self::Rooms => "rooms",
            Self::Clutter => "clutter",
            Self::ParkingLot => "parking-lot",
            Self::Warehouse => "warehouse",
        }
    }

    /// Draws a map of this family; the same generator state gives the same map.
    pub fn generate(self, width: u32, height: u32, rng: &mut impl Rng) -> Grid {
        let mut g = Grid::new(width, height);
        let s = width.min(height) as f64 / 201.0;
        let sc = |v: f64| ((v * s).round() as i64).max(1);
        let (w, h) = (width as i64, height as i64);
        match self {
            Self::Rectangles => {
                for _ in 0..rng.random_range(8..=16) {
                    let rw = rng.random_range(sc(8.0)..=sc(40.0));
                    let rh = rng.random_range(sc(8.0)..=sc(40.0));
                    let x = rng.random_range(-rw / 2..w - rw / 2);
                    let y = rng.random_range(-rh / 2..h - rh / 2);
                    g.fill_rect(x, y, x + rw, y + rh, true);
                }
            }
            Self::Disks => {
                for _ in 0..rng.random_range(8..=16) {
                    let r = rng.random_range(sc(5.0)..=sc(18.0)) as f64;
                    let cx = rng.random_range(0.0..w as f64);
                    let cy = rng.random_range(0.0..h as f64);
                    fill_disk(&mut g, cx, cy, r);
                }
            }
            Self::Corridors => {
                let vertical = rng.random_bool(0.5);
                let (along, across) = if vertical { (w, h) } else { (h, w) };
                let walls = rng.random_range(2..=4);
                let thickness = sc(3.0);
                let spacing = along / (walls + 1);
                for k in 1..=walls {
                    let jitter = rng.random_range(-spacing / 4..=spacing / 4);
                    let pos = k * spacing + jitter;
                    let mut wall = vec![true; across as usize];
                    for _ in 0..rng.random_range(1..=2) {
                        let gap = rng.random_range(sc(10.0)..=sc(20.0));
                        let at = rng.random_range(0..(across - gap).max(1));
                        wall[at as usize..(at + gap).min(across) as usize].fill(false);
                    }
                    for (t, &solid) in wall.iter().enumerate() {
                        if !solid {
                            continue;
                        }
                        let t = t as i64;
                        if vertical {
                            g.fill_rect(pos, t, pos + thickness, t + 1, true);
                        } else {
                            g.fill_rect(t, pos, t + 1, pos + thickness, true);
                        }
                    }
                }
            }
            Self::Rooms => rooms(&mut g, rng, sc(3.0), sc(10.0), sc(16.0)),
            Self::Clutter => {
                let target = rng.random_range(0.12..0.20);
                let cells = (w * h) as f64;
                let mut filled = 0.0;
                while filled / cells < target {
                    let side = rng.random_range(sc(3.0)..=sc(7.0));
                    let x = rng.random_range(0..w);
                    let y = rng.random_range(0..h);
                    g.fill_rect(x, y, x + side, y + side, true);
                    filled += (side * side) as f64;
                }
            }
            Self::ParkingLot => parking_lot(&mut g, rng, &sc),
            Self::Warehouse => warehouse(&mut g, rng, &sc),
        }
        g
    }
}

/// Double rows of stalls (back to back) along x between aisles; a stall holds a parked car
/// (the stall less a cell's margin) with probability 0.55–0.85. Stalls and aisles are in cells,
/// not scaled with the map: they are sized for lodestar's default 4×2 car.
fn parking_lot(g: &mut Grid, rng: &mut impl Rng, sc: &impl Fn(f64) -> i64) {
    let (w, h) = (g.width() as i64, g.height() as i64);
    let (stall_w, stall_d) = (3, 6);
    let aisle = rng.random_range(12..=18);
    let margin = sc(12.0);
    let taken = rng.random_range(0.55..0.85);
    // One cross aisle through every double row, somewhere in the middle half, or none.
    let cross = rng.random_bool(0.6).then(|| {
        let at = rng.random_range(w / 4..(3 * w / 4).max(w / 4 + 1));
        (at, at + aisle)
    });
    let mut y = margin;
    while y + 2 * stall_d <= h - margin {
        for side in 0..2 {
            let y0 = y + side * stall_d;
            let mut x = margin;
            while x + stall_w <= w - margin {
                let in_cross = cross.is_some_and(|(a, b)| x + stall_w > a && x < b);
                if !in_cross && rng.random_bool(taken) {
                    g.fill_rect(x + 1, y0 + 1, x + stall_w, y0 + stall_d, true);
                }
                x += stall_w;
            }
        }
        y += 2 * stall_d + aisle;
    }
}

/// Racks along x (or y) separated by aisles, each rack cut by the cross aisles; a few pallets in
/// the aisles. Racks and aisles are in cells, not scaled with the map (sized for the 4×2 car).
fn warehouse(g: &mut Grid, rng: &mut impl Rng, sc: &impl Fn(f64) -> i64) {
    let (w, h) = (g.width() as i64, g.height() as i64);
    let vertical = rng.random_bool(0.5);
    let (along, across) = if vertical { (w, h) } else { (h, w) };
    let rack = rng.random_range(3..=5);
    let aisle = rng.random_range(9..=14);
    let margin = sc(14.0);
    let crosses: Vec<(i64, i64)> = (0..rng.random_range(1..=2))
        .map(|_| {
            let width = rng.random_range(10..=16);
            let at = rng.random_range(margin..(across - margin - width).max(margin + 1));
            (at, at + width)
        })
        .collect();
    let mut fill = |a0: i64, a1: i64, c0: i64, c1: i64| {
        if vertical {
            g.fill_rect(a0, c0, a1, c1, true);
        } else {
            g.fill_rect(c0, a0, c1, a1, true);
        }
    };
    let mut a = margin;
    while a + rack <= along - margin {
        // The rack from one end to the other, less the cross aisles.
        let mut c = margin;
        for &(lo, hi) in crosses.iter().filter(|(lo, _)| *lo > margin) {
            if lo > c {
                fill(a, a + rack, c, lo);
            }
            c = c.max(hi);
        }
        if c < across - margin {
            fill(a, a + rack, c, across - margin);
        }
        a += rack + aisle;
    }
    for _ in 0..rng.random_range(2..=6) {
        let side = rng.random_range(2..=3);
        let (x, y) = (rng.random_range(0..w), rng.random_range(0..h));
        g.fill_rect(x, y, x + side, y + side, true);
    }
}

impl fmt::Display for MapFamily {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for MapFamily {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::EVERY.into_iter().find(|f| f.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Self::EVERY.iter().map(|f| f.name()).collect();
            format!("unknown map family {s:?}; expected one of {}", names.join(", "))
        })
    }
}

/// Which families a dataset draws from: one, or a uniform mix of several.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FamilyMix(pub Vec<MapFamily>);

impl FamilyMix {
    pub fn all() -> Self {
        Self(MapFamily::ALL.to_vec())
    }

    /// The family of one map, drawn from the map's own stream.
    pub fn pick(&self, rng: &mut impl Rng) -> MapFamily {
        self.0[rng.random_range(0..self.0.len())]
    }
}

fn fill_disk(g: &mut Grid, cx: f64, cy: f64, r: f64) {
    let (x0, x1) = ((cx - r).floor() as i64, (cx + r).ceil() as i64);
    let (y0, y1) = ((cy - r).floor() as i64, (cy + r).ceil() as i64);
    for y in y0.max(0)..y1.min(g.height() as i64) {
        for x in x0.max(0)..x1.min(g.width() as i64) {
            let (px, py) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
            if px * px + py * py <= r * r {
                g.set(x as u32, y as u32, true);
            }
        }
    }
}

/// Rooms on an `nx × ny` lattice; a random spanning tree of doors keeps every room reachable,
/// and a few extra doors make loops.
fn rooms(g: &mut Grid, rng: &mut impl Rng, wall: i64, door_min: i64, door_max: i64) {
    let (w, h) = (g.width() as i64, g.height() as i64);
    let nx = rng.random_range(2..=4i64);
    let ny = rng.random_range(2..=4i64);
    let xs: Vec<i64> = (0..=nx).map(|i| i * (w - wall) / nx).collect();
    let ys: Vec<i64> = (0..=ny).map(|j| j * (h - wall) / ny).collect();
    // Interior walls only: the map border is already an obstacle to planners.
    for &x in &xs[1..nx as usize] {
        g.fill_rect(x, 0, x + wall, h, true);
    }
    for &y in &ys[1..ny as usize] {
        g.fill_rect(0, y, w, y + wall, true);
    }
    // Randomised Kruskal over room adjacencies.
    let room = |i: i64, j: i64| (j * nx + i) as usize;
    let mut parent: Vec<usize> = (0..(nx * ny) as usize).collect();
    fn find(p: &mut [usize], mut a: usize) -> usize {
        while p[a] != a {
            p[a] = p[p[a]];
            a = p[a];
        }
        a
    }
    let mut edges = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            if i + 1 < nx {
                edges.push((i, j, true));
            }
            if j + 1 < ny {
                edges.push((i, j, false));
            }
        }
    }
    for k in (1..edges.len()).rev() {
        edges.swap(k, rng.random_range(0..=k));
    }
    for (i, j, east) in edges {
        let (a, b) = (room(i, j), if east { room(i + 1, j) } else { room(i, j + 1) });
        let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
        let extra = rng.random_bool(0.3);
        if ra == rb && !extra {
            continue;
        }
        parent[ra] = rb;
        let door = rng.random_range(door_min..=door_max);
        if east {
            // Door in the vertical wall at xs[i+1], within room row j.
            let (lo, hi) = (ys[j as usize] + wall, ys[j as usize + 1]);
            let at = rng.random_range(lo..(hi - door).max(lo + 1));
            let x = xs[i as usize + 1];
            g.fill_rect(x, at, x + wall, at + door, false);
        } else {
            let (lo, hi) = (xs[i as usize] + wall, xs[i as usize + 1]);
            let at = rng.random_range(lo..(hi - door).max(lo + 1));
            let y = ys[j as usize + 1];
            g.fill_rect(at, y, at + door, y + wall, false);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;

    #[test]
    fn every_family_is_seeded_and_mostly_connected() {
        for family in MapFamily::EVERY {
            for seed in 0..20 {
                let a = family.generate(201, 201, &mut stream(seed, &[1]));
                let b = family.generate(201, 201, &mut stream(seed, &[1]));
                assert_eq!(a, b, "{family} seed {seed} not reproducible");
                let frac = a.obstacle_fraction();
                assert!((0.02..0.6).contains(&frac), "{family} seed {seed}: obstacle fraction {frac}");
                let comps = a.components();
                let largest = comps.sizes().iter().max().copied().unwrap_or(0);
                assert!(
                    largest as f64 >= 0.6 * a.free_cell_count() as f64,
                    "{family} seed {seed}: largest component only {largest} of {}",
                    a.free_cell_count()
                );
            }
        }
    }

    #[test]
    fn family_names_round_trip() {
        for f in MapFamily::EVERY {
            assert_eq!(f.name().parse::<MapFamily>().unwrap(), f);
        }
        assert!("nope".parse::<MapFamily>().is_err());
    }
}

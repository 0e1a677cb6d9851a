//! The robot a query plans for: a point, or a car with a rectangular footprint, a minimum turning
//! radius and a motion model.

use super::steer::Motion;
use lodestar_world::Pose;
use serde::{Deserialize, Serialize};

/// Where the car's pose sits on its footprint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Reference {
    /// The centre of the rectangle.
    #[default]
    Centre,
    /// The middle of the rear edge: a rear axle with no rear overhang, as on a forklift.
    RearAxle,
}

impl Reference {
    pub fn name(self) -> &'static str {
        match self {
            Self::Centre => "centre",
            Self::RearAxle => "rear-axle",
        }
    }
}

/// A car-like robot: a `length × width` rectangle (cells) placed by its reference point, a
/// minimum turning radius (cells) and a motion model. Its path length is the length travelled
/// by the reference point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Car {
    pub length: f64,
    pub width: f64,
    pub reference: Reference,
    pub turning_radius: f64,
    pub motion: Motion,
}

impl Default for Car {
    /// The set-up of lodestar's car benchmarks: 4×2 cells, centred, radius 8, Reeds–Shepp.
    fn default() -> Self {
        Self { length: 4.0, width: 2.0, reference: Reference::Centre, turning_radius: 8.0, motion: Motion::ReedsShepp }
    }
}

/// A robot parameter that cannot be planned with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    #[error("`{field}` must be a positive number of cells, got {value}")]
    NotPositive { field: &'static str, value: f64 },
    #[error("the {length}×{width} footprint does not fit the {map_width}×{map_height} map")]
    LargerThanMap { length: f64, width: f64, map_width: u32, map_height: u32 },
    #[error("the {which} pose {pose} puts the footprint on an obstacle or off the map")]
    PoseBlocked { which: &'static str, pose: Pose },
    #[error("footprint `{0}`: expected LENGTHxWIDTH in cells, e.g. 4x2")]
    BadFootprint(String),
}

impl Car {
    /// Checks the parameters on their own (positive, finite).
    pub fn validate(&self) -> Result<(), RobotError> {
        for (field, value) in [("length", self.length), ("width", self.width), ("turning_radius", self.turning_radius)]
        {
            if !(value.is_finite() && value > 0.0) {
                return Err(RobotError::NotPositive { field, value });
            }
        }
        Ok(())
    }

    /// Checks the parameters against a map of `width × height` cells.
    pub fn validate_for(&self, width: u32, height: u32) -> Result<(), RobotError> {
        self.validate()?;
        let diagonal_fits = self.length.max(self.width) < (width.min(height)) as f64;
        if !diagonal_fits {
            return Err(RobotError::LargerThanMap {
                length: self.length,
                width: self.width,
                map_width: width,
                map_height: height,
            });
        }
        Ok(())
    }

    /// The rectangle in the car's frame (x forward, y left): `(back, front, half width)`, so it
    /// spans `[-back, front] × [-half, half]`.
    pub fn extents(&self) -> (f64, f64, f64) {
        match self.reference {
            Reference::Centre => (self.length / 2.0, self.length / 2.0, self.width / 2.0),
            Reference::RearAxle => (0.0, self.length, self.width / 2.0),
        }
    }

    /// The farthest any footprint point lies from the reference point.
    pub fn outer_radius(&self) -> f64 {
        let (back, front, half) = self.extents();
        back.max(front).hypot(half)
    }

    /// The footprint's four corners at `pose`, counter-clockwise from rear right, grown by
    /// `margin` on every side.
    pub fn corners(&self, pose: Pose, margin: f64) -> [lodestar_world::Point; 4] {
        let (back, front, half) = self.extents();
        let (b, f, h) = (back + margin, front + margin, half + margin);
        let (s, c) = pose.theta.sin_cos();
        let at = |u: f64, v: f64| lodestar_world::Point::new(pose.x + c * u - s * v, pose.y + s * u + c * v);
        [at(-b, -h), at(f, -h), at(f, h), at(-b, h)]
    }

    /// Parses a footprint `LENGTHxWIDTH` (e.g. `4x2`).
    pub fn parse_footprint(text: &str) -> Result<(f64, f64), RobotError> {
        let bad = || RobotError::BadFootprint(text.to_string());
        let (l, w) = text.split_once(['x', 'X', '×']).ok_or_else(bad)?;
        let (l, w) = (l.trim().parse::<f64>().map_err(|_| bad())?, w.trim().parse::<f64>().map_err(|_| bad())?);
        Ok((l, w))
    }
}

impl lodestar_world::Classify for RobotError {
    fn kind(&self) -> lodestar_world::ErrorKind {
        lodestar_world::ErrorKind::BadInput
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_parameters_are_named() {
        let car = Car { turning_radius: 0.0, ..Car::default() };
        assert_eq!(car.validate(), Err(RobotError::NotPositive { field: "turning_radius", value: 0.0 }));
        let car = Car { width: f64::NAN, ..Car::default() };
        assert!(matches!(car.validate(), Err(RobotError::NotPositive { field: "width", .. })));
        let huge = Car { length: 300.0, ..Car::default() };
        let err = huge.validate_for(201, 201).unwrap_err();
        assert!(err.to_string().contains("does not fit the 201×201 map"), "{err}");
        assert_eq!(Car::parse_footprint("4x2"), Ok((4.0, 2.0)));
        assert!(Car::parse_footprint("4").is_err());
    }

    #[test]
    fn corners_follow_the_reference() {
        let car = Car::default();
        let c = car.corners(Pose::new(10.0, 10.0, 0.0), 0.0);
        assert_eq!((c[0].x, c[0].y, c[2].x, c[2].y), (8.0, 9.0, 12.0, 11.0));
        let rear = Car { reference: Reference::RearAxle, ..car };
        let c = rear.corners(Pose::new(10.0, 10.0, std::f64::consts::FRAC_PI_2), 0.0);
        assert!((c[2].y - 14.0).abs() < 1e-12, "the front is 4 cells ahead: {c:?}");
    }
}

//! Model presets: named widths of PathGAN's architecture, and the fast generator.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// A named width. `paper` is PathGAN 2.0's (G 21,231,827, D_map 2,851,476, D_point 2,852,148
/// parameters).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// h = 64: the paper's model.
    Paper,
    /// h = 16: trains on a CPU in under an hour.
    Small,
    /// h = 8: for tests and CI.
    Tiny,
    /// The shallow generator of `model::FastGenerator` at base width 8, for ≤ 2 ms a query on
    /// one core, with `tiny`'s discriminators.
    Fast,
}

impl Preset {
    pub const ALL: [Preset; 4] = [Self::Paper, Self::Small, Self::Tiny, Self::Fast];

    pub fn width(self) -> usize {
        match self {
            Self::Paper => 64,
            Self::Small => 16,
            Self::Tiny | Self::Fast => 8,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Small => "small",
            Self::Tiny => "tiny",
            Self::Fast => "fast",
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("unknown preset {s:?}; expected paper, small, tiny or fast"))
    }
}

use lodestar_world::Repair;

/// `[model]` of the pipeline config: which network, and how its images are drawn and read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelConfig {
    pub preset: Preset,
    /// Radius in model pixels of the start and goal discs of the point image.
    pub point_radius: u32,
    /// A generated pixel is in the region when its mean red and blue is below this (in [-1, 1]).
    pub threshold: f32,
    /// Post-processing of the thresholded region before a planner samples it.
    #[serde(default)]
    pub repair: Repair,
    /// What the condition image shows of a task. Left out of the serialised form when it is
    /// `point`, so point configs and checkpoints keep their bytes and hashes.
    #[serde(default, skip_serializing_if = "Conditioning::is_point")]
    pub conditioning: Conditioning,
}

/// What the generator and the point discriminator are told of a task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Conditioning {
    /// Start and goal discs (the paper's point image).
    #[default]
    Point,
    /// The discs with a mark along each heading (`raster::poses_image`): a car's start and goal
    /// poses. Trains on car datasets only (`generation.robot = "car"`).
    Pose,
}

impl Conditioning {
    pub fn is_point(&self) -> bool {
        *self == Self::Point
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Point => "point",
            Self::Pose => "pose",
        }
    }
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            preset: Preset::Small,
            point_radius: 1,
            threshold: 0.0,
            repair: Repair::None,
            conditioning: Conditioning::Point,
        }
    }
}

impl ModelConfig {
    /// The first key out of range: (key, value, what was expected).
    pub fn check(&self) -> Result<(), (&'static str, String, &'static str)> {
        if self.point_radius > 8 {
            return Err(("model.point_radius", self.point_radius.to_string(), "0..=8 pixels"));
        }
        if !(-1.0..=1.0).contains(&self.threshold) {
            return Err(("model.threshold", self.threshold.to_string(), "a value in [-1, 1]"));
        }
        Ok(())
    }
}

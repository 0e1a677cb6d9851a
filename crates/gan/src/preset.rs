//! Model presets: named widths of the one architecture.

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
}

impl Preset {
    pub const ALL: [Preset; 3] = [Self::Paper, Self::Small, Self::Tiny];

    pub fn width(self) -> usize {
        match self {
            Self::Paper => 64,
            Self::Small => 16,
            Self::Tiny => 8,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::Small => "small",
            Self::Tiny => "tiny",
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
            .ok_or_else(|| format!("unknown preset {s:?}; expected paper, small or tiny"))
    }
}

//! The three networks together, each in its own variable map (its own checkpoint file and its
//! own optimiser), so no step can touch another network's weights.

use crate::init::SeededVarMap;
use crate::model::{Discriminator, DiscriminatorKind, Generator};
use crate::preset::Preset;
use candle_core::{DType, Device, Result, Var};
use candle_nn::{VarBuilder, VarMap};

/// One network and its variables.
#[derive(Clone)]
pub struct Net<M> {
    pub model: M,
    pub vars: VarMap,
}

impl<M> std::fmt::Debug for Net<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Net").field("parameters", &parameter_count(&self.vars)).finish()
    }
}

/// Variables an optimiser may update: everything but BatchNorm running statistics, which the
/// forward pass updates itself.
pub fn trainable(vars: &VarMap) -> Vec<Var> {
    named_trainable(vars).into_iter().map(|(_, v)| v).collect()
}

/// [`trainable`] with the variables' names, sorted by name (an optimiser's state is keyed by them).
pub fn named_trainable(vars: &VarMap) -> Vec<(String, Var)> {
    let data = vars.data().lock().expect("var map lock");
    let mut named: Vec<(String, Var)> =
        data.iter().filter(|(n, _)| !is_running_stat(n)).map(|(n, v)| (n.clone(), v.clone())).collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    named
}

pub fn is_running_stat(name: &str) -> bool {
    name.ends_with("running_mean") || name.ends_with("running_var")
}

/// Parameters (trainable elements) of a variable map.
pub fn parameter_count(vars: &VarMap) -> usize {
    trainable(vars).iter().map(|v| v.elem_count()).sum()
}

/// Generator, map discriminator and point discriminator.
#[derive(Debug, Clone)]
pub struct Gan {
    pub preset: Preset,
    pub generator: Net<Generator>,
    pub d_map: Net<Discriminator>,
    pub d_point: Net<Discriminator>,
}

impl Gan {
    /// Freshly initialised networks in f32; the same seed gives the same weights.
    pub fn new(preset: Preset, seed: u64, device: &Device) -> Result<Self> {
        Self::new_with_dtype(preset, seed, device, DType::F32)
    }

    /// [`Gan::new`] in another float type (f64 serves exact comparisons in tests).
    pub fn new_with_dtype(preset: Preset, seed: u64, device: &Device, dtype: DType) -> Result<Self> {
        let w = preset.width();
        let build = |network: u64| {
            let vars = VarMap::new();
            let vb = VarBuilder::from_backend(
                Box::new(SeededVarMap::new(vars.clone(), seed, network)),
                dtype,
                device.clone(),
            );
            (vars, vb)
        };
        let (gv, gvb) = build(0);
        let (mv, mvb) = build(1);
        let (pv, pvb) = build(2);
        Ok(Self {
            preset,
            generator: Net {
                model: match preset {
                    Preset::Fast => Generator::fast(w, gvb)?,
                    _ => Generator::new(w, gvb)?,
                },
                vars: gv,
            },
            d_map: Net { model: Discriminator::new(DiscriminatorKind::Map, w, mvb)?, vars: mv },
            d_point: Net { model: Discriminator::new(DiscriminatorKind::Point, w, pvb)?, vars: pv },
        })
    }

    /// Writes `generator.safetensors`, `d_map.safetensors` and `d_point.safetensors` into `dir`,
    /// each with `__metadata__` (preset, width, step, config hash), atomically.
    pub fn save(
        &self,
        dir: &std::path::Path,
        step: u64,
        config_hash: &str,
    ) -> std::result::Result<(), crate::CheckpointError> {
        let meta = std::collections::BTreeMap::from([
            ("preset".to_owned(), self.preset.name().to_owned()),
            ("width".to_owned(), self.preset.width().to_string()),
            ("step".to_owned(), step.to_string()),
            ("config_hash".to_owned(), config_hash.to_owned()),
        ]);
        for (file, vars) in self.files() {
            crate::checkpoint::save(vars, &dir.join(file), &meta)?;
        }
        Ok(())
    }

    /// Loads the three files of [`Gan::save`]; each must be of this preset and complete.
    pub fn load(&self, dir: &std::path::Path) -> std::result::Result<(), crate::CheckpointError> {
        for (file, vars) in self.files() {
            crate::checkpoint::load(vars, &dir.join(file), self.preset)?;
        }
        Ok(())
    }

    fn files(&self) -> [(&'static str, &VarMap); 3] {
        [
            (lodestar_checkpoint::GENERATOR, &self.generator.vars),
            (lodestar_checkpoint::MAP_DISCRIMINATOR, &self.d_map.vars),
            (lodestar_checkpoint::POINT_DISCRIMINATOR, &self.d_point.vars),
        ]
    }

    /// Parameter counts (G, D_map, D_point).
    pub fn parameter_counts(&self) -> (usize, usize, usize) {
        (parameter_count(&self.generator.vars), parameter_count(&self.d_map.vars), parameter_count(&self.d_point.vars))
    }
}

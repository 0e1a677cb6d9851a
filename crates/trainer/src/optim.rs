//! Adam (β1, β2, ε; no weight decay), written here because Candle's `AdamW` keeps its moments
//! private: exact resume needs them saved and restored. The update is Candle's `AdamW` with
//! weight decay 0: `θ ← θ − lr · m̂ / (√v̂ + ε)`.

use crate::config::TrainingConfig;
use crate::train::TrainError;
use candle_core::Device;
use candle_core::{Result, Tensor, Var};
use lodestar_gan::{Gan, named_trainable};
use std::collections::HashMap;
use std::path::Path;

/// Adam over named variables, with its moments and step count.
#[derive(Debug)]
pub struct Adam {
    params: Vec<(String, Var)>,
    exp_avg: Vec<Tensor>,
    exp_avg_sq: Vec<Tensor>,
    step: u64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Adam {
    pub fn new(params: Vec<(String, Var)>, beta1: f64, beta2: f64, eps: f64) -> Result<Self> {
        let zeros = |p: &[(String, Var)]| p.iter().map(|(_, v)| v.zeros_like()).collect::<Result<Vec<_>>>();
        Ok(Self { exp_avg: zeros(&params)?, exp_avg_sq: zeros(&params)?, params, step: 0, beta1, beta2, eps })
    }

    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// Back-propagates `loss` and takes one step at learning rate `lr`. Variables without a
    /// gradient keep their value and moments.
    pub fn backward_step(&mut self, loss: &Tensor, lr: f64) -> Result<()> {
        let grads = loss.backward()?;
        self.step += 1;
        let t = self.step as i32;
        let (b1, b2) = (self.beta1, self.beta2);
        let (bc1, bc2) = (1.0 - b1.powi(t), 1.0 - b2.powi(t));
        for (i, (_, var)) in self.params.iter().enumerate() {
            // Detached: a gradient's op history reaches back through the whole forward pass,
            // and moments that kept it would keep every step's activations alive.
            let Some(g) = grads.get(var.as_tensor()).map(Tensor::detach) else { continue };
            let m = ((&self.exp_avg[i] * b1)? + (&g * (1.0 - b1))?)?;
            let v = ((&self.exp_avg_sq[i] * b2)? + (g.sqr()? * (1.0 - b2))?)?;
            let update = ((&m / bc1)? / ((&v / bc2)?.sqrt()? + self.eps)?)?;
            var.set(&var.as_tensor().sub(&(update * lr)?)?)?;
            self.exp_avg[i] = m;
            self.exp_avg_sq[i] = v;
        }
        Ok(())
    }

    /// The state as named tensors: `<prefix>.<param>.exp_avg`, `<prefix>.<param>.exp_avg_sq`.
    pub fn state(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.params.len());
        for (i, (name, _)) in self.params.iter().enumerate() {
            out.push((format!("{prefix}.{name}.exp_avg"), self.exp_avg[i].clone()));
            out.push((format!("{prefix}.{name}.exp_avg_sq"), self.exp_avg_sq[i].clone()));
        }
        out
    }

    /// Restores [`Adam::state`]; every moment must be present with its parameter's shape and
    /// float type (an f64 moment for an f32 parameter once loaded and failed at the first step).
    pub fn restore(
        &mut self,
        prefix: &str,
        tensors: &HashMap<String, Tensor>,
        step: u64,
    ) -> std::result::Result<(), String> {
        for (i, (name, var)) in self.params.iter().enumerate() {
            for (kind, slot) in [("exp_avg", &mut self.exp_avg[i]), ("exp_avg_sq", &mut self.exp_avg_sq[i])] {
                let key = format!("{prefix}.{name}.{kind}");
                let t = tensors.get(&key).ok_or_else(|| format!("tensor `{key}` is missing"))?;
                if t.dims() != var.dims() {
                    return Err(format!("tensor `{key}` has shape {:?}, expected {:?}", t.dims(), var.dims()));
                }
                if t.dtype() != var.dtype() {
                    return Err(format!(
                        "tensor `{key}` is {:?}, expected {:?} like its parameter",
                        t.dtype(),
                        var.dtype()
                    ));
                }
                *slot = t.to_device(var.device()).map_err(|e| format!("tensor `{key}`: {e}"))?;
            }
        }
        self.step = step;
        Ok(())
    }
}

/// The Adam optimisers of the three networks, saved to and restored from one safetensors file
/// with their step counts.
pub(crate) struct Optimisers {
    pub(crate) g: Adam,
    pub(crate) m: Adam,
    pub(crate) p: Adam,
}

impl Optimisers {
    pub(crate) fn new(gan: &Gan, t: &TrainingConfig) -> candle_core::Result<Self> {
        let adam = |vars| Adam::new(named_trainable(vars), t.beta1, t.beta2, t.eps);
        Ok(Self { g: adam(&gan.generator.vars)?, m: adam(&gan.d_map.vars)?, p: adam(&gan.d_point.vars)? })
    }

    pub(crate) fn save(&self, path: &Path) -> std::result::Result<(), String> {
        let mut named = self.g.state("generator");
        named.extend(self.m.state("d_map"));
        named.extend(self.p.state("d_point"));
        named.sort_by(|a, b| a.0.cmp(&b.0));
        let meta = HashMap::from([
            ("generator_step".to_owned(), self.g.step_count().to_string()),
            ("d_map_step".to_owned(), self.m.step_count().to_string()),
            ("d_point_step".to_owned(), self.p.step_count().to_string()),
        ]);
        let bytes = safetensors::serialize(named.iter().map(|(n, t)| (n.as_str(), t)), Some(meta))
            .map_err(|e| e.to_string())?;
        let bytes = lodestar_gan::checkpoint::canonical_header(bytes);
        lodestar_world::atomic_write(path, &bytes).map_err(|e| format!("{}: {e}", path.display()))
    }

    pub(crate) fn load(
        &mut self,
        path: &Path,
        steps: [u64; 3],
        device: &Device,
    ) -> std::result::Result<(), TrainError> {
        let meta_err = |message: String| TrainError::Meta { path: path.to_owned(), message };
        let tensors = candle_core::safetensors::load(path, device).map_err(|e| meta_err(e.to_string()))?;
        self.g.restore("generator", &tensors, steps[0]).map_err(meta_err)?;
        self.m.restore("d_map", &tensors, steps[1]).map_err(meta_err)?;
        self.p.restore("d_point", &tensors, steps[2]).map_err(meta_err)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use candle_nn::{AdamW, Optimizer, ParamsAdamW};

    #[test]
    fn matches_candle_adamw_without_weight_decay() {
        let dev = Device::Cpu;
        let init = Tensor::new(&[[0.5f32, -1.0], [2.0, 0.1]], &dev).unwrap();
        let (a, b) = (Var::from_tensor(&init).unwrap(), Var::from_tensor(&init).unwrap());
        let mut ours = Adam::new(vec![("w".into(), a.clone())], 0.5, 0.99, 1e-8).unwrap();
        let params = ParamsAdamW { lr: 1e-2, beta1: 0.5, beta2: 0.99, eps: 1e-8, weight_decay: 0.0 };
        let mut theirs = AdamW::new(vec![b.clone()], params).unwrap();
        for _ in 0..5 {
            ours.backward_step(&a.as_tensor().sqr().unwrap().sum_all().unwrap(), 1e-2).unwrap();
            theirs.backward_step(&b.as_tensor().sqr().unwrap().sum_all().unwrap()).unwrap();
        }
        let d = (a.as_tensor() - b.as_tensor()).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(d < 1e-6, "{d}");
        let moved = (a.as_tensor() - &init).unwrap().abs().unwrap().min_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(moved > 1e-3);
    }

    #[test]
    fn moments_of_another_float_type_are_refused_at_load() {
        let dev = Device::Cpu;
        let w = Var::from_tensor(&Tensor::new(&[1.0f32, 2.0], &dev).unwrap()).unwrap();
        let mut adam = Adam::new(vec![("w".into(), w)], 0.5, 0.99, 1e-8).unwrap();
        let f64s = Tensor::new(&[0.0f64, 0.0], &dev).unwrap();
        let tensors: HashMap<String, Tensor> =
            [("g.w.exp_avg".to_owned(), f64s.clone()), ("g.w.exp_avg_sq".to_owned(), f64s)].into_iter().collect();
        let e = adam.restore("g", &tensors, 3).unwrap_err();
        assert!(e.contains("g.w.exp_avg") && e.contains("F64") && e.contains("F32"), "{e}");
    }

    #[test]
    fn state_round_trips_and_names_missing_tensors() {
        let dev = Device::Cpu;
        let v = Var::from_tensor(&Tensor::new(&[1f32, 2.0], &dev).unwrap()).unwrap();
        let mut adam = Adam::new(vec![("w".into(), v.clone())], 0.5, 0.99, 1e-8).unwrap();
        adam.backward_step(&v.as_tensor().sqr().unwrap().sum_all().unwrap(), 0.1).unwrap();
        let state: HashMap<String, Tensor> = adam.state("g").into_iter().collect();
        let mut other = Adam::new(vec![("w".into(), v.clone())], 0.5, 0.99, 1e-8).unwrap();
        other.restore("g", &state, adam.step_count()).unwrap();
        assert_eq!(other.state("g")[0].1.to_vec1::<f32>().unwrap(), adam.state("g")[0].1.to_vec1::<f32>().unwrap());
        let e = other.restore("d", &state, 1).unwrap_err();
        assert!(e.contains("d.w.exp_avg"), "{e}");
    }
}

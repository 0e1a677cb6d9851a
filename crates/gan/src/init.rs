//! Seeded parameter initialisation: Candle cannot seed its CPU RNG, so every initial weight is
//! drawn from a ChaCha stream here and the same seed gives the same weights.

use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use candle_nn::init::NormalOrUniform;
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarMap};
use lodestar_world::rng::StreamRng;
use rand::Rng;
use std::sync::Mutex;

/// Stream tag of initial weights ("gan").
const GAN_STREAM: u64 = 0x0067_616e;

/// A `VarBuilder` backend that creates variables in a [`VarMap`] from a seeded stream, in the
/// order the model asks for them (the module tree's construction order, which is fixed).
pub struct SeededVarMap {
    map: VarMap,
    rng: Mutex<StreamRng>,
}

impl std::fmt::Debug for SeededVarMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SeededVarMap").finish_non_exhaustive()
    }
}

impl SeededVarMap {
    pub fn new(map: VarMap, seed: u64, network: u64) -> Self {
        Self { map, rng: Mutex::new(lodestar_world::rng::stream(seed, &[GAN_STREAM, network])) }
    }
}

fn draw(rng: &mut StreamRng, shape: &Shape, init: Init) -> Vec<f32> {
    let n = shape.elem_count();
    let uniform = |rng: &mut StreamRng, lo: f64, up: f64| (0..n).map(|_| rng.random_range(lo..up) as f32).collect();
    let normal = |rng: &mut StreamRng, mean: f64, std: f64| {
        // Box–Muller: two uniforms per pair of normals.
        let mut out = Vec::with_capacity(n + 1);
        while out.len() < n {
            let (u1, u2): (f64, f64) = (rng.random::<f64>().max(f64::MIN_POSITIVE), rng.random());
            let r = (-2.0 * u1.ln()).sqrt();
            out.push((mean + std * r * (std::f64::consts::TAU * u2).cos()) as f32);
            out.push((mean + std * r * (std::f64::consts::TAU * u2).sin()) as f32);
        }
        out.truncate(n);
        out
    };
    match init {
        Init::Const(v) => vec![v as f32; n],
        Init::Uniform { lo, up } => uniform(rng, lo, up),
        Init::Randn { mean, stdev } => normal(rng, mean, stdev),
        Init::Kaiming { dist, fan, non_linearity } => {
            let std = non_linearity.gain() / (fan.for_shape(shape) as f64).sqrt();
            match dist {
                NormalOrUniform::Uniform => {
                    let bound = 3f64.sqrt() * std;
                    uniform(rng, -bound, bound)
                }
                NormalOrUniform::Normal => normal(rng, 0.0, std),
            }
        }
    }
}

impl SimpleBackend for SeededVarMap {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        let mut data = self.map.data().lock().expect("var map lock");
        if let Some(v) = data.get(name) {
            if v.shape() != &s {
                candle_core::bail!("variable {name}: shape {:?}, asked for {s:?}", v.shape());
            }
            return Ok(v.as_tensor().clone());
        }
        let values = draw(&mut self.rng.lock().expect("rng lock"), &s, h);
        let var = Var::from_tensor(&Tensor::from_vec(values, s, dev)?.to_dtype(dtype)?)?;
        let t = var.as_tensor().clone();
        data.insert(name.to_owned(), var);
        Ok(t)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> Result<Tensor> {
        candle_core::bail!("variable {name} must be created with a shape")
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.map.data().lock().expect("var map lock").contains_key(name)
    }
}

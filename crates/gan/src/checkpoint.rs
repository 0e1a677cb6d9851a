//! Network weights as safetensors files with `__metadata__` (preset, width, step, config hash),
//! BatchNorm running statistics included, written atomically; loading checks every tensor.

use crate::preset::Preset;
use candle_core::{DType, Tensor};
use candle_nn::VarMap;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a safetensors file: {message}")]
    Format { path: PathBuf, message: String },
    #[error("{path}: made for preset {found:?}, this model is {expected}")]
    Preset { path: PathBuf, found: String, expected: Preset },
    #[error("{path}: tensor `{name}` is missing")]
    Missing { path: PathBuf, name: String },
    #[error("{path}: tensor `{name}` has shape {found:?}, the model needs {expected:?}")]
    Shape { path: PathBuf, name: String, found: Vec<usize>, expected: Vec<usize> },
    #[error("{path}: tensor `{name}` is {found}, expected F32")]
    Dtype { path: PathBuf, name: String, found: String },
    #[error("{path}: {source}")]
    Candle { path: PathBuf, source: candle_core::Error },
    #[error(transparent)]
    Meta(#[from] lodestar_checkpoint::MetaError),
}

/// What inference and reports read of a checkpoint's `meta.json`: the model config the generator
/// was trained with, checked; the training config, the loader's position and the pipeline config
/// stay raw JSON for callers that want a key of them (the evaluator's region target). The trainer
/// reads the same file with those parts typed.
pub type ModelMeta = lodestar_checkpoint::Meta<crate::ModelConfig>;

impl lodestar_checkpoint::Checked for crate::ModelConfig {
    fn check(&self) -> Result<(), String> {
        crate::ModelConfig::check(self)
            .map_err(|(key, value, expected)| format!("`{key}` = {value}: expected {expected}"))
    }
}

/// Writes every variable of `vars` (sorted by name) with `metadata` (which must include
/// `preset`), through a temporary file and a rename.
pub fn save(vars: &VarMap, path: &Path, metadata: &BTreeMap<String, String>) -> Result<(), CheckpointError> {
    let data = vars.data().lock().expect("var map lock");
    let mut named: Vec<(String, Tensor)> = data.iter().map(|(n, v)| (n.clone(), v.as_tensor().clone())).collect();
    drop(data);
    named.sort_by(|a, b| a.0.cmp(&b.0));
    let info: HashMap<String, String> = metadata.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    let bytes = safetensors::serialize(named.iter().map(|(n, t)| (n.as_str(), t)), Some(info))
        .map_err(|e| CheckpointError::Format { path: path.to_owned(), message: e.to_string() })?;
    let bytes = canonical_header(bytes);
    lodestar_world::atomic_write(path, &bytes).map_err(|source| CheckpointError::Io { path: path.to_owned(), source })
}

/// Rewrites a safetensors file's JSON header with its keys sorted. `safetensors` serialises
/// the metadata from a `HashMap`, so the same checkpoint could come out in different bytes;
/// sorted, equal checkpoints are equal files. Offsets are relative to the data, so only the
/// header changes (padded with spaces to 8 bytes, as the format asks).
pub fn canonical_header(bytes: Vec<u8>) -> Vec<u8> {
    let Some(len) = bytes.get(..8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")) as usize) else {
        return bytes;
    };
    let Some(Ok(header)) = bytes.get(8..8 + len).map(serde_json::from_slice::<serde_json::Value>) else {
        return bytes;
    };
    // serde_json's map is a BTreeMap (no `preserve_order`): keys come out sorted.
    let mut json = serde_json::to_vec(&header).expect("JSON value serialises");
    while !json.len().is_multiple_of(8) {
        json.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + json.len() + bytes.len() - 8 - len);
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&bytes[8 + len..]);
    out
}

/// Loads `path` into `vars`: the file's preset must be `preset`, and every variable must be
/// present with its shape. Returns the file's metadata.
pub fn load(vars: &VarMap, path: &Path, preset: Preset) -> Result<BTreeMap<String, String>, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io { path: path.to_owned(), source })?;
    let format = |message: String| CheckpointError::Format { path: path.to_owned(), message };
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| format(e.to_string()))?;
    let metadata: BTreeMap<String, String> =
        header.metadata().clone().map(|m| m.into_iter().collect()).unwrap_or_default();
    let found = metadata.get("preset").cloned().unwrap_or_default();
    if found != preset.name() {
        return Err(CheckpointError::Preset { path: path.to_owned(), found, expected: preset });
    }
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| format(e.to_string()))?;
    let data = vars.data().lock().expect("var map lock");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let view =
            st.tensor(name).map_err(|_| CheckpointError::Missing { path: path.to_owned(), name: name.clone() })?;
        if view.shape() != var.dims() {
            return Err(CheckpointError::Shape {
                path: path.to_owned(),
                name: name.clone(),
                found: view.shape().to_vec(),
                expected: var.dims().to_vec(),
            });
        }
        if view.dtype() != safetensors::Dtype::F32 {
            return Err(CheckpointError::Dtype {
                path: path.to_owned(),
                name: name.clone(),
                found: format!("{:?}", view.dtype()),
            });
        }
        let t = Tensor::from_raw_buffer(view.data(), DType::F32, view.shape(), var.device())
            .map_err(|source| CheckpointError::Candle { path: path.to_owned(), source })?;
        var.set(&t).map_err(|source| CheckpointError::Candle { path: path.to_owned(), source })?;
    }
    Ok(metadata)
}

impl lodestar_world::Classify for CheckpointError {
    /// A checkpoint that does not load will not load on a retry either.
    fn kind(&self) -> lodestar_world::ErrorKind {
        lodestar_world::ErrorKind::BadInput
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_checkpoints_are_equal_bytes() {
        let dev = candle_core::Device::Cpu;
        let vars = VarMap::new();
        vars.get((2, 3), "b.w", candle_nn::Init::Const(1.0), DType::F32, &dev).unwrap();
        vars.get(4, "a.w", candle_nn::Init::Const(2.0), DType::F32, &dev).unwrap();
        let meta: BTreeMap<String, String> = (0..16).map(|i| (format!("k{i}"), i.to_string())).collect();
        let dir = tempfile::tempdir().unwrap();
        let files: Vec<Vec<u8>> = (0..4)
            .map(|i| {
                let p = dir.path().join(format!("{i}.safetensors"));
                save(&vars, &p, &meta).unwrap();
                std::fs::read(p).unwrap()
            })
            .collect();
        assert!(files.windows(2).all(|w| w[0] == w[1]));
        let st = safetensors::SafeTensors::deserialize(&files[0]).unwrap();
        assert_eq!(st.tensor("b.w").unwrap().shape(), &[2, 3]);
    }
}

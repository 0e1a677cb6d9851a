//! Lodestar's Candle GAN against an independent PyTorch implementation (tests/python/
//! gan_reference.py) that loads lodestar's safetensors files by name, on the tiny preset:
//! - in f32, the same outputs in eval mode within 1e-4;
//! - in f64 (where summation order no longer hides a structural difference), the same outputs
//!   and the same gradients of one training loss, in train mode, within 1e-7 relative.

use candle_core::{DType, Device, Tensor};
use lodestar_gan::*;
use rand::Rng;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

fn write(path: &Path, tensors: &[(String, Tensor)]) {
    let bytes = safetensors::serialize(tensors.iter().map(|(n, t)| (n.as_str(), t)), None).unwrap();
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn candle_model_matches_pytorch_in_f32_and_f64() {
    for dtype in [DType::F32, DType::F64] {
        compare(dtype);
    }
}

fn compare(dtype: DType) {
    let dev = Device::Cpu;
    let dir = tempfile::tempdir().unwrap();
    let gan = Gan::new_with_dtype(Preset::Tiny, 11, &dev, dtype).unwrap();
    // Make every part matter: attention switched on, BatchNorm statistics away from (0, 1).
    let mut rng = lodestar_world::rng::stream(5, &[]);
    for vars in [&gan.generator.vars, &gan.d_map.vars, &gan.d_point.vars] {
        for (name, v) in vars.data().lock().unwrap().iter() {
            let n = v.elem_count();
            let values: Option<Vec<f32>> = if name.ends_with("gamma") {
                Some(vec![rng.random_range(0.2f32..0.6)])
            } else if name.ends_with("running_mean") {
                Some((0..n).map(|_| rng.random_range(-0.3f32..0.3)).collect())
            } else if name.ends_with("running_var") {
                Some((0..n).map(|_| rng.random_range(1.0f32..2.0)).collect())
            } else {
                None
            };
            if let Some(values) = values {
                v.set(&Tensor::from_vec(values, v.shape(), &dev).unwrap().to_dtype(dtype).unwrap()).unwrap();
            }
        }
    }
    let meta = BTreeMap::from([("preset".to_owned(), "tiny".to_owned())]);
    checkpoint::save(&gan.generator.vars, &dir.path().join("generator.safetensors"), &meta).unwrap();
    checkpoint::save(&gan.d_map.vars, &dir.path().join("d_map.safetensors"), &meta).unwrap();
    checkpoint::save(&gan.d_point.vars, &dir.path().join("d_point.safetensors"), &meta).unwrap();

    let mut image = |c: usize| {
        let v: Vec<f32> = (0..3 * c * 64 * 64).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        Tensor::from_vec(v, (3, c, 64, 64), &dev).unwrap().to_dtype(dtype).unwrap()
    };
    let (map, point, roi) = (image(3), image(3), image(3));
    let noise =
        Tensor::from_vec(noise_image(1, &[0]).repeat(3), (3, 1, 64, 64), &dev).unwrap().to_dtype(dtype).unwrap();
    write(
        &dir.path().join("inputs.safetensors"),
        &[
            ("map".into(), map.clone()),
            ("point".into(), point.clone()),
            ("noise".into(), noise.clone()),
            ("roi".into(), roi.clone()),
        ],
    );
    let fake_eval = gan.generator.model.forward_t(&map, &point, &noise, false).unwrap();
    let d_map_eval = gan.d_map.model.forward_t(&map, &roi, false).unwrap();
    let d_point_eval = gan.d_point.model.forward_t(&point, &roi, false).unwrap();
    // The same loss as the reference, in train mode.
    let fake = gan.generator.model.forward_t(&map, &point, &noise, true).unwrap();
    let loss = discriminator_loss(
        &gan.d_map.model.forward_t(&map, &roi, true).unwrap(),
        &gan.d_map.model.forward_t(&map, &fake, true).unwrap(),
    )
    .unwrap();
    let grads = loss.backward().unwrap();
    write(
        &dir.path().join("outputs.safetensors"),
        &[
            ("fake".into(), fake_eval),
            ("d_map".into(), d_map_eval),
            ("d_point".into(), d_point_eval),
            ("loss".into(), loss.clone()),
        ],
    );
    let mut named_grads = Vec::new();
    for (prefix, vars) in [("generator", &gan.generator.vars), ("d_map", &gan.d_map.vars)] {
        for (name, v) in vars.data().lock().unwrap().iter() {
            if is_running_stat(name) {
                continue;
            }
            let g = grads.get(v.as_tensor()).cloned().unwrap_or_else(|| v.as_tensor().zeros_like().unwrap());
            named_grads.push((format!("{prefix}/{name}"), g));
        }
    }
    write(&dir.path().join("grads.safetensors"), &named_grads);

    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/python/gan_reference.py");
    let precision = if dtype == DType::F64 { "f64" } else { "f32" };
    let out =
        Command::new("python3").arg(script).arg(dir.path()).arg("8").arg(precision).output().expect("python3 runs");
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "PyTorch reference disagrees (CI installs torch and safetensors):\n{text}");
    assert!(text.contains("all outputs and gradients match"), "{text}");
}

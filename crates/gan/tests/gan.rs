//! The model's contracts: sizes, shapes, attention, separate optimisation of the three networks
//! (the PathGAN bug, caught), the loss formulas, seeding, and checkpoints.

mod torch_reference;

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Optimizer, VarBuilder, VarMap};
use lodestar_gan::*;
use std::collections::BTreeMap;

fn batch(n: usize, seed: u64) -> (Tensor, Tensor, Tensor, Tensor) {
    let dev = Device::Cpu;
    let mut rng = lodestar_world::rng::stream(seed, &[]);
    let mut r = |c: usize| {
        use rand::Rng;
        let v: Vec<f32> = (0..n * c * 64 * 64).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        Tensor::from_vec(v, (n, c, 64, 64), &dev).unwrap()
    };
    (r(3), r(3), r(1), r(3))
}

#[test]
fn parameter_counts_match_pathgan_2_0_and_its_narrow_widths() {
    let paper = Gan::new(Preset::Paper, 0, &Device::Cpu).unwrap();
    assert_eq!(paper.parameter_counts(), (21_231_827, 2_851_476, 2_852_148));
    let small = Gan::new(Preset::Small, 0, &Device::Cpu).unwrap();
    assert_eq!(small.parameter_counts(), (1_331_267, 180_936, 180_976));
    let tiny = Gan::new(Preset::Tiny, 0, &Device::Cpu).unwrap();
    let (g, m, p) = tiny.parameter_counts();
    println!("tiny: G {g}, D_map {m}, D_point {p}");
    assert!(g > 0 && m > 0 && p > 0 && g < 1_331_267);
    // The fast generator is smaller than tiny's; its discriminators are tiny's.
    let fast = Gan::new(Preset::Fast, 0, &Device::Cpu).unwrap();
    let (fg, fm, fp) = fast.parameter_counts();
    println!("fast: G {fg}");
    assert!(fg > 0 && fg < g, "fast G {fg} against tiny's {g}");
    assert_eq!((fm, fp), (m, p));
}

#[test]
fn output_shapes_for_tiny_small_and_fast() {
    for preset in [Preset::Tiny, Preset::Small, Preset::Fast] {
        let gan = Gan::new(preset, 1, &Device::Cpu).unwrap();
        let (map, point, noise, roi) = batch(2, 3);
        let fake = gan.generator.model.forward_t(&map, &point, &noise, false).unwrap();
        assert_eq!(fake.dims(), &[2, 3, 64, 64]);
        let v = fake.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(v.iter().all(|x| (-1.0..=1.0).contains(x)), "tanh output");
        assert_eq!(gan.d_map.model.forward_t(&map, &roi, true).unwrap().dims(), &[2]);
        assert_eq!(gan.d_point.model.forward_t(&point, &roi, false).unwrap().dims(), &[2]);
    }
}

#[test]
fn the_inference_path_computes_the_eval_forward() {
    // The same networks and inputs in f64 and f32. PReLU slopes are set in sorted name order:
    // the VarMap is a HashMap, and assigning them in its iteration order (random per process)
    // made the f32 difference vary between runs (once 1.2e-4 against a 1e-4 limit).
    let run = |preset: Preset, dtype: DType| {
        let gan = Gan::new_with_dtype(preset, 4, &Device::Cpu, dtype).unwrap();
        let (map, point, noise, _) = batch(3, 5);
        let (map, point, noise) =
            (map.to_dtype(dtype).unwrap(), point.to_dtype(dtype).unwrap(), noise.to_dtype(dtype).unwrap());
        // Train-mode passes move the running statistics off their initial 0 and 1; PReLU
        // slopes get distinct values, so a mixed-up slope or statistic shows.
        for _ in 0..3 {
            gan.generator.model.forward_t(&map, &point, &noise, true).unwrap();
        }
        let vars = gan.generator.vars.data().lock().unwrap();
        let mut names: Vec<&String> = vars.keys().filter(|n| n.ends_with("prelu.weight")).collect();
        names.sort();
        for (i, name) in names.into_iter().enumerate() {
            let slope = Tensor::new(&[0.05f64 + 0.01 * (i % 7) as f64], &Device::Cpu).unwrap().to_dtype(dtype).unwrap();
            vars[name].set(&slope).unwrap();
        }
        drop(vars);
        let eval = gan.generator.model.forward_t(&map, &point, &noise, false).unwrap();
        let infer = gan.generator.model.infer(&map, &point, &noise).unwrap();
        assert!(!infer.track_op(), "the inference path builds no graph");
        (eval.to_dtype(DType::F64).unwrap(), infer.to_dtype(DType::F64).unwrap())
    };
    let max_abs = |t: Tensor| t.abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f64>().unwrap();
    for preset in [Preset::Tiny, Preset::Small, Preset::Fast] {
        let (eval64, infer64) = run(preset, DType::F64);
        let (eval32, infer32) = run(preset, DType::F32);
        // In f64 the two paths are the same function: only rounding separates them.
        let same = max_abs((&eval64 - &infer64).unwrap());
        assert!(same < 1e-9, "{preset}: f64 inference differs from the eval forward by {same}");
        // In f32 each path is off the exact (f64) result by its own rounding error. The fused
        // inference path (folded biases, Winograd) may round differently, but not much worse
        // than the eval forward does on the same inputs; the two f32 outputs then differ by at
        // most the sum of the two errors, which is the bound a fixed tolerance stood for.
        let eval_error = max_abs((&eval32 - &eval64).unwrap());
        let infer_error = max_abs((&infer32 - &infer64).unwrap());
        assert!(
            infer_error <= 4.0 * eval_error + 1e-7,
            "{preset}: f32 inference is off by {infer_error}, the eval forward by {eval_error}"
        );
        eprintln!("{preset}: f64 difference {same:e}; f32 errors: eval {eval_error:e}, inference {infer_error:e}");
    }
}

#[test]
fn self_attention_with_zero_gamma_is_the_identity() {
    let vars = VarMap::new();
    let vb = VarBuilder::from_varmap(&vars, DType::F32, &Device::Cpu);
    let attn = lodestar_gan::layers::SelfAttention::new(16, vb).unwrap();
    let x = Tensor::randn(0f32, 1.0, (2, 16, 8, 8), &Device::Cpu).unwrap();
    let y = attn.forward(&x).unwrap();
    let diff = (y - &x).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
    assert_eq!(diff, 0.0);
    // With γ ≠ 0 it is not.
    vars.data().lock().unwrap()["gamma"].set(&Tensor::new(&[0.5f32], &Device::Cpu).unwrap()).unwrap();
    let y = attn.forward(&x).unwrap();
    let diff = (y - &x).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
    assert!(diff > 0.0);
}

fn snapshot(vars: &VarMap) -> BTreeMap<String, Vec<f32>> {
    vars.data()
        .lock()
        .unwrap()
        .iter()
        .map(|(n, v)| (n.clone(), v.flatten_all().unwrap().to_vec1::<f32>().unwrap()))
        .collect()
}

fn changed(before: &BTreeMap<String, Vec<f32>>, vars: &VarMap) -> Vec<String> {
    let after = snapshot(vars);
    before.iter().filter(|(n, v)| after[*n] != **v).map(|(n, _)| n.clone()).collect()
}

/// One Adam step of `vars` on `loss`; returns the trainable tensors whose gradient is non-zero
/// (all of them but, at times, the attention keys: with a saturated softmax, or for the key's
/// bias, which adds the same `qᵢ·b` to a whole softmax row, the gradient is exactly zero).
fn step(vars: &VarMap, loss: &Tensor) -> Vec<String> {
    let grads = loss.backward().unwrap();
    let params = trainable(vars);
    let data = vars.data().lock().unwrap();
    let mut nonzero = Vec::new();
    for (name, var) in data.iter().filter(|(n, _)| !is_running_stat(n)) {
        let g = grads.get(var.as_tensor()).unwrap_or_else(|| panic!("{name} has no gradient"));
        if g.abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap() > 0.0 {
            nonzero.push(name.clone());
        }
    }
    let total = data.len() - data.keys().filter(|n| is_running_stat(n)).count();
    drop(data);
    assert!(nonzero.len() * 10 >= total * 8, "only {} of {total} tensors got a gradient", nonzero.len());
    let mut adam = candle_nn::AdamW::new(
        params,
        candle_nn::ParamsAdamW { lr: 1e-2, beta1: 0.5, beta2: 0.99, weight_decay: 0.0, eps: 1e-8 },
    )
    .unwrap();
    adam.step(&grads).unwrap();
    nonzero
}

#[test]
fn each_optimiser_step_moves_exactly_its_own_network() {
    let gan = Gan::new(Preset::Tiny, 2, &Device::Cpu).unwrap();
    let (map, point, noise, roi) = batch(4, 5);
    let nets = [&gan.generator.vars, &gan.d_map.vars, &gan.d_point.vars];
    // Attention γ starts at 0, so no gradient reaches the query/key/value convolutions until it
    // moves: start from γ = 0.1 so the step reaches them.
    for vars in &nets[1..] {
        for (name, v) in vars.data().lock().unwrap().iter() {
            if name.ends_with("gamma") {
                v.set(&Tensor::new(&[0.1f32], &Device::Cpu).unwrap()).unwrap();
            }
        }
    }
    let fake = gan.generator.model.forward_t(&map, &point, &noise, true).unwrap().detach();
    let check = |which: usize, nonzero: Vec<String>, before: &[BTreeMap<String, Vec<f32>>]| {
        let moved = changed(&before[which], nets[which]);
        for n in &nonzero {
            assert!(moved.contains(n), "network {which}: tensor {n} had a gradient but did not change");
        }
        for n in ["out.weight", "down2.conv.weight"] {
            assert!(moved.contains(&n.to_owned()), "network {which}: {n} did not change");
        }
        for other in (0..3).filter(|&o| o != which) {
            assert!(
                changed(&before[other], nets[other]).is_empty(),
                "a step of network {which} changed network {other}"
            );
        }
    };
    // D_map step.
    let before: Vec<_> = nets.iter().map(|v| snapshot(v)).collect();
    let loss = discriminator_loss(
        &gan.d_map.model.forward_t(&map, &roi, true).unwrap(),
        &gan.d_map.model.forward_t(&map, &fake, true).unwrap(),
    )
    .unwrap();
    check(1, step(&gan.d_map.vars, &loss), &before);
    // D_point step.
    let before: Vec<_> = nets.iter().map(|v| snapshot(v)).collect();
    let loss = discriminator_loss(
        &gan.d_point.model.forward_t(&point, &roi, true).unwrap(),
        &gan.d_point.model.forward_t(&point, &fake, true).unwrap(),
    )
    .unwrap();
    check(2, step(&gan.d_point.vars, &loss), &before);
    // G step: the discriminators run in eval mode so not even their running statistics move.
    let before: Vec<_> = nets.iter().map(|v| snapshot(v)).collect();
    let fake = gan.generator.model.forward_t(&map, &point, &noise, true).unwrap();
    let gl = generator_loss(
        &gan.d_map.model.forward_t(&map, &fake, false).unwrap(),
        &gan.d_point.model.forward_t(&point, &fake, false).unwrap(),
        dynamic_weights(0.7, 0.6, 3.0),
        None,
    )
    .unwrap();
    let nonzero = step(&gan.generator.vars, &gl.total);
    let total = before[0].keys().filter(|n| !is_running_stat(n)).count();
    assert_eq!(nonzero.len(), total, "every generator tensor gets a gradient");
    check(0, nonzero, &before);
}

#[test]
fn dynamic_weights_follow_the_formula() {
    let (a1, a2) = dynamic_weights(0.5, 0.25, 3.0);
    assert!((a1 + a2 - 1.0).abs() < 1e-12);
    assert!((a1 - 1.5 / 1.75).abs() < 1e-12 && (a2 - 0.25 / 1.75).abs() < 1e-12);
    let (a1, a2) = dynamic_weights(0.0, 0.0, 3.0);
    assert!((a1 - 0.75).abs() < 1e-12 && (a2 - 0.25).abs() < 1e-12);
}

#[test]
fn bce_is_stable_at_extreme_logits() {
    let dev = Device::Cpu;
    let x = Tensor::new(&[100f32, -100.0], &dev).unwrap();
    let l1 = bce_with_logits(&x, 1.0).unwrap().to_scalar::<f32>().unwrap();
    let l0 = bce_with_logits(&x, 0.0).unwrap().to_scalar::<f32>().unwrap();
    // Mean of (0, 100) for both targets; finite, not inf/NaN.
    assert!((l1 - 50.0).abs() < 1e-3 && (l0 - 50.0).abs() < 1e-3, "{l1} {l0}");
    let z = bce_with_logits(&Tensor::new(&[0f32], &dev).unwrap(), 1.0).unwrap().to_scalar::<f32>().unwrap();
    assert!((z - std::f32::consts::LN_2).abs() < 1e-6);
}

#[test]
fn pixel_losses_follow_their_formulas_and_bce_keeps_its_gradient_on_confident_mistakes() {
    let dev = Device::Cpu;
    let zero = Tensor::new(&[0f32], &dev).unwrap();
    let pixel_of = |kind, fake: &Tensor, real: &Tensor| {
        let gl = generator_loss(&zero, &zero, (0.0, 0.0), Some((kind, 1.0, fake, real))).unwrap();
        (gl.pixel, gl.total)
    };
    let fake = Tensor::new(&[0.5f32, -0.5, 0.0, 1.0], &dev).unwrap();
    let real = Tensor::new(&[1f32, -1.0, 1.0, -1.0], &dev).unwrap();
    let (l1, _) = pixel_of(PixelLoss::L1, &fake, &real);
    let (mse, _) = pixel_of(PixelLoss::Mse, &fake, &real);
    assert!((l1 - (0.5 + 0.5 + 1.0 + 2.0) / 4.0).abs() < 1e-6, "{l1}");
    assert!((mse - (0.25 + 0.25 + 1.0 + 4.0) / 4.0).abs() < 1e-6, "{mse}");
    // q = (0.75, 0.25, 0.5, 1 − 1e-6 clamped) against t = (1, 0, 1, 0).
    let (bce, _) = pixel_of(PixelLoss::Bce, &fake, &real);
    let want = (-(0.75f64.ln()) - 0.75f64.ln() - 0.5f64.ln() - 1e-6f64.ln()) / 4.0;
    // (f32 holds 1 − 1e-6 only to ~6e-8, so the clamped pixel's ln is off by ~1%.)
    assert!((bce - want).abs() < 1e-2, "{bce} against {want}");
    // Through tanh, a confidently wrong pixel (pre-activation −3, target +1): BCE's gradient is
    // 2(q − t) ≈ −2, MSE's is 2(y − t)(1 − y²) ≈ −0.04.
    let var = candle_core::Var::new(&[-3f32], &dev).unwrap();
    let grad_of = |kind| {
        let (_, total) = pixel_of(kind, &var.as_tensor().tanh().unwrap(), &Tensor::new(&[1f32], &dev).unwrap());
        total.backward().unwrap().get(var.as_tensor()).unwrap().to_vec1::<f32>().unwrap()[0]
    };
    let (g_bce, g_mse) = (grad_of(PixelLoss::Bce), grad_of(PixelLoss::Mse));
    assert!((g_bce + 2.0 * (1.0 - 1.0 / (1.0 + (6f32).exp()))).abs() < 1e-3, "BCE gradient {g_bce}");
    assert!(g_mse > -0.05 && g_mse < 0.0, "MSE gradient {g_mse}");
}

#[test]
fn seeded_initialisation_is_reproducible() {
    let a = Gan::new(Preset::Tiny, 42, &Device::Cpu).unwrap();
    let b = Gan::new(Preset::Tiny, 42, &Device::Cpu).unwrap();
    let c = Gan::new(Preset::Tiny, 43, &Device::Cpu).unwrap();
    assert_eq!(snapshot(&a.generator.vars), snapshot(&b.generator.vars));
    assert_eq!(snapshot(&a.d_point.vars), snapshot(&b.d_point.vars));
    assert_ne!(snapshot(&a.generator.vars), snapshot(&c.generator.vars));
}

#[test]
fn checkpoints_round_trip_and_reject_mismatches() {
    let dir = tempfile::tempdir().unwrap();
    let a = Gan::new(Preset::Tiny, 1, &Device::Cpu).unwrap();
    let meta = BTreeMap::from([("preset".to_owned(), "tiny".to_owned()), ("step".to_owned(), "7".to_owned())]);
    let path = dir.path().join("generator.safetensors");
    checkpoint::save(&a.generator.vars, &path, &meta).unwrap();
    let b = Gan::new(Preset::Tiny, 2, &Device::Cpu).unwrap();
    let got = checkpoint::load(&b.generator.vars, &path, Preset::Tiny).unwrap();
    assert_eq!(got["step"], "7");
    assert_eq!(snapshot(&a.generator.vars), snapshot(&b.generator.vars));
    // Another preset.
    let small = Gan::new(Preset::Small, 0, &Device::Cpu).unwrap();
    let e = checkpoint::load(&small.generator.vars, &path, Preset::Small).unwrap_err().to_string();
    assert!(e.contains("preset") && e.contains("generator.safetensors"), "{e}");
    // A D_map file loaded as D_point: mis-shaped tensors are named.
    let dpath = dir.path().join("d_map.safetensors");
    checkpoint::save(&a.d_map.vars, &dpath, &meta).unwrap();
    let e = checkpoint::load(&b.d_point.vars, &dpath, Preset::Tiny).unwrap_err().to_string();
    assert!(e.contains("tensor `") && (e.contains("shape") || e.contains("missing")), "{e}");
    // A file missing a tensor.
    let partial = VarMap::new();
    partial
        .data()
        .lock()
        .unwrap()
        .insert("out.weight".into(), a.generator.vars.data().lock().unwrap()["out.weight"].clone());
    checkpoint::save(&partial, &path, &meta).unwrap();
    let e = checkpoint::load(&b.generator.vars, &path, Preset::Tiny).unwrap_err().to_string();
    assert!(e.contains("is missing"), "{e}");
    // The predictor loads a generator file and predicts a region for a real map.
    checkpoint::save(&a.generator.vars, &dir.path().join("generator.safetensors"), &meta).unwrap();
    let p = RegionPredictor::load(dir.path()).unwrap();
    assert_predicts_a_free_region(&p, lodestar_world::MapFamily::Disks, 1);
}

/// `p` predicts a 64×64 region on a 201² map of `family`, and the cells it samples are free.
fn assert_predicts_a_free_region(p: &RegionPredictor, family: lodestar_world::MapFamily, seed: u64) {
    let grid = family.generate(201, 201, &mut lodestar_world::rng::stream(seed, &[]));
    let r =
        p.predict(&grid, lodestar_world::Point::new(10.5, 10.5), lodestar_world::Point::new(180.5, 180.5), 0).unwrap();
    assert_eq!(r.mask.size(), 64);
    assert!(r.cells.iter().all(|&c| !grid.cells()[c as usize]));
}

#[test]
fn a_fast_checkpoint_loads_as_fast_only_and_predicts() {
    let dir = tempfile::tempdir().unwrap();
    let a = Gan::new(Preset::Fast, 3, &Device::Cpu).unwrap();
    a.save(dir.path(), 10, "f").unwrap();
    let b = Gan::new(Preset::Fast, 4, &Device::Cpu).unwrap();
    b.load(dir.path()).unwrap();
    assert_eq!(snapshot(&a.generator.vars), snapshot(&b.generator.vars));
    // Same width as tiny, another network: the preset in the metadata tells them apart.
    let tiny = Gan::new(Preset::Tiny, 0, &Device::Cpu).unwrap();
    let e = tiny.load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("preset") && e.contains("fast"), "{e}");
    let p = RegionPredictor::load(dir.path()).unwrap();
    assert_eq!(p.preset(), Preset::Fast);
    assert_predicts_a_free_region(&p, lodestar_world::MapFamily::Rooms, 2);
}

#[test]
fn gan_save_and_load_all_three_networks_with_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let a = Gan::new(Preset::Tiny, 8, &Device::Cpu).unwrap();
    a.save(dir.path(), 500, "abc123").unwrap();
    let b = Gan::new(Preset::Tiny, 9, &Device::Cpu).unwrap();
    b.load(dir.path()).unwrap();
    assert_eq!(snapshot(&a.d_point.vars), snapshot(&b.d_point.vars));
    let bytes = std::fs::read(dir.path().join("d_map.safetensors")).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta = header.metadata().clone().unwrap();
    assert_eq!((meta["preset"].as_str(), meta["width"].as_str(), meta["step"].as_str()), ("tiny", "8", "500"));
    assert_eq!(meta["config_hash"], "abc123");
    // BatchNorm running statistics are saved too (never trained, but needed in eval mode).
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert!(st.names().iter().any(|n| n.ends_with("running_var")));
    let small = Gan::new(Preset::Small, 0, &Device::Cpu).unwrap();
    assert!(small.load(dir.path()).unwrap_err().to_string().contains("preset"));
}

//! Inference (`Generator::infer`, the path `lodestar plan` and the evaluator use; PyTorch's side
//! is `eval()` under `no_grad()`) and one full training step (2 discriminator steps + 1 generator step) at batch 16
//! on CPU, per preset, with PyTorch's time for the same model and step measured in the same run
//! (tests/python/gan_bench.py). `LODESTAR_BENCH_PRESETS=tiny,small,paper` picks presets; prints
//! samples/s, the Candle/PyTorch ratio, and each side's peak resident memory (Linux: the kernel's
//! high-water mark, reset before each preset).
//!
//! Then the generator's latency as a planning query pays it: batch 1 on a one-thread pool, for
//! PathGAN's generator at each width of `LODESTAR_BENCH_LATENCY_WIDTHS` (multiples of 4; default
//! 4,8,16: below `tiny`, `tiny`, `small`) and the fast generator at each of
//! `LODESTAR_BENCH_FAST_WIDTHS` (even; default 8, the `fast` preset), with parameter counts.
//! The whole query of a trained checkpoint (images, network, threshold, repair, the region's
//! cells) is `examples/predict_latency.rs`.

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use lodestar_gan::init::SeededVarMap;
use lodestar_gan::*;
use std::time::Instant;

const BATCH: usize = 16;

fn inputs(dev: &Device) -> [Tensor; 4] {
    let t = |c: usize| Tensor::rand(-1f32, 1.0, (BATCH, c, 64, 64), dev).unwrap();
    [t(3), t(3), t(1), t(3)]
}

/// The `q` quantile of `v` (the nearest rank); q = 0.5 of an odd count is its median.
fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn candle_times(preset: Preset, Reps { infer: infer_reps, step: reps }: Reps) -> (f64, f64) {
    let dev = Device::Cpu;
    let gan = Gan::new(preset, 0, &dev).unwrap();
    let [map, point, noise, roi] = inputs(&dev);
    let params = |lr| ParamsAdamW { lr, beta1: 0.5, beta2: 0.99, weight_decay: 0.0, eps: 1e-8 };
    let mut opt_g = AdamW::new(trainable(&gan.generator.vars), params(1e-4)).unwrap();
    let mut opt_m = AdamW::new(trainable(&gan.d_map.vars), params(1e-5)).unwrap();
    let mut opt_p = AdamW::new(trainable(&gan.d_point.vars), params(1e-5)).unwrap();
    let mut infer = Vec::new();
    let mut step = Vec::new();
    // One untimed inference first (as the PyTorch side does): first-touch page faults. Then
    // the inferences, then the steps, on both sides.
    gan.generator.model.infer(&map, &point, &noise).unwrap();
    for _ in 0..infer_reps {
        let t = Instant::now();
        gan.generator
            .model
            .infer(&map, &point, &noise)
            .unwrap()
            .flatten_all()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        infer.push(t.elapsed().as_secs_f64());
    }
    for _ in 0..reps {
        let t = Instant::now();
        let (mut lm, mut lp) = (0.0, 0.0);
        for _ in 0..2 {
            let fake = gan.generator.model.forward_t(&map, &point, &noise, true).unwrap().detach();
            let l = discriminator_loss(
                &gan.d_map.model.forward_t(&map, &roi, true).unwrap(),
                &gan.d_map.model.forward_t(&map, &fake, true).unwrap(),
            )
            .unwrap();
            opt_m.backward_step(&l).unwrap();
            lm = l.to_scalar::<f32>().unwrap() as f64;
            let l = discriminator_loss(
                &gan.d_point.model.forward_t(&point, &roi, true).unwrap(),
                &gan.d_point.model.forward_t(&point, &fake, true).unwrap(),
            )
            .unwrap();
            opt_p.backward_step(&l).unwrap();
            lp = l.to_scalar::<f32>().unwrap() as f64;
        }
        let fake = gan.generator.model.forward_t(&map, &point, &noise, true).unwrap();
        let gl = generator_loss(
            &gan.d_map.model.forward_t(&map, &fake, true).unwrap(),
            &gan.d_point.model.forward_t(&point, &fake, true).unwrap(),
            dynamic_weights(lm, lp, 3.0),
            None,
        )
        .unwrap();
        opt_g.backward_step(&gl.total).unwrap();
        step.push(t.elapsed().as_secs_f64());
    }
    (percentile(&mut infer, 0.5), percentile(&mut step, 0.5))
}

/// Resets the process's peak-RSS mark (Linux `clear_refs` 5); false where unsupported.
fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// The process's peak RSS in MB since the last reset (Linux `VmHWM`).
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    Some(line.split_whitespace().nth(1)?.parse::<f64>().ok()? / 1024.0)
}

/// Timed repetitions: inference is cheap, and its median needs more of them to settle.
#[derive(Debug, Clone, Copy)]
struct Reps {
    infer: usize,
    step: usize,
}

fn torch_times(preset: Preset, reps: Reps) -> Option<(f64, f64, f64)> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/python/gan_bench.py");
    let out = std::process::Command::new("python3")
        .arg(script)
        .arg(preset.width().to_string())
        .arg(reps.step.to_string())
        .arg(reps.infer.to_string())
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().find(|l| l.starts_with("torch "))?;
    let v: Vec<f64> = line.split_whitespace().skip(1).filter_map(|x| x.parse().ok()).collect();
    (v.len() == 3).then(|| (v[0], v[1], v[2]))
}

/// Milliseconds of each of `reps` calls of `run` on a one-thread pool, after one untimed call.
fn one_thread_times<T>(reps: usize, mut run: impl FnMut() -> T + Send) -> Vec<f64> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    pool.install(|| {
        std::hint::black_box(run());
        (0..reps)
            .map(|_| {
                let clock = Instant::now();
                std::hint::black_box(run());
                clock.elapsed().as_secs_f64() * 1e3
            })
            .collect()
    })
}

/// A generator alone (the fast one or PathGAN's) at `width`, seeded weights, batch 1 on a
/// one-thread pool: (parameters, p50 ms, p99 ms) over `reps` inferences.
fn batch1_latency(fast: bool, width: usize, reps: usize) -> (usize, f64, f64) {
    let dev = Device::Cpu;
    let vars = VarMap::new();
    let vb = VarBuilder::from_backend(Box::new(SeededVarMap::new(vars.clone(), 0, 0)), DType::F32, dev.clone());
    let generator = if fast { Generator::fast(width, vb) } else { Generator::new(width, vb) }.unwrap();
    let t = |c: usize| Tensor::rand(-1f32, 1.0, (1, c, 64, 64), &dev).unwrap();
    let (map, point, noise) = (t(3), t(3), t(1));
    let mut times = one_thread_times(reps, || {
        generator.infer(&map, &point, &noise).unwrap().flatten_all().unwrap().sum_all().unwrap().to_scalar::<f32>()
    });
    (parameter_count(&vars), percentile(&mut times.clone(), 0.5), percentile(&mut times, 0.99))
}

// Measured with the allocator the `lodestar` binary ships with.
lodestar_kernels::shipped_allocator!();

fn main() {
    lodestar_kernels::allocator::keep_freed_memory();
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let presets = std::env::var("LODESTAR_BENCH_PRESETS").unwrap_or_else(|_| "tiny,small".into());
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!("GAN on CPU, batch {BATCH}, {threads} threads; medians; step = 2 D steps + 1 G step");
    println!(
        "| preset | candle inference | torch inference | ratio | candle step | torch step | ratio | candle peak RSS | torch peak RSS |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    // An empty list skips this table (the latency table below still runs).
    for name in presets.split(',').filter(|n| !n.trim().is_empty()) {
        let preset: Preset = name.trim().parse().expect("preset");
        // Odd, so the median is a measured rep.
        let reps = if preset == Preset::Paper { Reps { infer: 11, step: 3 } } else { Reps { infer: 21, step: 5 } };
        let measured_rss = reset_peak_rss();
        let (ci, cs) = candle_times(preset, reps);
        let rss = |mb: Option<f64>| mb.map_or("?".to_string(), |mb| format!("{mb:.0} MB"));
        let candle_rss = rss(peak_rss_mb().filter(|_| measured_rss));
        let sps = |t: f64| format!("{:.2} s ({:.1}/s)", t, BATCH as f64 / t);
        let sps_infer = |t: f64| format!("{:.3} s ({:.1}/s)", t, BATCH as f64 / t);
        // tests/python/gan_bench.py builds PathGAN's generator only.
        let torch = if preset == Preset::Fast { None } else { torch_times(preset, reps) };
        match torch {
            Some((ti, ts, trss)) => println!(
                "| {preset} | {} | {} | {:.2} | {} | {} | {:.2} | {candle_rss} | {} |",
                sps_infer(ci),
                sps_infer(ti),
                ci / ti,
                sps(cs),
                sps(ts),
                cs / ts,
                rss(Some(trss)),
            ),
            None => {
                let why = if preset == Preset::Fast { "(no PyTorch twin)" } else { "(torch unavailable)" };
                println!("| {preset} | {} | {why} | | {} | | | {candle_rss} | |", sps_infer(ci), sps(cs))
            }
        }
    }
    let list = |key: &str, default: &str| -> Vec<String> {
        let value = std::env::var(key).unwrap_or_else(|_| default.into());
        value.split(',').map(|w| w.trim().to_owned()).filter(|w| !w.is_empty()).collect()
    };
    println!();
    println!("generator alone, batch 1, one thread, 64×64; 101 inferences (target: ≤ 2 ms a query, issue 27)");
    println!("| generator | width | parameters | p50 | p99 |");
    println!("|---|---|---|---|---|");
    for (name, key, default) in
        [("PathGAN", "LODESTAR_BENCH_LATENCY_WIDTHS", "4,8,16"), ("fast", "LODESTAR_BENCH_FAST_WIDTHS", "8")]
    {
        for w in list(key, default) {
            let width: usize = w.parse().expect("a width");
            let (params, p50, p99) = batch1_latency(name == "fast", width, 101);
            println!("| {name} | {width} | {params} | {p50:.2} ms | {p99:.2} ms |");
        }
    }
}

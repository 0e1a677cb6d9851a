//! GFLOP/s of the kernels' GEMM (the `gemm` crate, or oneDNN with `--features onednn`) on the
//! per-image im2col shapes of the model's convolutions and attention, one thread (as the kernels
//! call it when images run in parallel) and all threads — the same shapes as the C study in
//! `benches/gemm/gemm_study.c`, so rows compare directly — and one whole op: a 3×3 convolution
//! 64→64 on 64×64 at batch 16, forward alone and with both backward products, lodestar's against
//! Candle's.

use candle_core::{Device, Tensor, Var};
use lodestar_kernels::gemm::{Mat, gemm};
use std::time::Instant;

/// (what, m, n, k, a transposed, b transposed)
const SHAPES: &[(&str, usize, usize, usize, bool, bool)] = &[
    ("fwd 3x3 32->32 @64x64", 32, 4096, 288, false, false),
    ("fwd 3x3 64->64 @32x32", 64, 1024, 576, false, false),
    ("fwd 4x4s2 32->64 @32x32", 64, 1024, 512, false, false),
    ("fwd 3x3 128->128 @16x16", 128, 256, 1152, false, false),
    ("fwd 3x3 256->256 @8x8", 256, 64, 2304, false, false),
    ("wgrad 3x3 32->32 @64x64", 32, 288, 4096, false, true),
    ("wgrad 3x3 64->64 @32x32", 64, 576, 1024, false, true),
    ("wgrad 3x3 256->256 @8x8", 256, 2304, 64, false, true),
    ("adj 3x3 32->32 @64x64", 288, 4096, 32, true, false),
    ("adj 3x3 64->64 @32x32", 576, 1024, 64, true, false),
    ("adj 3x3 256->256 @8x8", 2304, 64, 256, true, false),
    ("attn energies N=1024 C'=2", 1024, 1024, 2, true, false),
    ("attn out C=16 N=1024", 16, 1024, 1024, false, true),
];

fn gflops(m: usize, n: usize, k: usize, ta: bool, tb: bool, threads: usize) -> f64 {
    let a: Vec<f32> = (0..m * k).map(|i| (i % 7) as f32 * 0.1).collect();
    let b: Vec<f32> = (0..k * n).map(|i| (i % 5) as f32 * 0.1).collect();
    let mut c = vec![0f32; m * n];
    let am = if ta { Mat::transposed(&a, m) } else { Mat::rows(&a, k) };
    let bm = if tb { Mat::transposed(&b, k) } else { Mat::rows(&b, n) };
    let flops = 2.0 * (m * n * k) as f64;
    let reps = (2e9 / flops) as usize + 3;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        gemm(m, n, k, am, bm, &mut c, false, threads);
        (0..5)
            .map(|_| {
                let t = Instant::now();
                for _ in 0..reps {
                    gemm(m, n, k, am, bm, &mut c, false, threads);
                }
                flops * reps as f64 / t.elapsed().as_secs_f64() / 1e9
            })
            .fold(0.0, f64::max)
    })
}

/// A 3×3, stride-1 convolution 64→64 on 64×64 at batch 16, its forward pass alone and with the
/// input and weight gradients: GFLOP/s of each (best of 5). The backward is timed from
/// `backward()` on `Σ y·g`, so it includes Candle's own multiply backward (one full pass).
fn conv_gflops(fused: bool) -> (f64, f64) {
    let (b, c, hw) = (16, 64, 64);
    let x = Var::from_tensor(&Tensor::rand(-1f32, 1.0, (b, c, hw, hw), &Device::Cpu).unwrap()).unwrap();
    let w = Var::from_tensor(&Tensor::rand(-0.1f32, 0.1, (c, c, 3, 3), &Device::Cpu).unwrap()).unwrap();
    let g = Tensor::rand(-1f32, 1.0, (b, c, hw, hw), &Device::Cpu).unwrap();
    let flops = 2.0 * (b * c * c * 9 * hw * hw) as f64;
    (0..5)
        .map(|_| {
            let t = Instant::now();
            let y = if fused {
                lodestar_kernels::conv2d(x.as_tensor(), w.as_tensor(), None, 1, 1).unwrap()
            } else {
                x.as_tensor().conv2d(w.as_tensor(), 1, 1, 1, 1).unwrap()
            };
            let forward = t.elapsed().as_secs_f64();
            let loss = (y * &g).unwrap().sum_all().unwrap();
            let t = Instant::now();
            let grads = loss.backward().unwrap();
            let backward = t.elapsed().as_secs_f64();
            assert!(grads.get(x.as_tensor()).is_some() && grads.get(w.as_tensor()).is_some());
            (flops / forward / 1e9, 3.0 * flops / (forward + backward) / 1e9)
        })
        .fold((0.0, 0.0), |a, b| (a.0.max(b.0), a.1.max(b.1)))
}

// Measured with the allocator the `lodestar` binary ships with (glibc's returns each 16 MB
// tensor to the kernel, and the page faults halved the backward figure).
lodestar_kernels::shipped_allocator!();

fn main() {
    lodestar_kernels::allocator::keep_freed_memory();
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let backend = if cfg!(feature = "onednn") { "oneDNN dnnl_sgemm" } else { "gemm crate 0.19" };
    let all = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!("f32 GEMM through lodestar_kernels::gemm ({backend}), best of 5, GFLOP/s");
    println!("| shape | m | n | k | 1 thread | {all} threads |");
    println!("|---|---|---|---|---|---|");
    for &(what, m, n, k, ta, tb) in SHAPES {
        println!(
            "| {what} | {m} | {n} | {k} | {:.1} | {:.1} |",
            gflops(m, n, k, ta, tb, 1),
            gflops(m, n, k, ta, tb, all)
        );
    }
    println!();
    println!("3x3 conv 64->64 on 64x64, batch 16, {all} threads, GFLOP/s");
    println!("| implementation | forward | forward + input and weight gradients |");
    println!("|---|---|---|");
    for (name, fused) in [(format!("lodestar_kernels::conv2d ({backend})"), true), ("Candle 0.11 conv2d".into(), false)]
    {
        let (forward, both) = conv_gflops(fused);
        println!("| {name} | {forward:.1} | {both:.1} |");
    }
}

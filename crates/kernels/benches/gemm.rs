//! GFLOP/s of the kernels' GEMM (the `gemm` crate, or oneDNN with `--features onednn`) on the
//! per-image shapes of the `small` preset's convolutions and attention, one thread (as the
//! kernels call it when images run in parallel) and all threads; plus an FMA-loop peak is in
//! `benches/gemm/gemm_study.c`. Same shapes as that C study, so the rows compare directly.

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

fn main() {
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
}

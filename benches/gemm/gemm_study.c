// GEMM study: single-precision GEMM on the per-image im2col shapes of lodestar's `small`
// preset, through CBLAS (OpenBLAS or BLIS, chosen at link time) or oneDNN's dnnl_sgemm, plus
// an FMA-loop peak. Prints GFLOP/s per shape. Build and run: scripts/gemm-study.sh.
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <immintrin.h>
#ifdef USE_DNNL
#include <dnnl.h>
#else
#include <cblas.h>
#endif

typedef struct { const char *what; int m, n, k; int ta, tb; } shape;
static const shape shapes[] = {
    {"fwd 3x3 32->32 @64x64", 32, 4096, 288, 0, 0},
    {"fwd 3x3 64->64 @32x32", 64, 1024, 576, 0, 0},
    {"fwd 4x4s2 32->64 @32x32", 64, 1024, 512, 0, 0},
    {"fwd 3x3 128->128 @16x16", 128, 256, 1152, 0, 0},
    {"fwd 3x3 256->256 @8x8", 256, 64, 2304, 0, 0},
    {"wgrad 3x3 32->32 @64x64", 32, 288, 4096, 0, 1},
    {"wgrad 3x3 64->64 @32x32", 64, 576, 1024, 0, 1},
    {"wgrad 3x3 256->256 @8x8", 256, 2304, 64, 0, 1},
    {"adj 3x3 32->32 @64x64", 288, 4096, 32, 1, 0},
    {"adj 3x3 64->64 @32x32", 576, 1024, 64, 1, 0},
    {"adj 3x3 256->256 @8x8", 2304, 64, 256, 1, 0},
    {"attn energies N=1024 C'=2", 1024, 1024, 2, 1, 0},
    {"attn out C=16 N=1024", 16, 1024, 1024, 0, 1},
};

static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + t.tv_nsec * 1e-9; }

static void sgemm(int ta, int tb, int m, int n, int k, const float *a, const float *b, float *c) {
    int lda = ta ? m : k, ldb = tb ? k : n;
#ifdef USE_DNNL
    dnnl_sgemm(ta ? 'T' : 'N', tb ? 'T' : 'N', m, n, k, 1.0f, a, lda, b, ldb, 0.0f, c, n);
#else
    cblas_sgemm(CblasRowMajor, ta ? CblasTrans : CblasNoTrans, tb ? CblasTrans : CblasNoTrans, m, n, k, 1.0f, a, lda, b, ldb, 0.0f, c, n);
#endif
}

// Twelve independent FMA chains in registers (latency 4 × 2 ports needs at least 8).
__attribute__((target("avx512f"))) static double fma_peak(void) {
    __m512 a0 = _mm512_set1_ps(0.1f), a1 = a0, a2 = a0, a3 = a0, a4 = a0, a5 = a0;
    __m512 a6 = a0, a7 = a0, a8 = a0, a9 = a0, a10 = a0, a11 = a0;
    const __m512 x = _mm512_set1_ps(0.999f), y = _mm512_set1_ps(1e-4f);
    long iters = 100000000;
    double t = now();
    for (long it = 0; it < iters; it++) {
        a0 = _mm512_fmadd_ps(a0, x, y); a1 = _mm512_fmadd_ps(a1, x, y); a2 = _mm512_fmadd_ps(a2, x, y);
        a3 = _mm512_fmadd_ps(a3, x, y); a4 = _mm512_fmadd_ps(a4, x, y); a5 = _mm512_fmadd_ps(a5, x, y);
        a6 = _mm512_fmadd_ps(a6, x, y); a7 = _mm512_fmadd_ps(a7, x, y); a8 = _mm512_fmadd_ps(a8, x, y);
        a9 = _mm512_fmadd_ps(a9, x, y); a10 = _mm512_fmadd_ps(a10, x, y); a11 = _mm512_fmadd_ps(a11, x, y);
        __asm__ volatile("" : "+v"(a0), "+v"(a1), "+v"(a2), "+v"(a3), "+v"(a4), "+v"(a5));
        __asm__ volatile("" : "+v"(a6), "+v"(a7), "+v"(a8), "+v"(a9), "+v"(a10), "+v"(a11));
    }
    t = now() - t;
    __m512 s = _mm512_add_ps(_mm512_add_ps(_mm512_add_ps(a0, a1), _mm512_add_ps(a2, a3)), _mm512_add_ps(_mm512_add_ps(a4, a5), _mm512_add_ps(a6, a7)));
    s = _mm512_add_ps(s, _mm512_add_ps(_mm512_add_ps(a8, a9), _mm512_add_ps(a10, a11)));
    if (_mm512_reduce_add_ps(s) == 12345.0f) printf("!");
    return iters * 12.0 * 16 * 2 / t / 1e9;
}

int main(int argc, char **argv) {
    const char *lib = argc > 1 ? argv[1] : "?";
    printf("# %s; FMA-loop peak, one thread: %.0f GFLOP/s\n", lib, fma_peak());
    for (size_t s = 0; s < sizeof shapes / sizeof *shapes; s++) {
        const shape *p = &shapes[s];
        float *a = malloc(sizeof(float) * p->m * p->k), *b = malloc(sizeof(float) * p->k * p->n), *c = malloc(sizeof(float) * p->m * p->n);
        for (long i = 0; i < (long)p->m * p->k; i++) a[i] = (float)(i % 7) * 0.1f;
        for (long i = 0; i < (long)p->k * p->n; i++) b[i] = (float)(i % 5) * 0.1f;
        double flops = 2.0 * p->m * p->n * p->k, best = 1e9;
        int reps = (int)(2e9 / flops) + 3;
        sgemm(p->ta, p->tb, p->m, p->n, p->k, a, b, c);
        for (int r = 0; r < 5; r++) {
            double t = now();
            for (int i = 0; i < reps; i++) sgemm(p->ta, p->tb, p->m, p->n, p->k, a, b, c);
            t = (now() - t) / reps;
            if (t < best) best = t;
        }
        printf("%s\t%s\t%d\t%d\t%d\t%.1f\n", lib, p->what, p->m, p->n, p->k, flops / best / 1e9);
        free(a); free(b); free(c);
    }
    return 0;
}

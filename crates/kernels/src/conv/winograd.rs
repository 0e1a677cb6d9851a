//! Winograd's minimal filtering F(2×2, 3×3) (Lavin and Gray, 2016) for the inference
//! convolution's 3×3, stride-1, padding-1 layers: each 4×4 input tile `d` and 3×3 kernel `g`
//! give a 2×2 output tile `Aᵀ[(G g Gᵀ) ⊙ (Bᵀ d B)]A`, so the product over channels becomes 16
//! GEMMs of (C_out × C_in) · (C_in × tiles): 2.25× fewer multiply-adds than im2col's one GEMM,
//! at the cost of transforms that are additions only. Training keeps im2col (its backward
//! passes are defined on it); the two agree within rounding.
//!
//! Tiles are numbered over a group of images (whole images, enough for a block of tiles), so the
//! transformed weights are read once per block of tiles even where an image has few (8×8 maps).

use super::{Geometry, Tail, finish};
use crate::element::Float;
use crate::gemm::{Mat, gemm, per_image};

/// Transformed-tile elements per block, inputs and products together: a block is transformed,
/// multiplied and transformed back while it is in the core's L2 cache.
const BLOCK_ELEMENTS: usize = 1 << 18;

/// Whether Winograd's F(2×2, 3×3) computes this convolution: 3×3, stride 1, padding 1, and where
/// it was measured to beat im2col on this CPU: from 64 input channels (below, each of the 16
/// GEMMs is too short in K) on maps at least 16 wide (below, per-row transform overhead wins).
pub(super) fn applies(g: &Geometry) -> bool {
    g.kernel == 3 && g.stride == 1 && g.padding == 1 && g.channels >= 64 && g.width >= 16
}

/// `U = G g Gᵀ` for every (output, input) channel pair, as 16 row-major `m × c` matrices.
fn transformed_weights<T: Float>(w: &[T], m: usize, c: usize) -> Vec<T> {
    let half = T::from_f64(0.5);
    let mut u = vec![T::ZERO; 16 * m * c];
    for (pair, g) in w.chunks_exact(9).enumerate() {
        let row = |r: usize| [g[3 * r], g[3 * r + 1], g[3 * r + 2]];
        let (g0, g1, g2) = (row(0), row(1), row(2));
        // G g: 4 × 3.
        let mut t = [[T::ZERO; 3]; 4];
        for s in 0..3 {
            t[0][s] = g0[s];
            t[1][s] = (g0[s] + g1[s] + g2[s]) * half;
            t[2][s] = (g0[s] - g1[s] + g2[s]) * half;
            t[3][s] = g2[s];
        }
        // (G g) Gᵀ: 4 × 4.
        for (r, t) in t.iter().enumerate() {
            let v = [t[0], (t[0] + t[1] + t[2]) * half, (t[0] - t[1] + t[2]) * half, t[2]];
            for (s, &v) in v.iter().enumerate() {
                u[(4 * r + s) * m * c + pair] = v;
            }
        }
    }
    u
}

/// The tile grid of one image: `rows × cols` tiles of 2×2 outputs.
#[derive(Debug, Clone, Copy)]
struct Tiles {
    rows: usize,
    cols: usize,
}

impl Tiles {
    fn per_image(&self) -> usize {
        self.rows * self.cols
    }
}

impl Tiles {
    /// Calls `f(image, tile row, tile columns, first j)` for each run of tiles `t0..t0 + n` within
    /// one tile row, `j` numbering the tiles from `t0`.
    fn for_each_run(&self, t0: usize, n: usize, mut f: impl FnMut(usize, usize, std::ops::Range<usize>, usize)) {
        let mut t = t0;
        while t < t0 + n {
            let (image, within) = (t / self.per_image(), t % self.per_image());
            let (row, col) = (within / self.cols, within % self.cols);
            let end = (col + (t0 + n - t)).min(self.cols);
            f(image, row, col..end, t - t0);
            t += end - col;
        }
    }
}

/// `V = Bᵀ d B` for tiles `t0..t0 + n` of a group of images, as 16 row-major `c × n` matrices.
/// Per tile row and channel, the four input rows are split into even and odd padded columns
/// (tile `tx` reads padded columns 2tx ..= 2tx + 3: even[tx], odd[tx], even[tx + 1],
/// odd[tx + 1]), so both `Bᵀ d` (down the rows) and `· B` (along them) are contiguous loops that
/// vectorise.
fn transform_inputs<T: Float>(images: &[T], g: &Geometry, tiles: Tiles, t0: usize, n: usize, v: &mut [T]) {
    let (c, h, w) = (g.channels, g.height, g.width);
    let plane = h * w;
    // Padded column X = x + 1: even[k] is X = 2k (x = 2k − 1), odd[k] is X = 2k + 1 (x = 2k).
    let len = tiles.cols + 1;
    let mut split = vec![T::ZERO; 8 * len];
    let mut down = vec![T::ZERO; 8 * len];
    tiles.for_each_run(t0, n, |image, row, cols, j0| {
        for ch in 0..c {
            let p = &images[(image * c + ch) * plane..][..plane];
            for (r, lines) in split.chunks_exact_mut(2 * len).enumerate() {
                let (even, odd) = lines.split_at_mut(len);
                let Some(y) = (2 * row + r).checked_sub(1).filter(|&y| y < h) else {
                    even.fill(T::ZERO);
                    odd.fill(T::ZERO);
                    continue;
                };
                let line = &p[y * w..][..w];
                for (k, pair) in line.chunks_exact(2).enumerate() {
                    odd[k] = pair[0];
                    even[k + 1] = pair[1];
                }
                // even[0] is the left padding; a last unpaired column, then right padding.
                even[0] = T::ZERO;
                let paired = w / 2;
                odd[paired] = if w % 2 == 1 { line[w - 1] } else { T::ZERO };
                odd[paired + 1..].fill(T::ZERO);
                even[paired + 1..].fill(T::ZERO);
            }
            // Bᵀ d on even and odd columns alike: rows (d0 − d2, d1 + d2, d2 − d1, d1 − d3).
            let line = |r: usize| &split[r * 2 * len..][..2 * len];
            let (l0, l1, l2, l3) = (line(0), line(1), line(2), line(3));
            let (d0, rest) = down.split_at_mut(2 * len);
            let (d1, rest) = rest.split_at_mut(2 * len);
            let (d2, d3) = rest.split_at_mut(2 * len);
            for x in 0..2 * len {
                d0[x] = l0[x] - l2[x];
                d1[x] = l1[x] + l2[x];
                d2[x] = l2[x] - l1[x];
                d3[x] = l1[x] - l3[x];
            }
            // · B along the row: (e[t] − e[t+1], o[t] + e[t+1], e[t+1] − o[t], o[t] − o[t+1]).
            let (k0, k1) = (cols.start, cols.end);
            for (r, d) in down.chunks_exact(2 * len).enumerate() {
                let (even, odd) = d.split_at(len);
                let (e, e1, o, o1) = (&even[k0..k1], &even[k0 + 1..=k1], &odd[k0..k1], &odd[k0 + 1..=k1]);
                let out = |s: usize| ((4 * r + s) * c + ch) * n + j0;
                let (v0, v1, v2, v3) = (out(0), out(1), out(2), out(3));
                let m = k1 - k0;
                v[v0..v0 + m].iter_mut().zip(e.iter().zip(e1)).for_each(|(v, (&a, &b))| *v = a - b);
                v[v1..v1 + m].iter_mut().zip(o.iter().zip(e1)).for_each(|(v, (&a, &b))| *v = a + b);
                v[v2..v2 + m].iter_mut().zip(e1.iter().zip(o)).for_each(|(v, (&a, &b))| *v = a - b);
                v[v3..v3 + m].iter_mut().zip(o.iter().zip(o1)).for_each(|(v, (&a, &b))| *v = a - b);
            }
        }
    });
}

/// `Aᵀ M A` for tiles `t0..t0 + n` of the products (16 row-major `m × n` matrices) into the
/// group's outputs (the last row or column of a tile is dropped at an odd edge). Per tile run
/// and output channel: each row of `Aᵀ M` over the run at once (contiguous), then `· A` along it.
fn transform_outputs<T: Float>(prod: &[T], m: usize, g: &Geometry, tiles: Tiles, t0: usize, n: usize, out: &mut [T]) {
    let (h, w) = (g.height, g.width);
    let plane = h * w;
    let mut u = vec![T::ZERO; 4 * tiles.cols];
    tiles.for_each_run(t0, n, |image, row, cols, j0| {
        let len = cols.len();
        for o in 0..m {
            let r: [&[T]; 16] = std::array::from_fn(|xi| &prod[(xi * m + o) * n + j0..][..len]);
            let p = &mut out[(image * m + o) * plane..][..plane];
            for a in 0..2 {
                let y = 2 * row + a;
                if y >= h {
                    continue;
                }
                // Row a of Aᵀ M: M[s] + M[4 + s] + M[8 + s] (a = 0), M[4 + s] − M[8 + s] − M[12 + s].
                for (s, u) in u.chunks_exact_mut(tiles.cols).enumerate() {
                    let u = &mut u[..len];
                    if a == 0 {
                        for (((u, &x), &y), &z) in u.iter_mut().zip(r[s]).zip(r[4 + s]).zip(r[8 + s]) {
                            *u = x + y + z;
                        }
                    } else {
                        for (((u, &x), &y), &z) in u.iter_mut().zip(r[4 + s]).zip(r[8 + s]).zip(r[12 + s]) {
                            *u = x - y - z;
                        }
                    }
                }
                let (u0, rest) = u.split_at(tiles.cols);
                let (u1, rest) = rest.split_at(tiles.cols);
                let (u2, u3) = rest.split_at(tiles.cols);
                // Output columns 2·cols.start ..: whole pairs, then at an odd edge one column.
                let line = &mut p[y * w + 2 * cols.start..(y + 1) * w];
                let pairs = (line.len() / 2).min(len);
                for (k, pair) in line.chunks_exact_mut(2).take(pairs).enumerate() {
                    pair[0] = u0[k] + u1[k] + u2[k];
                    pair[1] = u1[k] - u2[k] - u3[k];
                }
                if pairs < len {
                    line[2 * pairs] = u0[pairs] + u1[pairs] + u2[pairs];
                }
            }
        }
    });
}

/// The forward convolution (see `super::forward`) by F(2×2, 3×3): (B, C, H, W) → (B, M, H, W).
pub(super) fn forward<T: Float>(x: &[T], w: &[T], tail: Tail<T>, g: &Geometry, m: usize) -> Vec<T> {
    let (c, plane) = (g.channels, g.height * g.width);
    let tiles = Tiles { rows: g.height.div_ceil(2), cols: g.width.div_ceil(2) };
    let u = transformed_weights(w, m, c);
    let batch = x.len() / g.image();
    // A block of tiles, a multiple of 64 (the GEMM's micro-kernel height), and a group of whole
    // images that fills at least one block.
    let block = (BLOCK_ELEMENTS / (16 * (c + m)) / 64 * 64).max(64);
    let group = block.div_ceil(tiles.per_image()).clamp(1, batch.max(1));
    let block = block.min(group * tiles.per_image());
    let mut out = vec![T::ZERO; batch * m * plane];
    per_image(&mut out, group * m * plane, 16 * (c + m) * block, |i, y, scratch, threads| {
        let images = &x[i * group * g.image()..][..y.len() / (m * plane) * g.image()];
        let count = images.len() / g.image() * tiles.per_image();
        let (v, prod) = scratch.split_at_mut(16 * c * block);
        for t0 in (0..count).step_by(block) {
            let n = block.min(count - t0);
            transform_inputs(images, g, tiles, t0, n, v);
            for xi in 0..16 {
                let (u, v) = (&u[xi * m * c..][..m * c], &v[xi * c * n..][..c * n]);
                gemm(m, n, c, Mat::rows(u, c), Mat::rows(v, n), &mut prod[xi * m * n..][..m * n], false, threads);
            }
            transform_outputs(prod, m, g, tiles, t0, n, y);
        }
        for (k, y) in y.chunks_mut(m * plane).enumerate() {
            finish(y, tail.image(i * group + k, m * plane), plane);
        }
    });
    out
}

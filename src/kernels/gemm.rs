//! The SIMD GEMM shared by the AVX2 and AVX-512 sets: `c = act(a * W + bias)` with `W` packed
//! once at load ([`PackedWeights`]: row-major with `ldb` padded to 16 columns, and panel-major).
//!
//! Three bodies, chosen per shape by [`use_blocked`]:
//! * [`gemm_blocked`] + [`gemm_tile`] for `k >= 32` (every large 1x1 conv, the im2col'ed 3x3
//!   convs, the decoder): a cache-blocked loop nest over the panel-major weights with
//!   `S::BMR x S::BNP` panel tiles (AVX-512 12x32, AVX2 6x16), `a` read in place. It replaced
//!   `private_gemm_x86` (faer's micro-kernels), which packs the weights again on every call:
//!   measured with thread CPU time on the network's shapes (AVX-512, min of 60) it is 1.1-1.6x
//!   faster, e.g. 256x512x1024 1.65 vs 2.64 ms, 64x2304x256 0.47 vs 0.59 ms, 64x1024x512 0.39
//!   vs 0.56 ms; AVX2 6x16 1.1-1.3x (2.67 vs 3.42 ms on 256x512x1024).
//! * [`gemm_loops`] + [`gemm_tile`]: the register-tiled kernel over the row-major weights with
//!   `S::MR x S::NP` tiles (AVX-512 6x64); used for small k (the backbone's 16/24-channel 1x1
//!   convs, the stem) and m < 4.
//! * [`gemv_n1`]: `n == 1` (the decoder's last 1x1 conv), one dot product per row.
//!
//! Loop nest of [`gemm_loops`] (GotoBLAS-style, sized for a 48 KB L1 / >= 256 KB L2):
//! 1. blocks of weight panels whose `k x 16 x panels` floats fit the L2 budget;
//! 2. row tiles of `S::MR` rows of `a`;
//! 3. k blocks of at most [`KC`] (the weight rows of a block stay in L1/L2); `a` is read in
//!    place (six row pointers fit in registers, so packing would only cost time);
//! 4. tiles of `S::NP` panels: `ROWS x (NP * 16)` accumulators in registers over the k block;
//!    the first k block starts from zero, later ones from `c`; the last adds the bias and
//!    applies the activation.
//!
//! Loop nest of [`gemm_blocked`] (BLIS order): column blocks of [`NC`], k blocks of at most
//! [`KC`], row blocks of [`MC`], then column tiles outside row tiles, so one tile's
//! `kc x (BNP * 16)` weight panels stay in L1 while every row tile of the row block uses them.
//! Packing `a` as well was measured: no gain (its cost eats the shorter inner loop).

use super::simd::{act_v, load_n, store_n, Simd};
use super::{Act, PackedWeights};

const P: usize = PackedWeights::PANEL;

/// Largest k block.
pub(super) const KC: usize = 256;

/// Rows per row block of [`gemm_blocked`] (a multiple of both ISAs' `BMR`).
const MC: usize = 240;

/// Columns per column block of [`gemm_blocked`] (16 panels).
const NC: usize = 256;

/// Weight bytes per L2 block of panels.
const L2_BUDGET_BYTES: usize = 192 * 1024;

/// One `ROWS x (NV * LANES)` tile over one k block of `kc`.
///
/// `a`: the tile's first row at the k block's first column, rows `lda` apart. `b`: the tile's
/// first weight column at the k block's first row, rows `ldb` apart, panel `q` of the tile at
/// `b + q * pstride` (row-major weights: 16; panel-major: `16 k`). `c`: `ROWS` rows of stride `ldc`, `cols`
/// valid columns. `first`: start from zero (else from `c`); `last`: add `bias` and apply `act`.
// Index loops over the constant tile shape are deliberate: they unroll fully, which keeps the
// accumulator array in registers.
#[allow(clippy::needless_range_loop)]
#[inline(always)]
pub(super) unsafe fn gemm_tile<S: Simd, const ROWS: usize, const NV: usize>(
    kc: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
    pstride: usize,
    bias: *const f32,
    act: Act,
    c: *mut f32,
    ldc: usize,
    cols: usize,
    first: bool,
    last: bool,
) {
    // SAFETY: a holds ROWS rows of kc floats at stride lda; each of the tile's panels holds kc
    // rows of 16 floats at stride ldb; bias holds NV * LANES floats; c holds ROWS rows of
    // `cols` floats at stride ldc (gemm_loops, gemm_blocked).
    unsafe {
        let per_panel = P / S::LANES;
        let mut bp = [b; NV];
        for (v, p) in bp.iter_mut().enumerate() {
            *p = b.add((v / per_panel) * pstride + (v % per_panel) * S::LANES);
        }
        let mut acc = [[S::zero(); NV]; ROWS];
        if !first {
            for r in 0..ROWS {
                for v in 0..NV {
                    let col = v * S::LANES;
                    if col < cols {
                        acc[r][v] = load_n::<S>(c.add(r * ldc + col), (cols - col).min(S::LANES));
                    }
                }
            }
        }
        for kk in 0..kc {
            let mut bv = [S::zero(); NV];
            for v in 0..NV {
                bv[v] = S::load(bp[v].add(kk * ldb));
            }
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let av = S::splat(*a.add(r * lda + kk));
                for v in 0..NV {
                    acc_r[v] = S::fma(av, bv[v], acc_r[v]);
                }
            }
        }
        // Bias in registers; the activation in a second pass over the tile (in L1), which
        // keeps this body small enough for the accumulators to stay in registers.
        for v in 0..NV {
            let col = v * S::LANES;
            if col < cols {
                let n = (cols - col).min(S::LANES);
                let bv = if last {
                    S::load(bias.add(col))
                } else {
                    S::zero()
                };
                for r in 0..ROWS {
                    store_n::<S>(c.add(r * ldc + col), S::add(acc[r][v], bv), n);
                }
            }
        }
        if last && act != Act::None {
            for r in 0..ROWS {
                let row = c.add(r * ldc);
                let mut col = 0;
                while col < cols {
                    let n = (cols - col).min(S::LANES);
                    store_n::<S>(
                        row.add(col),
                        act_v::<S>(load_n::<S>(row.add(col), n), act),
                        n,
                    );
                    col += n;
                }
            }
        }
    }
}

/// Dispatch a tile of `rows <= 6` rows to its monomorphised body.
macro_rules! tile_rows {
    ($s:ty, $nv:literal, $rows:expr, $($args:expr),*) => {
        match $rows {
            1 => gemm_tile::<$s, 1, $nv>($($args),*),
            2 => gemm_tile::<$s, 2, $nv>($($args),*),
            3 => gemm_tile::<$s, 3, $nv>($($args),*),
            4 => gemm_tile::<$s, 4, $nv>($($args),*),
            5 => gemm_tile::<$s, 5, $nv>($($args),*),
            _ => gemm_tile::<$s, 6, $nv>($($args),*),
        }
    };
}
pub(super) use tile_rows;

/// Dispatch a tile of `rows <= 12` rows to its monomorphised body.
macro_rules! tile_rows12 {
    ($s:ty, $nv:literal, $rows:expr, $($args:expr),*) => {
        match $rows {
            1 => gemm_tile::<$s, 1, $nv>($($args),*),
            2 => gemm_tile::<$s, 2, $nv>($($args),*),
            3 => gemm_tile::<$s, 3, $nv>($($args),*),
            4 => gemm_tile::<$s, 4, $nv>($($args),*),
            5 => gemm_tile::<$s, 5, $nv>($($args),*),
            6 => gemm_tile::<$s, 6, $nv>($($args),*),
            7 => gemm_tile::<$s, 7, $nv>($($args),*),
            8 => gemm_tile::<$s, 8, $nv>($($args),*),
            9 => gemm_tile::<$s, 9, $nv>($($args),*),
            10 => gemm_tile::<$s, 10, $nv>($($args),*),
            11 => gemm_tile::<$s, 11, $nv>($($args),*),
            _ => gemm_tile::<$s, 12, $nv>($($args),*),
        }
    };
}
pub(super) use tile_rows12;

/// Arguments of one tile call, built by [`gemm_loops`].
pub(super) struct Tile {
    /// Rows of the tile (`<= S::MR`).
    pub rows: usize,
    /// Panels of the tile (`<= S::NP`).
    pub panels: usize,
    /// First row of a at the k block's first column.
    pub a: *const f32,
    /// Row stride of a.
    pub lda: usize,
    /// First weight column of the tile at the k block's first row.
    pub b: *const f32,
    /// Row stride of the weights.
    pub ldb: usize,
    /// Distance between the tile's weight panels.
    pub pstride: usize,
    /// Bias of the tile's first column.
    pub bias: *const f32,
    /// Output of the tile's first row and column.
    pub c: *mut f32,
    /// Valid columns.
    pub cols: usize,
    /// Length of the k block.
    pub kc: usize,
    /// First k block.
    pub first: bool,
    /// Last k block.
    pub last: bool,
}

/// The loop nest (see the module docs); `tile` runs one tile. `accumulate`: the first k block
/// starts from `c` too (`c += a * W`, then bias and activation).
#[inline(always)]
pub(super) unsafe fn gemm_loops<S: Simd>(
    m: usize,
    a: &[f32],
    lda: usize,
    w: &PackedWeights,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
    mut tile: impl FnMut(&Tile),
) {
    let (k, n, np) = (w.k, w.n, w.n_panels());
    let (ldb, per_panel) = (w.ldb, k * P * 4);
    let block = (L2_BUDGET_BYTES / per_panel).clamp(1, 64).div_ceil(S::NP) * S::NP;
    let n_kb = k.div_ceil(KC);
    let kc_max = k.div_ceil(n_kb);
    let (ap, bp, biasp, cp) = (a.as_ptr(), w.w.as_ptr(), w.bias.as_ptr(), c.as_mut_ptr());
    let mut j0 = 0;
    while j0 < np {
        let j1 = (j0 + block).min(np);
        let mut i = 0;
        while i < m {
            let rows = (m - i).min(S::MR);
            let mut k0 = 0;
            while k0 < k {
                let kc = (k - k0).min(kc_max);
                let mut j = j0;
                while j < j1 {
                    let panels = (j1 - j).min(S::NP);
                    // SAFETY: panels j..j+panels < np, rows i..i+rows < m: inside w and c.
                    let t = unsafe {
                        Tile {
                            rows,
                            panels,
                            a: ap.add(i * lda + k0),
                            lda,
                            b: bp.add(k0 * ldb + j * P),
                            ldb,
                            pstride: P,
                            bias: biasp.add(j * P),
                            c: cp.add(i * ldc + j * P),
                            cols: (n - j * P).min(panels * P),
                            kc,
                            first: k0 == 0 && !accumulate,
                            last: k0 + kc == k,
                        }
                    };
                    tile(&t);
                    j += panels;
                }
                k0 += kc;
            }
            i += rows;
        }
        j0 = j1;
    }
}

/// Whether [`gemm_blocked`] runs this shape (else [`gemm_loops`]): from k = 32 on (below that
/// the product is bound by writing `c` and the small-k tiles' fused epilogue wins or ties).
pub(super) fn use_blocked(m: usize, k: usize) -> bool {
    m >= 4 && k >= 32
}

/// The blocked loop nest over the panel-major weights (see the module docs); `tile` runs one
/// `rows <= S::BMR` by `panels <= S::BNP` tile. `accumulate`: the first k block starts from `c`.
#[inline(always)]
pub(super) unsafe fn gemm_blocked<S: Simd>(
    m: usize,
    a: &[f32],
    lda: usize,
    w: &PackedWeights,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
    mut tile: impl FnMut(&Tile),
) {
    let (k, n, np) = (w.k, w.n, w.n_panels());
    let n_kb = k.div_ceil(KC);
    let kc_max = k.div_ceil(n_kb);
    let (ap, bp, biasp, cp) = (
        a.as_ptr(),
        w.panels.as_ptr(),
        w.bias.as_ptr(),
        c.as_mut_ptr(),
    );
    let pstride = k * P;
    let mut j0 = 0;
    while j0 < np {
        let j1 = (j0 + NC / P).min(np);
        let mut k0 = 0;
        while k0 < k {
            let kc = (k - k0).min(kc_max);
            let mut i0 = 0;
            while i0 < m {
                let i1 = (i0 + MC).min(m);
                let mut j = j0;
                while j < j1 {
                    let panels = (j1 - j).min(S::BNP);
                    let mut i = i0;
                    while i < i1 {
                        let rows = (i1 - i).min(S::BMR);
                        // SAFETY: panels j..j+panels < np, rows i..i+rows < m, k rows
                        // k0..k0+kc < k: inside w.panels, a and c.
                        let t = unsafe {
                            Tile {
                                rows,
                                panels,
                                a: ap.add(i * lda + k0),
                                lda,
                                b: bp.add(j * pstride + k0 * P),
                                ldb: P,
                                pstride,
                                bias: biasp.add(j * P),
                                c: cp.add(i * ldc + j * P),
                                cols: (n - j * P).min(panels * P),
                                kc,
                                first: k0 == 0 && !accumulate,
                                last: k0 + kc == k,
                            }
                        };
                        tile(&t);
                        i += rows;
                    }
                    j += panels;
                }
                i0 = i1;
            }
            k0 += kc;
        }
        j0 = j1;
    }
}

/// `n == 1`: `c[p * ldc] = act(dot(a[p, ..], W[.., 0]) + bias[0])` (plus the old `c` when
/// `accumulate`), four vector accumulators per row (a 16-column panel would waste 15 of 16
/// lanes).
#[inline(always)]
pub(super) unsafe fn gemv_n1<S: Simd>(
    m: usize,
    a: &[f32],
    lda: usize,
    w: &PackedWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    let k = w.k;
    // The single weight column is strided by ldb; gather it once into a contiguous stack copy
    // when it fits (the network's case: k = 128), else read it strided per element.
    const MAX_K: usize = 2048;
    let mut col = [0.0f32; MAX_K];
    if k > MAX_K {
        // SAFETY: forwarded contract; the scalar body is the reference.
        unsafe { super::scalar::gemm_into(m, a, lda, w, act, c, ldc, accumulate) };
        return;
    }
    for (kk, v) in col[..k].iter_mut().enumerate() {
        *v = w.w[kk * w.ldb];
    }
    let (ap, wp, step) = (a.as_ptr(), col.as_ptr(), 4 * S::LANES);
    for p in 0..m {
        // SAFETY: row p < m of a holds k floats (validated); col holds k floats.
        unsafe {
            let row = ap.add(p * lda);
            let mut acc = [S::zero(); 4];
            let mut kk = 0;
            while kk + step <= k {
                for (u, x) in acc.iter_mut().enumerate() {
                    let off = kk + u * S::LANES;
                    *x = S::fma(S::load(row.add(off)), S::load(wp.add(off)), *x);
                }
                kk += step;
            }
            while kk < k {
                let n = (k - kk).min(S::LANES);
                acc[0] = S::fma(
                    load_n::<S>(row.add(kk), n),
                    load_n::<S>(wp.add(kk), n),
                    acc[0],
                );
                kk += n;
            }
            let sum = S::add(S::add(acc[0], acc[1]), S::add(acc[2], acc[3]));
            let o = c.get_unchecked_mut(p * ldc);
            let old = if accumulate { *o } else { 0.0 };
            *o = act.apply(old + S::hsum(sum) + w.bias[0]);
        }
    }
}

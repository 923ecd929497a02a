//! The SIMD GEMM shared by the AVX2 and AVX-512 sets: `c = act(a * W + bias)` with `W` row-major,
//! `ldb` padded to 16 columns ([`PackedWeights`]).
//!
//! Two bodies, chosen per shape by [`use_external`]:
//! * [`gemm_external`]: `private_gemm_x86`, the hand-written micro-kernels behind faer 0.24's
//!   `matmul` (called directly with our instruction set, so the AVX2 set really runs AVX2),
//!   followed by a bias + activation pass per cache-sized row chunk. Faster from k = 32 on.
//! * [`gemm_loops`] + [`gemm_tile`]: our own register-tiled kernel with the epilogue fused;
//!   used for small k (the backbone's 16/24-channel 1x1 convs, the stem) and m < 4.
//! * [`gemv_n1`]: `n == 1` (the decoder's last 1x1 conv), one dot product per row.
//!
//! Our own kernel's loop nest (GotoBLAS-style, sized for a 48 KB L1 / >= 256 KB L2):
//! 1. blocks of weight panels whose `k x 16 x panels` floats fit the L2 budget;
//! 2. row tiles of `S::MR` rows of `a`;
//! 3. k blocks of at most [`KC`] (the weight rows of a block stay in L1/L2); `a` is read in
//!    place (six row pointers fit in registers, so packing would only cost time);
//! 4. tiles of `S::NP` panels: `ROWS x (NP * 16)` accumulators in registers over the k block;
//!    the first k block starts from zero, later ones from `c`; the last adds the bias and
//!    applies the activation.

use super::simd::{act_v, load_n, store_n, Simd};
use super::{Act, PackedWeights};

const P: usize = PackedWeights::PANEL;

/// Largest k block.
pub(super) const KC: usize = 256;

/// Weight bytes per L2 block of panels.
const L2_BUDGET_BYTES: usize = 192 * 1024;

/// One `ROWS x (NV * LANES)` tile over one k block of `kc`.
///
/// `a`: the tile's first row at the k block's first column, rows `lda` apart. `b`: the tile's first weight column at the k block's
/// first row, rows `ldb` apart. `c`: `ROWS` rows of stride `ldc`, `cols`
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
    bias: *const f32,
    act: Act,
    c: *mut f32,
    ldc: usize,
    cols: usize,
    first: bool,
    last: bool,
) {
    // SAFETY: a holds ROWS rows of kc floats at stride lda; b holds kc rows of NV * LANES floats at stride ldb; bias
    // holds NV * LANES floats; c holds ROWS rows of `cols` floats at stride ldc (gemm_loops).
    unsafe {
        let mut bp = [b; NV];
        for (v, p) in bp.iter_mut().enumerate() {
            *p = b.add(v * S::LANES);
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

/// Whether the external kernels are faster for this shape. Measured on the network's shapes
/// (benches/kernels.rs): they win from k = 32 on; below that the product is bound by writing
/// `c` and the fused epilogue of our own tiles wins or ties. Their AVX-512 f32 micro-kernel is
/// 96 columns of `c` wide, so narrow outputs (n < 32) stay on our tiles there.
pub(super) fn use_external(m: usize, k: usize, n: usize, lanes: usize) -> bool {
    m >= 4 && k >= 32 && (lanes < 16 || n >= 32)
}

/// Rows per call of the external GEMM, so the output block is still in cache for the bias and
/// activation pass.
fn rows_per_chunk(m: usize, n: usize) -> usize {
    const OUT_BLOCK_BYTES: usize = 256 * 1024;
    (OUT_BLOCK_BYTES / (4 * n)).max(96).min(m)
}

/// The same product through `private_gemm_x86` (faer's hand-written micro-kernels) with the
/// given instruction set, then bias + activation over each row chunk while it is in cache.
/// `accumulate`: the product is added to `c` (its `Accum::Add`).
#[inline(always)]
pub(super) unsafe fn gemm_external<S: Simd>(
    instr: private_gemm_x86::InstrSet,
    m: usize,
    a: &[f32],
    lda: usize,
    w: &PackedWeights,
    act: Act,
    c: &mut [f32],
    ldc: usize,
    accumulate: bool,
) {
    use private_gemm_x86 as pg;
    let (k, n) = (w.k, w.n);
    let one = 1.0f32;
    let chunk = rows_per_chunk(m, n);
    let (ap, cp, bias) = (a.as_ptr(), c.as_mut_ptr(), w.bias.as_ptr());
    let mut i = 0;
    while i < m {
        let rows = chunk.min(m - i);
        // SAFETY: rows i..i+rows of a (k floats, stride lda) and c (n floats, stride ldc) and the
        // k x n weights (stride ldb) are inside the buffers validated by api.rs; the callee reads
        // and writes exactly those elements. Strides are in elements.
        unsafe {
            pg::gemm(
                pg::DType::F32,
                pg::IType::U64,
                instr,
                rows,
                n,
                k,
                cp.add(i * ldc) as *mut (),
                ldc as isize,
                1,
                std::ptr::null(),
                std::ptr::null(),
                pg::DstKind::Full,
                if accumulate {
                    pg::Accum::Add
                } else {
                    pg::Accum::Replace
                },
                ap.add(i * lda) as *const (),
                lda as isize,
                1,
                false,
                std::ptr::null(),
                0,
                w.w.as_ptr() as *const (),
                w.ldb as isize,
                1,
                false,
                &raw const one as *const (),
                1,
            );
            for r in i..i + rows {
                let row = cp.add(r * ldc);
                let mut col = 0;
                while col < n {
                    let cnt = (n - col).min(S::LANES);
                    let v = S::add(load_n::<S>(row.add(col), cnt), S::load(bias.add(col)));
                    store_n::<S>(row.add(col), act_v::<S>(v, act), cnt);
                    col += cnt;
                }
            }
        }
        i += rows;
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

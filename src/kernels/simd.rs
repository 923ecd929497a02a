//! Generic SIMD bodies, written once against the [`Simd`] trait and instantiated per ISA by
//! [`simd_entry_points!`] inside `#[target_feature]` wrappers (avx2.rs, avx512.rs).
//!
//! Every body is `#[inline(always)]` so it is compiled with the wrapper's target features.
//! Channel loops do full vectors, then one partial vector (`load_part` / `store_part`: masked
//! on AVX-512, `maskload`/`maskstore` on AVX2). Arguments are validated by `api.rs`; the raw
//! pointer arithmetic below stays inside the lengths checked there.

use std::ops::Range;

use super::{scalar, Act};

/// One SIMD register type of f32 lanes and the operations the bodies need.
///
/// # Safety
/// Implementations use ISA intrinsics: call only from code compiled with (and running on a CPU
/// with) the ISA's features. Pointers must be valid for `LANES` (or `n`) floats.
pub(super) unsafe trait Simd {
    /// f32 lanes per register.
    const LANES: usize;
    /// GEMM micro-tile rows.
    const MR: usize;
    /// GEMM micro-tile width in 16-column panels.
    const NP: usize;
    /// Rows of the blocked GEMM's tile (`gemm::gemm_blocked`).
    const BMR: usize;
    /// Width of the blocked GEMM's tile in 16-column panels.
    const BNP: usize;
    /// The register type.
    type V: Copy;
    unsafe fn splat(x: f32) -> Self::V;
    unsafe fn load(p: *const f32) -> Self::V;
    unsafe fn store(p: *mut f32, v: Self::V);
    /// Lanes `0..n` from memory (`n < LANES`), the rest zero; reads only `n` floats.
    unsafe fn load_part(p: *const f32, n: usize) -> Self::V;
    /// Writes lanes `0..n` only.
    unsafe fn store_part(p: *mut f32, v: Self::V, n: usize);
    unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn sub(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn mul(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn div(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn min(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn max(a: Self::V, b: Self::V) -> Self::V;
    /// `a * b + c`, fused.
    unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    /// Round to nearest integer (ties even).
    unsafe fn round(a: Self::V) -> Self::V;
    /// `2^n` for integer-valued `n` in `-126..=127`.
    unsafe fn pow2i(n: Self::V) -> Self::V;
    unsafe fn hsum(a: Self::V) -> f32;
    unsafe fn zero() -> Self::V {
        // SAFETY: forwarded contract.
        unsafe { Self::splat(0.0) }
    }
}

/// Load `n <= LANES` floats (full or partial).
#[inline(always)]
pub(super) unsafe fn load_n<S: Simd>(p: *const f32, n: usize) -> S::V {
    // SAFETY: p valid for n floats (caller).
    unsafe {
        if n == S::LANES {
            S::load(p)
        } else {
            S::load_part(p, n)
        }
    }
}

#[inline(always)]
pub(super) unsafe fn store_n<S: Simd>(p: *mut f32, v: S::V, n: usize) {
    // SAFETY: p valid for n floats (caller).
    unsafe {
        if n == S::LANES {
            S::store(p, v)
        } else {
            S::store_part(p, v, n)
        }
    }
}

/// `exp(x)`, Cephes-style: `2^n * p(r)`, relative error about 2e-7 for `|x| <= 87`.
#[inline(always)]
unsafe fn exp<S: Simd>(x: S::V) -> S::V {
    // SAFETY: register-only arithmetic.
    unsafe {
        let x = S::min(S::max(x, S::splat(-87.0)), S::splat(87.0));
        let n = S::round(S::mul(x, S::splat(std::f32::consts::LOG2_E)));
        let r = S::fma(n, S::splat(-0.693_359_4), x);
        let r = S::fma(n, S::splat(2.121_944_4e-4), r);
        let mut y = S::splat(1.987_569_1e-4);
        for c in [
            1.398_199_9e-3,
            8.333_452e-3,
            4.166_579_6e-2,
            1.666_666_5e-1,
            5e-1,
        ] {
            y = S::fma(y, r, S::splat(c));
        }
        let r2 = S::mul(r, r);
        let y = S::add(S::fma(y, r2, r), S::splat(1.0));
        S::mul(y, S::pow2i(n))
    }
}

/// Vector form of [`Act::apply`] (same operation order; sigmoid via [`exp`]).
#[inline(always)]
pub(super) unsafe fn act_v<S: Simd>(v: S::V, act: Act) -> S::V {
    // SAFETY: register-only arithmetic.
    unsafe {
        match act {
            Act::None => v,
            Act::Relu => S::max(v, S::zero()),
            Act::Relu6 => S::min(S::max(v, S::zero()), S::splat(6.0)),
            Act::HardSwish => S::mul(v, hsig::<S>(v)),
            Act::HardSigmoid => hsig::<S>(v),
            Act::Sigmoid => {
                let one = S::splat(1.0);
                S::div(one, S::add(one, exp::<S>(S::sub(S::zero(), v))))
            }
        }
    }
}

#[inline(always)]
unsafe fn hsig<S: Simd>(v: S::V) -> S::V {
    // SAFETY: register-only arithmetic.
    unsafe {
        let t = S::min(S::max(S::add(v, S::splat(3.0)), S::zero()), S::splat(6.0));
        // Multiply by 1/6 rather than divide (a division per vector costs more than the rest
        // of the op); differs from `x / 6` by at most one ulp.
        S::mul(t, S::splat(1.0 / 6.0))
    }
}

// ---------------------------------------------------------------- elementwise

/// A per-vector operation for [`map_rows`]. A trait with `#[inline(always)]` methods rather than
/// a closure: closures are separate functions without the caller's target features, and LLVM
/// would call them out of line, one call per vector.
pub(super) trait VecMap<S: Simd> {
    /// The result for the vector `v` of channels `ch..ch + n`.
    unsafe fn map(&self, v: S::V, ch: usize, n: usize) -> S::V;
}

/// `act(v)`.
pub(super) struct ActMap(pub Act);

impl<S: Simd> VecMap<S> for ActMap {
    #[inline(always)]
    unsafe fn map(&self, v: S::V, _ch: usize, _n: usize) -> S::V {
        // SAFETY: register-only arithmetic.
        unsafe { act_v::<S>(v, self.0) }
    }
}

/// `act(v * s[ch])`.
struct ScaleMap(*const f32, Act);

impl<S: Simd> VecMap<S> for ScaleMap {
    #[inline(always)]
    unsafe fn map(&self, v: S::V, ch: usize, n: usize) -> S::V {
        // SAFETY: s holds c floats and ch + n <= c (caller).
        unsafe { act_v::<S>(S::mul(v, load_n::<S>(self.0.add(ch), n)), self.1) }
    }
}

/// `v * s`.
struct MulMap(f32);

impl<S: Simd> VecMap<S> for MulMap {
    #[inline(always)]
    unsafe fn map(&self, v: S::V, _ch: usize, _n: usize) -> S::V {
        // SAFETY: register-only arithmetic.
        unsafe { S::mul(v, S::splat(self.0)) }
    }
}

/// `dst[p, ch] = f(src[p, ch])` over `pixels x c` (src may equal dst).
#[inline(always)]
pub(super) unsafe fn map_rows<S: Simd>(
    src: *const f32,
    ld_src: usize,
    dst: *mut f32,
    ld_dst: usize,
    pixels: usize,
    c: usize,
    f: &impl VecMap<S>,
) {
    for p in 0..pixels {
        // SAFETY: p < pixels, ch < c: inside both validated buffers.
        unsafe {
            let (s, d) = (src.add(p * ld_src), dst.add(p * ld_dst));
            let mut ch = 0;
            while ch < c {
                let n = (c - ch).min(S::LANES);
                store_n::<S>(d.add(ch), f.map(load_n::<S>(s.add(ch), n), ch, n), n);
                ch += n;
            }
        }
    }
}

#[inline(always)]
pub(super) unsafe fn act<S: Simd>(
    src: Option<&[f32]>,
    ld_src: usize,
    dst: &mut [f32],
    ld_dst: usize,
    pixels: usize,
    c: usize,
    act: Act,
) {
    let d = dst.as_mut_ptr();
    let (s, ld_s) = match src {
        Some(s) => (s.as_ptr(), ld_src),
        None => (d as *const f32, ld_dst),
    };
    // Dense buffers are one long row (no per-pixel tails when c is small, e.g. c = 1).
    let (pixels, c) = if ld_s == c && ld_dst == c {
        (1, pixels * c)
    } else {
        (pixels, c)
    };
    // SAFETY: validated buffers; in place reads each vector before writing it.
    unsafe { map_rows::<S>(s, ld_s, d, ld_dst, pixels, c, &ActMap(act)) }
}

#[inline(always)]
pub(super) unsafe fn scale<S: Simd>(
    x: &mut [f32],
    pixels: usize,
    c: usize,
    ld: usize,
    s: &[f32],
    act: Act,
) {
    let (xp, sp) = (x.as_mut_ptr(), s.as_ptr());
    // SAFETY: validated buffers; s holds c floats.
    unsafe { map_rows::<S>(xp, ld, xp, ld, pixels, c, &ScaleMap(sp, act)) }
}

#[inline(always)]
pub(super) unsafe fn scale_add<S: Simd>(
    x: &[f32],
    ld_x: usize,
    s: &[f32],
    acc: &mut [f32],
    ld_acc: usize,
    pixels: usize,
    c: usize,
    accumulate: bool,
) {
    let (xp, sp, ap) = (x.as_ptr(), s.as_ptr(), acc.as_mut_ptr());
    for p in 0..pixels {
        // SAFETY: validated buffers.
        unsafe {
            let (xr, ar) = (xp.add(p * ld_x), ap.add(p * ld_acc));
            let mut ch = 0;
            while ch < c {
                let n = (c - ch).min(S::LANES);
                let v = S::mul(load_n::<S>(xr.add(ch), n), load_n::<S>(sp.add(ch), n));
                let v = if accumulate {
                    S::add(load_n::<S>(ar.add(ch), n), v)
                } else {
                    v
                };
                store_n::<S>(ar.add(ch), v, n);
                ch += n;
            }
        }
    }
}

#[inline(always)]
pub(super) unsafe fn add<S: Simd>(
    x: &mut [f32],
    ld_x: usize,
    y: &[f32],
    ld_y: usize,
    pixels: usize,
    c: usize,
    act: Act,
) {
    let (xp, yp) = (x.as_mut_ptr(), y.as_ptr());
    for p in 0..pixels {
        // SAFETY: validated buffers.
        unsafe {
            let (xr, yr) = (xp.add(p * ld_x), yp.add(p * ld_y));
            let mut ch = 0;
            while ch < c {
                let n = (c - ch).min(S::LANES);
                let v = S::add(load_n::<S>(xr.add(ch), n), load_n::<S>(yr.add(ch), n));
                store_n::<S>(xr.add(ch), act_v::<S>(v, act), n);
                ch += n;
            }
        }
    }
}

#[inline(always)]
pub(super) unsafe fn mul_map<S: Simd>(
    x: &mut [f32],
    pixels: usize,
    c: usize,
    ld: usize,
    s: &[f32],
) {
    let xp = x.as_mut_ptr();
    for (p, &sv) in s[..pixels].iter().enumerate() {
        // SAFETY: validated buffers.
        unsafe {
            let xr = xp.add(p * ld);
            map_rows::<S>(xr, 0, xr, 0, 1, c, &MulMap(sv));
        }
    }
}

#[inline(always)]
pub(super) unsafe fn pool<S: Simd>(
    x: &[f32],
    pixels: usize,
    c: usize,
    ld: usize,
    avg: Option<&mut [f32]>,
    max: Option<&mut [f32]>,
) {
    let xp = x.as_ptr();
    let avg_p = avg.map(|a| a.as_mut_ptr());
    let max_p = max.map(|m| m.as_mut_ptr());
    let mut ch = 0;
    while ch < c {
        // Four vectors of channels per pass over the pixels.
        let n_all = (c - ch).min(4 * S::LANES);
        let mut sum = [S::zero(); 4];
        // SAFETY: validated buffers; every lane read is a channel < c of a pixel < pixels.
        unsafe {
            let mut mx = [S::splat(f32::NEG_INFINITY); 4];
            for p in 0..pixels {
                let row = xp.add(p * ld + ch);
                for u in 0..4 {
                    let off = u * S::LANES;
                    if off >= n_all {
                        break;
                    }
                    let v = load_n::<S>(row.add(off), (n_all - off).min(S::LANES));
                    sum[u] = S::add(sum[u], v);
                    mx[u] = S::max(mx[u], v);
                }
            }
            let inv = S::splat(pixels as f32);
            for u in 0..4 {
                let off = u * S::LANES;
                if off >= n_all {
                    break;
                }
                let n = (n_all - off).min(S::LANES);
                if let Some(a) = avg_p {
                    store_n::<S>(a.add(ch + off), S::div(sum[u], inv), n);
                }
                if let Some(m) = max_p {
                    store_n::<S>(m.add(ch + off), mx[u], n);
                }
            }
        }
        ch += n_all;
    }
}

/// Cosine similarity: dot and squared norm per pixel, then `dot / (max(|x|, eps) * max(|r|,
/// eps))` (equal to PyTorch's normalise-then-sum up to rounding).
#[inline(always)]
pub(super) unsafe fn cosine<S: Simd>(
    x: &[f32],
    pixels: usize,
    c: usize,
    ld: usize,
    r: &[f32],
    out: &mut [f32],
) {
    let rp = r.as_ptr();
    let nr = r[..c]
        .iter()
        .map(|v| v * v)
        .sum::<f32>()
        .sqrt()
        .max(scalar::COSINE_EPS);
    for (p, o) in out[..pixels].iter_mut().enumerate() {
        // SAFETY: validated buffers.
        unsafe {
            let xr = x.as_ptr().add(p * ld);
            let (mut dot, mut sq) = (S::zero(), S::zero());
            let mut ch = 0;
            while ch < c {
                let n = (c - ch).min(S::LANES);
                let xv = load_n::<S>(xr.add(ch), n);
                dot = S::fma(xv, load_n::<S>(rp.add(ch), n), dot);
                sq = S::fma(xv, xv, sq);
                ch += n;
            }
            let nx = S::hsum(sq).sqrt().max(scalar::COSINE_EPS);
            *o = S::hsum(dot) / nx / nr;
        }
    }
}

/// Bilinear resize vectorised over channels, same operation order as the scalar body.
#[inline(always)]
pub(super) unsafe fn resize<S: Simd>(
    input: &[f32],
    h_in: usize,
    w_in: usize,
    c: usize,
    ld_in: usize,
    out: &mut [f32],
    h_out: usize,
    w_out: usize,
    ld_out: usize,
    rows: Range<usize>,
) {
    let sy = h_in as f32 / h_out as f32;
    let sx = w_in as f32 / w_out as f32;
    let (ip, op) = (input.as_ptr(), out.as_mut_ptr());
    // Column indices and weights for a block of output columns, computed once per call and
    // block (not per row), on the stack.
    let mut xi = [(0usize, 0usize); XB];
    let mut xl = [(0.0f32, 0.0f32); XB];
    let mut ox0 = 0;
    while ox0 < w_out {
        let nb = (w_out - ox0).min(XB);
        for q in 0..nb {
            let (x0, x1, l0, l1) = scalar::bilinear_index(sx, ox0 + q, w_in, w_out);
            xi[q] = (x0 * ld_in, x1 * ld_in);
            xl[q] = (l0, l1);
        }
        if c < FEW {
            // SAFETY: as below.
            unsafe {
                resize_few::<S>(
                    ip,
                    w_in,
                    c,
                    ld_in,
                    op,
                    (sy, h_in, h_out),
                    ox0,
                    nb,
                    &xi,
                    &xl,
                    w_out,
                    ld_out,
                    rows.clone(),
                )
            };
            ox0 += nb;
            continue;
        }
        for oy in rows.clone() {
            let (y0, y1, ly0, ly1) = scalar::bilinear_index(sy, oy, h_in, h_out);
            // SAFETY: y0, y1 < h_in, x0, x1 < w_in, channels < c: inside the validated buffers;
            // output pixel (oy - rows.start, ox) < rows.len() * w_out.
            unsafe {
                let (r0, r1) = (ip.add(y0 * w_in * ld_in), ip.add(y1 * w_in * ld_in));
                let orow = op.add(((oy - rows.start) * w_out + ox0) * ld_out);
                let (vy0, vy1) = (S::splat(ly0), S::splat(ly1));
                for q in 0..nb {
                    let ((a, b), (lx0, lx1)) = (xi[q], xl[q]);
                    let (p00, p01, p10, p11) = (r0.add(a), r0.add(b), r1.add(a), r1.add(b));
                    let o = orow.add(q * ld_out);
                    let (vx0, vx1) = (S::splat(lx0), S::splat(lx1));
                    let mut ch = 0;
                    while ch < c {
                        let n = (c - ch).min(S::LANES);
                        let t0 = S::add(
                            S::mul(load_n::<S>(p00.add(ch), n), vx0),
                            S::mul(load_n::<S>(p01.add(ch), n), vx1),
                        );
                        let t1 = S::add(
                            S::mul(load_n::<S>(p10.add(ch), n), vx0),
                            S::mul(load_n::<S>(p11.add(ch), n), vx1),
                        );
                        store_n::<S>(o.add(ch), S::add(S::mul(t0, vy0), S::mul(t1, vy1)), n);
                        ch += n;
                    }
                }
            }
        }
        ox0 += nb;
    }
}

/// Output columns [`resize`] handles per block (indices and weights on the stack).
const XB: usize = 256;

/// Channels below which [`resize`] does not vectorise over channels but caches rows.
const FEW: usize = 4;

/// [`resize`] of one block of `nb` output columns (from `ox0`; `xi`, `xl` its column indices
/// and weights) with fewer than [`FEW`] channels (the 1-channel logits upsampled x4 at the end of
/// the network): each input row's horizontal blend is computed once into one of two cached
/// rows (a x4 upsampling reuses it for four output rows, and the next output row's `y0` is
/// usually the previous row's `y1`), then each output row is the vertical blend of its two
/// cached rows, vectorised over the row. The scalar body's operation order for every value
/// (`t0 = r0[a] * lx0 + r0[b] * lx1`, `t1` the same on row `y1`, `out = t0 * ly0 + t1 * ly1`), so
/// the same bits.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn resize_few<S: Simd>(
    ip: *const f32,
    w_in: usize,
    c: usize,
    ld_in: usize,
    op: *mut f32,
    (sy, h_in, h_out): (f32, usize, usize),
    ox0: usize,
    nb: usize,
    xi: &[(usize, usize)],
    xl: &[(f32, f32)],
    w_out: usize,
    ld_out: usize,
    rows: Range<usize>,
) {
    const CAP: usize = XB * (FEW - 1);
    let n = nb * c;
    debug_assert!(n <= CAP);
    let mut cache = [[0.0f32; CAP]; 2];
    let mut held = [usize::MAX; 2];
    // SAFETY: as in `resize`: rows y < h_in, columns from xi inside the input, output pixels
    // (oy - rows.start, ox0 + q) inside `out`.
    unsafe {
        let fill = |row: &mut [f32; CAP], y: usize| {
            let r = ip.add(y * w_in * ld_in);
            for q in 0..nb {
                let ((a, b), (lx0, lx1)) = (xi[q], xl[q]);
                for ch in 0..c {
                    row[q * c + ch] = *r.add(a + ch) * lx0 + *r.add(b + ch) * lx1;
                }
            }
        };
        for oy in rows.clone() {
            let (y0, y1, ly0, ly1) = scalar::bilinear_index(sy, oy, h_in, h_out);
            // Slot of y0, then of y1 (never evicting y0's).
            let s0 = match held.iter().position(|&h| h == y0) {
                Some(s) => s,
                None => {
                    let s = usize::from(held[0] == y1);
                    fill(&mut cache[s], y0);
                    held[s] = y0;
                    s
                }
            };
            let s1 = match held.iter().position(|&h| h == y1) {
                Some(s) => s,
                None => {
                    let s = 1 - s0;
                    fill(&mut cache[s], y1);
                    held[s] = y1;
                    s
                }
            };
            let (t0, t1) = (cache[s0].as_ptr(), cache[s1].as_ptr());
            let orow = op.add(((oy - rows.start) * w_out + ox0) * ld_out);
            if ld_out == c {
                let (vy0, vy1) = (S::splat(ly0), S::splat(ly1));
                let mut e = 0;
                while e < n {
                    let m = (n - e).min(S::LANES);
                    let v = S::add(
                        S::mul(load_n::<S>(t0.add(e), m), vy0),
                        S::mul(load_n::<S>(t1.add(e), m), vy1),
                    );
                    store_n::<S>(orow.add(e), v, m);
                    e += m;
                }
            } else {
                for q in 0..nb {
                    for ch in 0..c {
                        let e = q * c + ch;
                        *orow.add(q * ld_out + ch) = *t0.add(e) * ly0 + *t1.add(e) * ly1;
                    }
                }
            }
        }
    }
}

/// Generates the table entry points of one ISA: `#[target_feature]` wrappers around the generic
/// bodies above (and the ISA's own `gemm`, which picks tile shapes).
macro_rules! simd_entry_points {
    ($s:ty, $feat:literal) => {
        use std::ops::Range;

        use super::simd;
        use super::{Act, Conv3x3Weights, DepthwiseWeights, PackedWeights, Window};

        #[target_feature(enable = $feat)]
        pub(super) unsafe fn depthwise(
            input: &[f32],
            in_row0: usize,
            h: usize,
            w: usize,
            ld_in: usize,
            wt: &DepthwiseWeights,
            win: Window,
            act: Act,
            out: &mut [f32],
            ld_out: usize,
            rows: Range<usize>,
        ) {
            // SAFETY: arguments validated by api.rs; features enabled on this function.
            unsafe {
                super::depthwise::depthwise::<$s>(
                    input, in_row0, h, w, ld_in, wt, win, act, out, ld_out, rows,
                )
            }
        }

        #[target_feature(enable = $feat)]
        pub(super) unsafe fn conv3x3(
            input: &[f32],
            h: usize,
            w: usize,
            ld_in: usize,
            wt: &Conv3x3Weights,
            win: Window,
            act: Act,
            out: &mut [f32],
            ld_out: usize,
            rows: Range<usize>,
            scratch: &mut [f32],
        ) {
            if wt.cin <= super::conv3x3::MAX_CIN {
                // SAFETY: arguments validated by api.rs.
                return unsafe {
                    super::conv3x3::conv3x3_direct::<$s>(
                        input, h, w, ld_in, wt, win, act, out, ld_out, rows,
                    )
                };
            }
            // SAFETY: arguments validated by api.rs; this ISA's gemm has the same contract.
            unsafe {
                super::scalar::conv3x3_with(
                    gemm, input, h, w, ld_in, wt, win, act, out, ld_out, rows, scratch,
                )
            }
        }

        #[target_feature(enable = $feat)]
        pub(super) unsafe fn act(
            src: Option<&[f32]>,
            ld_src: usize,
            dst: &mut [f32],
            ld_dst: usize,
            pixels: usize,
            c: usize,
            act: Act,
        ) {
            // SAFETY: arguments validated by api.rs.
            unsafe { simd::act::<$s>(src, ld_src, dst, ld_dst, pixels, c, act) }
        }

        #[target_feature(enable = $feat)]
        pub(super) unsafe fn pool(
            x: &[f32],
            pixels: usize,
            c: usize,
            ld: usize,
            avg: Option<&mut [f32]>,
            max: Option<&mut [f32]>,
        ) {
            // SAFETY: arguments validated by api.rs.
            unsafe { simd::pool::<$s>(x, pixels, c, ld, avg, max) }
        }

        #[target_feature(enable = $feat)]
        pub(super) unsafe fn scale(
            x: &mut [f32],
            pixels: usize,
            c: usize,
            ld: usize,
            s: &[f32],
            act: Act,
        ) {
            // SAFETY: arguments validated by api.rs.
            unsafe { simd::scale::<$s>(x, pixels, c, ld, s, act) }
        }

        #[target_feature(enable = $feat)]
        pub(super) unsafe fn scale_add(
            x: &[f32],
            ld_x: usize,
            s: &[f32],
            acc: &mut [f32],
            ld_acc: usize,
            pixels: usize,
            c: usize,
            accumulate: bool,
        ) {
            // SAFETY: arguments validated by api.rs.
            unsafe { simd::scale_add::<$s>(x, ld_x, s, acc, ld_acc, pixels, c, accumulate) }
        }

        #[target_feature(enable = $feat)]
        pub(super) unsafe fn add(
            x: &mut [f32],
            ld_x: usize,
            y: &[f32],
            ld_y: usize,
            pixels: usize,
            c: usize,
            act: Act,
        ) {
            // SAFETY: arguments validated by api.rs.
            unsafe { simd::add::<$s>(x, ld_x, y, ld_y, pixels, c, act) }
        }

        #[target_feature(enable = $feat)]
        pub(super) unsafe fn mul_map(x: &mut [f32], pixels: usize, c: usize, ld: usize, s: &[f32]) {
            // SAFETY: arguments validated by api.rs.
            unsafe { simd::mul_map::<$s>(x, pixels, c, ld, s) }
        }

        #[target_feature(enable = $feat)]
        pub(super) unsafe fn resize(
            input: &[f32],
            h_in: usize,
            w_in: usize,
            c: usize,
            ld_in: usize,
            out: &mut [f32],
            h_out: usize,
            w_out: usize,
            ld_out: usize,
            rows: Range<usize>,
        ) {
            // SAFETY: arguments validated by api.rs.
            unsafe {
                simd::resize::<$s>(input, h_in, w_in, c, ld_in, out, h_out, w_out, ld_out, rows)
            }
        }

        #[target_feature(enable = $feat)]
        pub(super) unsafe fn cosine(
            x: &[f32],
            pixels: usize,
            c: usize,
            ld: usize,
            r: &[f32],
            out: &mut [f32],
        ) {
            // SAFETY: arguments validated by api.rs.
            unsafe { simd::cosine::<$s>(x, pixels, c, ld, r, out) }
        }
    };
}
pub(super) use simd_entry_points;

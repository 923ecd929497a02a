//! AVX2 bodies of the ground-plane kernels: full vector blocks here, tails in the scalar code.
//! Same bits as the scalar reference (no FMA: multiplies and adds in the scalar order).
//! Callers (the `CloudKernels` methods) have checked every length; each function requires
//! AVX2 and FMA (the `Isa::Avx2` check).

use std::arch::x86_64::*;

use super::{scalar, DeprojectRowOut, DeprojectRowParams, GridCodeParams, PlaneLabelParams};

/// The labelling state of one row, shared by [`plane_labels`] and [`plane_labels_mask`]: the
/// broadcast constants and the per-lane on-plane / no-depth counts (each lane sees at most
/// n / 8 pixels: no overflow).
struct Labeller {
    scale: __m256,
    row_term: __m256,
    d: __m256,
    t0: __m256,
    t1: __m256,
    abs_mask: __m256,
    two: __m256i,
    one: __m256i,
    zero: __m256i,
    on_acc: __m256i,
    nd_acc: __m256i,
}

impl Labeller {
    #[target_feature(enable = "avx2,fma")]
    unsafe fn new(p: PlaneLabelParams) -> Self {
        Self {
            scale: _mm256_set1_ps(p.scale_m),
            row_term: _mm256_set1_ps(p.row_term),
            d: _mm256_set1_ps(p.d),
            t0: _mm256_set1_ps(p.threshold_m),
            t1: _mm256_set1_ps(p.threshold_per_m),
            abs_mask: _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff)),
            two: _mm256_set1_epi32(2),
            one: _mm256_set1_epi32(1),
            zero: _mm256_setzero_si256(),
            on_acc: _mm256_setzero_si256(),
            nd_acc: _mm256_setzero_si256(),
        }
    }

    /// Labels of 8 pixels (raw depth widened to i32, `col` their column terms) as i32 lanes.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn label8(&self, raw: __m256i, col: *const f32) -> __m256i {
        let missing = _mm256_cmpeq_epi32(raw, self.zero);
        let z = _mm256_mul_ps(_mm256_cvtepi32_ps(raw), self.scale);
        let c = _mm256_loadu_ps(col);
        let h = _mm256_add_ps(_mm256_mul_ps(z, _mm256_add_ps(c, self.row_term)), self.d);
        let thr = _mm256_add_ps(self.t0, _mm256_mul_ps(self.t1, z));
        let on = _mm256_cmp_ps::<_CMP_LT_OQ>(_mm256_and_ps(h, self.abs_mask), thr);
        // 2 + (-1 on the plane) = 1; then 0 where the depth is missing.
        _mm256_andnot_si256(missing, _mm256_add_epi32(self.two, _mm256_castps_si256(on)))
    }

    /// Labels pixels `i..i + 16`: counts them, stores them to `labels` and returns them as bytes.
    ///
    /// # Safety
    /// `i + 16 <= n`; `depth`, `col_term` and `labels` hold at least n entries.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn step16(
        &mut self,
        depth: &[u16],
        col_term: &[f32],
        labels: &mut [u8],
        i: usize,
    ) -> __m128i {
        // SAFETY: the caller's bounds.
        let raw = _mm256_loadu_si256(depth.as_ptr().add(i) as *const __m256i);
        let lo = _mm256_cvtepu16_epi32(_mm256_castsi256_si128(raw));
        let hi = _mm256_cvtepu16_epi32(_mm256_extracti128_si256::<1>(raw));
        let la = self.label8(lo, col_term.as_ptr().add(i));
        let lb = self.label8(hi, col_term.as_ptr().add(i + 8));
        self.on_acc = _mm256_sub_epi32(self.on_acc, _mm256_cmpeq_epi32(la, self.one));
        self.on_acc = _mm256_sub_epi32(self.on_acc, _mm256_cmpeq_epi32(lb, self.one));
        self.nd_acc = _mm256_sub_epi32(self.nd_acc, _mm256_cmpeq_epi32(lo, self.zero));
        self.nd_acc = _mm256_sub_epi32(self.nd_acc, _mm256_cmpeq_epi32(hi, self.zero));
        // packs interleaves the 128-bit lanes: [a0-3, b0-3 | a4-7, b4-7]; restore the order.
        let p16 = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_packs_epi32(la, lb));
        let p8 = _mm_packus_epi16(
            _mm256_castsi256_si128(p16),
            _mm256_extracti128_si256::<1>(p16),
        );
        _mm_storeu_si128(labels.as_mut_ptr().add(i) as *mut __m128i, p8);
        p8
    }

    /// The (on-plane, no-depth) counts so far.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn counts(&self) -> (usize, usize) {
        let sum = |v: __m256i| -> usize {
            let mut a = [0u32; 8];
            // SAFETY: `a` holds 8 u32, one 256-bit store.
            _mm256_storeu_si256(a.as_mut_ptr() as *mut __m256i, v);
            a.iter().map(|&x| x as usize).sum()
        };
        (sum(self.on_acc), sum(self.nd_acc))
    }
}

/// Plane labels of one row, 16 pixels per step.
///
/// # Safety
/// AVX2 required; `col_term.len() >= depth.len()` and `labels.len() >= depth.len()`.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn plane_labels(
    depth: &[u16],
    col_term: &[f32],
    p: PlaneLabelParams,
    labels: &mut [u8],
) -> (usize, usize) {
    let n = depth.len();
    let body = n / 16 * 16;
    let mut l = Labeller::new(p);
    let mut i = 0;
    while i < body {
        // SAFETY: i + 16 <= n; depth, col_term and labels hold at least n entries.
        l.step16(depth, col_term, labels, i);
        i += 16;
    }
    let (on, nd) = l.counts();
    let (on_t, nd_t) =
        scalar::plane_labels(&depth[body..], &col_term[body..n], p, &mut labels[body..n]);
    (on + on_t, nd + nd_t)
}

/// RGB8 masking, 16 pixels (48 bytes) per step.
///
/// # Safety
/// AVX2 required; `color` and `out` hold `3 * labels.len()` bytes.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn mask(color: &[u8], labels: &[u8], keep: u8, out: &mut [u8]) {
    let n = labels.len();
    let body = n / 16 * 16;
    let key = _mm_set1_epi8(keep as i8);
    // Byte j of the 48 output bytes takes the mask of pixel j / 3.
    let spread01 = _mm256_setr_epi8(
        0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4, 5, 5, 5, 6, 6, 6, 7, 7, 7, 8, 8, 8, 9, 9, 9,
        10, 10,
    );
    let spread2 = _mm_setr_epi8(
        10, 11, 11, 11, 12, 12, 12, 13, 13, 13, 14, 14, 14, 15, 15, 15,
    );
    let mut i = 0;
    while i < body {
        // SAFETY: i + 16 <= n labels; 3 * (i + 16) <= color.len() and out.len().
        let m = _mm_cmpeq_epi8(
            _mm_loadu_si128(labels.as_ptr().add(i) as *const __m128i),
            key,
        );
        let m01 = _mm256_shuffle_epi8(_mm256_broadcastsi128_si256(m), spread01);
        let m2 = _mm_shuffle_epi8(m, spread2);
        let c = color.as_ptr().add(3 * i);
        let o = out.as_mut_ptr().add(3 * i);
        let c01 = _mm256_loadu_si256(c as *const __m256i);
        let c2 = _mm_loadu_si128(c.add(32) as *const __m128i);
        _mm256_storeu_si256(o as *mut __m256i, _mm256_and_si256(c01, m01));
        _mm_storeu_si128(o.add(32) as *mut __m128i, _mm_and_si128(c2, m2));
        i += 16;
    }
    scalar::mask(
        &color[3 * body..],
        &labels[body..],
        keep,
        &mut out[3 * body..],
    );
}

/// Weighted sum of u8 rows, 16 columns per step, every tap summed in registers.
///
/// # Safety
/// AVX2 required; `src` holds `(weights.len() - 1) * stride + cols` bytes (when there are
/// weights), `out` at least `cols` floats, `stride >= cols`.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn rows(src: &[u8], stride: usize, cols: usize, weights: &[f32], out: &mut [f32]) {
    if weights.is_empty() {
        // No rows at all: `src` may be empty.
        out[..cols].fill(0.0);
        return;
    }
    let body = cols / 16 * 16;
    let mut i = 0;
    while i < body {
        // `0.0 + w0 * v0` is `w0 * v0` bit for bit (products are >= +0): start from zero anyway,
        // as the scalar code does.
        let mut a0 = _mm256_setzero_ps();
        let mut a1 = _mm256_setzero_ps();
        for (k, &w) in weights.iter().enumerate() {
            // SAFETY: k * stride + i + 16 <= (len - 1) * stride + cols <= src.len().
            let b = _mm_loadu_si128(src.as_ptr().add(k * stride + i) as *const __m128i);
            let v0 = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(b));
            let v1 = _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_srli_si128::<8>(b)));
            let wv = _mm256_set1_ps(w);
            a0 = _mm256_add_ps(a0, _mm256_mul_ps(wv, v0));
            a1 = _mm256_add_ps(a1, _mm256_mul_ps(wv, v1));
        }
        // SAFETY: i + 16 <= cols <= out.len().
        _mm256_storeu_ps(out.as_mut_ptr().add(i), a0);
        _mm256_storeu_ps(out.as_mut_ptr().add(i + 8), a1);
        i += 16;
    }
    if body < cols {
        scalar::rows(&src[body..], stride, cols - body, weights, &mut out[body..]);
    }
}

/// Horizontal pass, one output pixel per step: its three channels in one 128-bit register (the
/// fourth lane, the next pixel's red, is summed and dropped).
///
/// # Safety
/// AVX2 required; `row.len() >= 3 * src_w`, `weights.len() >= start.len() * taps`,
/// `out.len() >= 3 * start.len()`.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn resample(
    row: &[f32],
    src_w: usize,
    start: &[u32],
    weights: &[f32],
    taps: usize,
    out: &mut [u8],
) {
    let lo = _mm_setzero_ps();
    let hi = _mm_set1_ps(255.0);
    let half = _mm_set1_ps(0.5);
    for (x, &s) in start.iter().enumerate() {
        let s = s as usize;
        let w = &weights[x * taps..(x + 1) * taps];
        // The 4-float load of the last tap reads one float past its pixel: it must be in `row`.
        if s + taps > src_w || (s + taps) * 3 + 1 > row.len() {
            let px = scalar::resample_pixel(row, src_w, s, w);
            out[3 * x..3 * x + 3].copy_from_slice(&px);
            continue;
        }
        let mut acc = half;
        for (k, &wk) in w.iter().enumerate() {
            // SAFETY: (s + k) * 3 + 4 <= (s + taps) * 3 + 1 <= row.len().
            let v = _mm_loadu_ps(row.as_ptr().add((s + k) * 3));
            acc = _mm_add_ps(acc, _mm_mul_ps(_mm_set1_ps(wk), v));
        }
        let q = _mm_cvttps_epi32(_mm_min_ps(_mm_max_ps(acc, lo), hi));
        let b = _mm_packus_epi16(_mm_packus_epi32(q, q), q);
        let px = (_mm_cvtsi128_si32(b) as u32).to_le_bytes();
        out[3 * x..3 * x + 3].copy_from_slice(&px[..3]);
    }
}

/// Plane labels and the mask by them, 16 pixels per step (the bodies of [`plane_labels`] and
/// [`mask`] in one loop: the labels feed the mask from a register).
///
/// # Safety
/// AVX2 required; `col_term` and `labels` hold `depth.len()` entries, `color` and `out`
/// `3 * depth.len()` bytes.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn plane_labels_mask(
    depth: &[u16],
    col_term: &[f32],
    p: PlaneLabelParams,
    color: &[u8],
    labels: &mut [u8],
    out: &mut [u8],
) -> (usize, usize) {
    let n = depth.len();
    let body = n / 16 * 16;
    let mut l = Labeller::new(p);
    let key = _mm_set1_epi8(super::LABEL_ON_PLANE as i8);
    let spread01 = _mm256_setr_epi8(
        0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4, 5, 5, 5, 6, 6, 6, 7, 7, 7, 8, 8, 8, 9, 9, 9,
        10, 10,
    );
    let spread2 = _mm_setr_epi8(
        10, 11, 11, 11, 12, 12, 12, 13, 13, 13, 14, 14, 14, 15, 15, 15,
    );
    let mut i = 0;
    while i < body {
        // SAFETY: i + 16 <= n; depth, col_term and labels hold n entries, color and out 3 n.
        let p8 = l.step16(depth, col_term, labels, i);
        let m = _mm_cmpeq_epi8(p8, key);
        let m01 = _mm256_shuffle_epi8(_mm256_broadcastsi128_si256(m), spread01);
        let m2 = _mm_shuffle_epi8(m, spread2);
        let c = color.as_ptr().add(3 * i);
        let o = out.as_mut_ptr().add(3 * i);
        let c01 = _mm256_loadu_si256(c as *const __m256i);
        let c2 = _mm_loadu_si128(c.add(32) as *const __m128i);
        _mm256_storeu_si256(o as *mut __m256i, _mm256_and_si256(c01, m01));
        _mm_storeu_si128(o.add(32) as *mut __m128i, _mm_and_si128(c2, m2));
        i += 16;
    }
    let (on, nd) = l.counts();
    let (on_t, nd_t) = scalar::plane_labels_mask(
        &depth[body..],
        &col_term[body..n],
        p,
        &color[3 * body..3 * n],
        &mut labels[body..n],
        &mut out[3 * body..3 * n],
    );
    (on + on_t, nd + nd_t)
}

/// Lane permutations that move the set lanes of an 8-bit mask to the front, in order.
const fn pack_table() -> [[u32; 8]; 256] {
    let mut t = [[0u32; 8]; 256];
    let mut m = 0;
    while m < 256 {
        let (mut k, mut b) = (0, 0);
        while b < 8 {
            if m & (1 << b) != 0 {
                t[m][k] = b as u32;
                k += 1;
            }
            b += 1;
        }
        m += 1;
    }
    t
}

static PACK: [[u32; 8]; 256] = pack_table();

/// Deprojection with voxel keys, 8 pixels per step, kept lanes packed to the front with one
/// lane permutation per output.
///
/// # Safety
/// AVX2 required; `xn` and every output slice hold at least `raw.len()` entries.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn deproject_keys(
    raw: &[u16],
    xn: &[f32],
    p: DeprojectRowParams,
    out: &mut DeprojectRowOut<'_>,
) -> usize {
    let len = raw.len();
    let cap = [
        out.x.len(),
        out.y.len(),
        out.z.len(),
        out.ix.len(),
        out.iy.len(),
        out.iz.len(),
        out.col.len(),
    ]
    .into_iter()
    .min()
    .unwrap_or(0);
    let lo = _mm256_set1_epi32(p.lo as i32);
    let hi = _mm256_set1_epi32(p.hi as i32);
    let scale = _mm256_set1_ps(p.scale_m);
    let c0 = p.c0.map(|v| _mm256_set1_ps(v));
    let base = p.base.map(|v| _mm256_set1_ps(v));
    let inv = p.inv_voxel.map(|v| _mm256_set1_ps(v));
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    // floor, then truncate: out-of-range values and NaN give 0x8000_0000 = i32::MIN, as the
    // scalar `floor_key`.
    let key = |v: __m256| -> __m256i { _mm256_cvttps_epi32(_mm256_floor_ps(v)) };
    let (mut i, mut n) = (0usize, 0usize);
    while i + 8 <= len && n + 8 <= cap {
        // SAFETY: i + 8 <= raw.len() <= xn.len(); n + 8 <= every output length.
        let r = _mm256_cvtepu16_epi32(_mm_loadu_si128(raw.as_ptr().add(i) as *const __m128i));
        let bad = _mm256_or_si256(_mm256_cmpgt_epi32(lo, r), _mm256_cmpgt_epi32(r, hi));
        let keep = !_mm256_movemask_ps(_mm256_castsi256_ps(bad)) & 0xff;
        if keep != 0 {
            let z = _mm256_mul_ps(_mm256_cvtepi32_ps(r), scale);
            let x = _mm256_loadu_ps(xn.as_ptr().add(i));
            let q = [0, 1, 2]
                .map(|a| _mm256_mul_ps(z, _mm256_add_ps(_mm256_mul_ps(x, c0[a]), base[a])));
            let perm = _mm256_loadu_si256(PACK[keep as usize].as_ptr() as *const __m256i);
            let pf = |v: __m256| _mm256_permutevar8x32_ps(v, perm);
            let pi = |v: __m256i| _mm256_permutevar8x32_epi32(v, perm);
            _mm256_storeu_ps(out.x.as_mut_ptr().add(n), pf(q[0]));
            _mm256_storeu_ps(out.y.as_mut_ptr().add(n), pf(q[1]));
            _mm256_storeu_ps(out.z.as_mut_ptr().add(n), pf(q[2]));
            let k = [0, 1, 2].map(|a| pi(key(_mm256_mul_ps(q[a], inv[a]))));
            _mm256_storeu_si256(out.ix.as_mut_ptr().add(n) as *mut __m256i, k[0]);
            _mm256_storeu_si256(out.iy.as_mut_ptr().add(n) as *mut __m256i, k[1]);
            _mm256_storeu_si256(out.iz.as_mut_ptr().add(n) as *mut __m256i, k[2]);
            let col = pi(_mm256_add_epi32(_mm256_set1_epi32(i as i32), lanes));
            _mm256_storeu_si256(out.col.as_mut_ptr().add(n) as *mut __m256i, col);
            n += keep.count_ones() as usize;
        }
        i += 8;
    }
    // n <= i and cap >= len: the rest fits behind the packed points.
    let mut rest = DeprojectRowOut {
        x: &mut out.x[n..],
        y: &mut out.y[n..],
        z: &mut out.z[n..],
        ix: &mut out.ix[n..],
        iy: &mut out.iy[n..],
        iz: &mut out.iz[n..],
        col: &mut out.col[n..],
    };
    let m = scalar::deproject_keys(&raw[i..], &xn[i..len], p, &mut rest);
    for c in &mut out.col[n..n + m] {
        *c += i as u32;
    }
    n + m
}

/// Obstacle-grid codes, 8 pixels per step.
///
/// # Safety
/// AVX2 required; `labels`, each table and `out` hold `raw.len()` entries.
#[target_feature(enable = "avx2,fma")]
pub unsafe fn grid_codes(
    raw: &[u16],
    labels: &[u8],
    tab: [&[f32]; 3],
    p: GridCodeParams,
    out: &mut [u32],
) {
    let n = raw.len();
    let body = n / 8 * 8;
    let scale = _mm256_set1_ps(p.scale_m);
    let row = p.row.map(|v| _mm256_set1_ps(v));
    let origin = p.origin.map(|v| _mm256_set1_ps(v));
    let inv = _mm256_set1_ps(p.inv_res);
    let d = _mm256_set1_ps(p.d);
    let hmin = _mm256_set1_ps(p.min_height_m);
    let hmax = _mm256_set1_ps(p.max_height_m);
    let w = _mm256_set1_epi32(p.width as i32);
    let w1 = _mm256_set1_epi32((p.width as i32).wrapping_sub(1));
    let h1 = _mm256_set1_epi32((p.height as i32).wrapping_sub(1));
    let hit_offset = _mm256_set1_epi32(p.hit_offset as i32);
    let trash = _mm256_set1_epi32(p.trash as i32);
    let zero = _mm256_setzero_si256();
    let on_label = _mm256_set1_epi32(super::LABEL_ON_PLANE as i32);
    let key = |v: __m256| -> __m256i { _mm256_cvttps_epi32(_mm256_floor_ps(v)) };
    let mut i = 0;
    while i < body {
        // SAFETY: i + 8 <= n; every slice holds n entries.
        let r = _mm256_cvtepu16_epi32(_mm_loadu_si128(raw.as_ptr().add(i) as *const __m128i));
        let lab = _mm256_cvtepu8_epi32(_mm_loadl_epi64(labels.as_ptr().add(i) as *const __m128i));
        let z = _mm256_mul_ps(_mm256_cvtepi32_ps(r), scale);
        let t = |a: usize| _mm256_loadu_ps(tab[a].as_ptr().add(i));
        let c = key(_mm256_mul_ps(
            _mm256_sub_ps(_mm256_mul_ps(z, _mm256_add_ps(t(0), row[0])), origin[0]),
            inv,
        ));
        let rr = key(_mm256_mul_ps(
            _mm256_sub_ps(_mm256_mul_ps(z, _mm256_add_ps(t(1), row[1])), origin[1]),
            inv,
        ));
        let outside = _mm256_or_si256(
            _mm256_or_si256(_mm256_cmpgt_epi32(zero, c), _mm256_cmpgt_epi32(zero, rr)),
            _mm256_or_si256(_mm256_cmpgt_epi32(c, w1), _mm256_cmpgt_epi32(rr, h1)),
        );
        let cell = _mm256_add_epi32(_mm256_mullo_epi32(rr, w), c);
        let h = _mm256_add_ps(_mm256_mul_ps(z, _mm256_add_ps(t(2), row[2])), d);
        let band = _mm256_castps_si256(_mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GE_OQ>(h, hmin),
            _mm256_cmp_ps::<_CMP_LE_OQ>(h, hmax),
        ));
        let on = _mm256_cmpeq_epi32(lab, on_label);
        let nd = _mm256_cmpeq_epi32(lab, zero);
        // Hits: measured, not on the plane, in the height band.
        let hit = _mm256_andnot_si256(_mm256_or_si256(on, nd), band);
        let mut code = _mm256_blendv_epi8(trash, cell, on);
        code = _mm256_blendv_epi8(code, _mm256_add_epi32(cell, hit_offset), hit);
        code = _mm256_blendv_epi8(code, trash, outside);
        _mm256_storeu_si256(out.as_mut_ptr().add(i) as *mut __m256i, code);
        i += 8;
    }
    scalar::grid_codes(
        &raw[body..],
        &labels[body..],
        [&tab[0][body..], &tab[1][body..], &tab[2][body..]],
        p,
        &mut out[body..],
    );
}

//! Tests of the quantised GEMM: the scalar reference against a textbook loop over the
//! dequantised values and against the fp32 GEMM, every SIMD set against the scalar reference bit
//! for bit (proptest over shapes that hit the 4-row x 16-column tiles and every tail), and the
//! saturation and bad-input edges.

use proptest::prelude::*;

use super::tests::{config, data};
use super::*;

const QACTS: [Act; 5] = [
    Act::None,
    Act::Relu,
    Act::Relu6,
    Act::HardSwish,
    Act::HardSigmoid,
];

/// Every non-scalar table this CPU can run, the VNNI bodies included.
fn int8_sets() -> Vec<&'static Kernels> {
    all_available()
        .into_iter()
        .filter(|k| k.int8_dot() != Int8Dot::Scalar)
        .collect()
}

#[test]
fn vnni_sets_are_tested_where_the_cpu_has_them() {
    let dots: Vec<Int8Dot> = int8_sets().iter().map(|k| k.int8_dot()).collect();
    for d in [Int8Dot::Madd, Int8Dot::AvxVnni, Int8Dot::Avx512Vnni] {
        assert_eq!(dots.contains(&d), d.is_available(), "{d:?}");
    }
    match (
        Int8Dot::AvxVnni.is_available(),
        Int8Dot::Avx512Vnni.is_available(),
    ) {
        (false, false) => eprintln!("this CPU has no VNNI: only the vpmaddubsw body is tested"),
        (a, b) => eprintln!("VNNI bodies tested: avx2-vnni {a}, avx512-vnni {b}"),
    }
}

fn scalar() -> &'static Kernels {
    for_isa(Isa::Scalar).expect("scalar set")
}

/// Weights `k x n` in `[-1, 1)` scaled per column (so per-channel scales differ), bias, input.
fn case(seed: u64, m: usize, k: usize, n: usize, lda: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut w = data(seed, k * n);
    for (i, v) in w.iter_mut().enumerate() {
        *v *= 0.1 + (i % n) as f32 * 0.37;
    }
    let b = data(seed + 1, n);
    let a = data(seed + 2, m * lda).iter().map(|v| v * 3.0).collect();
    (w, b, a)
}

fn run(
    k: &Kernels,
    m: usize,
    a: &[f32],
    lda: usize,
    w: &QuantWeights,
    act: Act,
    ldc: usize,
    accumulate: bool,
) -> Vec<f32> {
    let mut c: Vec<f32> = data(99, m * ldc);
    k.gemm_q8_f32(m, a, lda, w, act, &mut c, ldc, accumulate)
        .expect("gemm_q8");
    c
}

#[test]
fn range_parameters_contain_zero() {
    let p = QuantParams::from_range(0.0, 6.0).unwrap();
    assert_eq!(p.zero_point, 0);
    assert!((p.scale - 6.0 / 255.0).abs() < 1e-9);
    assert_eq!(p.quantize(0.0), 0);
    assert_eq!(p.quantize(6.0), 255);
    assert_eq!(p.quantize(100.0), 255);
    assert_eq!(p.quantize(-1.0), 0);
    let p = QuantParams::from_range(-2.0, 6.0).unwrap();
    assert_eq!(p.quantize(0.0), p.zero_point);
    assert_eq!(p.zero_point, 64);
    // A positive-only range is widened to contain 0.
    let p = QuantParams::from_range(1.0, 5.0).unwrap();
    assert_eq!(p.zero_point, 0);
    assert_eq!(p.quantize(f32::NAN), 0);
    assert!(QuantParams::from_range(f32::NAN, 1.0).is_err());
    assert!(QuantParams::from_range(2.0, 1.0).is_err());
    assert!(QuantParams::from_range(0.0, f32::INFINITY).is_err());
    assert_eq!(QuantParams::from_range(0.0, 0.0).unwrap().scale, 1.0);
}

#[test]
fn bad_weights_are_errors() {
    let q = QuantParams::from_range(0.0, 1.0).unwrap();
    assert!(QuantWeights::from_kn(&[1.0; 6], 2, 3, None, q).is_ok());
    assert!(QuantWeights::from_kn(&[1.0; 5], 2, 3, None, q).is_err());
    assert!(QuantWeights::from_kn(&[1.0; 6], 2, 3, Some(&[0.0; 2]), q).is_err());
    assert!(QuantWeights::from_kn(&[], 0, 3, None, q).is_err());
    assert!(QuantWeights::from_kn(&[1.0, f32::NAN], 1, 2, None, q).is_err());
    let big = vec![0.0; (QUANT_K_MAX + 1) * 8];
    assert!(QuantWeights::from_kn(&big, QUANT_K_MAX + 1, 8, None, q).is_err());
    let bad = QuantParams {
        scale: 0.0,
        zero_point: 0,
    };
    assert!(QuantWeights::from_kn(&[1.0; 6], 2, 3, None, bad).is_err());
    // Short buffers are errors, not panics.
    let w = QuantWeights::from_kn(&[1.0; 6], 2, 3, None, q).unwrap();
    let mut c = [0.0; 3];
    assert!(scalar()
        .gemm_q8_f32(2, &[0.0; 2], 2, &w, Act::None, &mut c, 3, false)
        .is_err());
}

/// Weights quantise per column to at most 63 in magnitude, the largest to exactly 63.
#[test]
fn weights_are_seven_bit_per_channel() {
    let (k, n) = (37, 19);
    let (w, b, _) = case(3, 1, k, n, k);
    let q = QuantWeights::from_kn(
        &w,
        k,
        n,
        Some(&b),
        QuantParams::from_range(-1.0, 1.0).unwrap(),
    )
    .unwrap();
    for j in 0..n {
        let qs: Vec<i32> = (0..k).map(|kk| q.get(kk, j) as i32).collect();
        assert_eq!(qs.iter().map(|v| v.abs()).max(), Some(QW_MAX));
        for kk in 0..k {
            let back = q.get(kk, j) as f32 * q.weight_scale(j);
            assert!((back - w[kk * n + j]).abs() <= q.weight_scale(j) * 0.5 + 1e-6);
        }
    }
}

/// The scalar reference equals a textbook loop over the dequantised input and weights, and is
/// close to the fp32 GEMM on the unquantised weights.
#[test]
fn reference_matches_textbook_dequantised_loop() {
    let (m, k, n) = (5, 45, 21);
    let (w, b, a) = case(11, m, k, n, k);
    let p = QuantParams::from_range(-3.0, 3.0).unwrap();
    let q = QuantWeights::from_kn(&w, k, n, Some(&b), p).unwrap();
    for act in QACTS {
        let got = run(scalar(), m, &a, k, &q, act, n, false);
        let fp = {
            let pw = PackedWeights::from_kn(&w, k, n, Some(&b)).unwrap();
            let mut c = vec![0.0; m * n];
            scalar().gemm_f32(m, &a, k, &pw, act, &mut c, n).unwrap();
            c
        };
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0f64;
                for kk in 0..k {
                    let x =
                        (p.quantize(a[i * k + kk]) as f64 - p.zero_point as f64) * p.scale as f64;
                    s += x * q.get(kk, j) as f64 * q.weight_scale(j) as f64;
                }
                let want = act.apply((s + b[j] as f64) as f32);
                let y = got[i * n + j];
                assert!(
                    (y - want).abs() <= 1e-4 * want.abs().max(1.0),
                    "{act:?} {y} {want}"
                );
                // Against fp32: within the worst-case rounding of each term (half an input
                // step times |w|, half a weight step times |x|, and their product), times the
                // activations' largest slope (h-swish: 1.5).
                let bound: f64 = (0..k)
                    .map(|kk| {
                        let (x, wv) = (a[i * k + kk].abs() as f64, w[kk * n + j].abs() as f64);
                        let (si, sw) = (p.scale as f64 / 2.0, q.weight_scale(j) as f64 / 2.0);
                        wv * si + x * sw + si * sw
                    })
                    .sum();
                let e = (y - fp[i * n + j]).abs() as f64;
                assert!(
                    e <= 1.5 * bound + 1e-4,
                    "{act:?} error {e} over bound {bound}"
                );
            }
        }
    }
}

/// Full-scale inputs and weights: the largest `vpmaddubsw` pairs (255 * 63 * 2) do not
/// saturate, so every set equals the scalar sums.
#[test]
fn full_scale_does_not_saturate() {
    let (m, k, n) = (6, 64, 24);
    let w: Vec<f32> = (0..k * n)
        .map(|i| if (i / n) % 3 == 0 { -1.0 } else { 1.0 })
        .collect();
    let a = vec![10.0f32; m * k];
    let q =
        QuantWeights::from_kn(&w, k, n, None, QuantParams::from_range(0.0, 1.0).unwrap()).unwrap();
    let reference = run(scalar(), m, &a, k, &q, Act::None, n, false);
    // Every input code is 255, every weight +-63: acc = 255 * 63 * (pos - neg).
    let (neg, pos) = ((k as i64 + 2) / 3, k as i64 - (k as i64 + 2) / 3);
    let acc = (255 * 63 * (pos - neg)) as f32;
    let want = acc * (1.0 / 255.0) * (1.0 / 63.0);
    assert!(
        (reference[0] - want).abs() < 1e-3,
        "{} {want}",
        reference[0]
    );
    for set in int8_sets() {
        let got = run(set, m, &a, k, &q, Act::None, n, false);
        assert_eq!(got, reference, "{}", set.name());
    }
}

/// NaN and infinite inputs quantise as the reference does (NaN to 0, +inf to 255).
#[test]
fn non_finite_inputs_match_the_reference() {
    let (m, k, n) = (3, 19, 10);
    let (w, b, mut a) = case(5, m, k, n, k);
    a[0] = f32::NAN;
    a[9] = f32::INFINITY;
    a[17] = f32::NEG_INFINITY;
    a[30] = f32::NAN;
    let q = QuantWeights::from_kn(
        &w,
        k,
        n,
        Some(&b),
        QuantParams::from_range(-3.0, 3.0).unwrap(),
    )
    .unwrap();
    let reference = run(scalar(), m, &a, k, &q, Act::Relu6, n, false);
    assert!(reference.iter().all(|v| v.is_finite()));
    for set in int8_sets() {
        assert_eq!(run(set, m, &a, k, &q, Act::Relu6, n, false), reference);
    }
}

proptest! {
    #![proptest_config(config(160))]

    /// Every SIMD set gives the scalar reference's bits: rows 1..40 (row tiles of 4 and the
    /// 16-row blocks), k 1..300 (vector body and tail of the input quantisation, k % 4 != 0),
    /// n 1..150 (the 16-column tiles of the 256-bit bodies, the 64-column tiles of AVX-512 VNNI
    /// with 1-4 vectors, 8-column tails, partial stores), strides past the widths,
    /// accumulation and every fused activation, signed and unsigned input ranges.
    #[test]
    fn simd_sets_equal_the_reference(
        m in 1usize..40,
        k in 1usize..300,
        n in 1usize..150,
        pad_a in 0usize..5,
        pad_c in 0usize..5,
        acc in any::<bool>(),
        act_i in 0usize..5,
        signed in any::<bool>(),
        seed in 0u64..1000,
    ) {
        let lda = k + pad_a;
        let ldc = n + pad_c;
        let (w, b, a) = case(seed, m, k, n, lda);
        let lo = if signed { -2.5 } else { 0.0 };
        let q = QuantWeights::from_kn(&w, k, n, Some(&b), QuantParams::from_range(lo, 2.5).unwrap())
            .unwrap();
        let act = QACTS[act_i];
        let reference = run(scalar(), m, &a, lda, &q, act, ldc, acc);
        for set in int8_sets() {
            let got = run(set, m, &a, lda, &q, act, ldc, acc);
            prop_assert!(got == reference, "{}: m {m} k {k} n {n}", set.name());
        }
    }
}

/// Short or narrow u8 inputs are errors, and a last row needs its `row_bytes`.
#[test]
fn u8_input_bounds_are_checked() {
    let q = QuantParams::from_range(0.0, 1.0).unwrap();
    let w = QuantWeights::from_kn(&[1.0; 18], 6, 3, None, q).unwrap();
    assert_eq!(w.row_bytes(), 8);
    let mut c = [0.0; 6];
    for set in all_available() {
        // Two rows at stride 6: the last one is read for 8 bytes.
        assert!(set
            .gemm_q8_u8(2, &[0; 13], 6, &w, Act::None, &mut c, 3, false)
            .is_err());
        assert!(set
            .gemm_q8_u8(2, &[0; 14], 6, &w, Act::None, &mut c, 3, false)
            .is_ok());
        assert!(set
            .gemm_q8_u8(2, &[0; 14], 5, &w, Act::None, &mut c, 3, false)
            .is_err());
        let mut d = [0u8; 4];
        assert!(set
            .quantize_act_u8(&[0.0; 5], 1, 5, 5, Act::None, q, &mut d, 5)
            .is_err());
        let bad = QuantParams {
            scale: f32::NAN,
            zero_point: 0,
        };
        assert!(set
            .quantize_act_u8(&[0.0; 4], 1, 4, 4, Act::None, bad, &mut d, 4)
            .is_err());
    }
}

proptest! {
    #![proptest_config(config(120))]

    /// The fused activation + quantisation of every set gives the codes of that set's own
    /// activation kernel followed by the quantisation (the scalar reference's `quantize`), NaN
    /// and infinities included, at strides past the widths; `dst` bytes past `c` untouched.
    #[test]
    fn quantize_act_equals_act_then_quantize(
        pixels in 1usize..20,
        c in 1usize..70,
        pad_s in 0usize..4,
        pad_d in 0usize..6,
        act_i in 0usize..5,
        signed in any::<bool>(),
        seed in 0u64..1000,
    ) {
        let (ld_s, ld_d) = (c + pad_s, c + pad_d);
        let mut src: Vec<f32> = data(seed, pixels * ld_s).iter().map(|v| v * 4.0).collect();
        src[0] = f32::NAN;
        if src.len() > 3 {
            src[3] = f32::INFINITY;
        }
        let p = QuantParams::from_range(if signed { -2.0 } else { 0.0 }, 3.0).unwrap();
        let act = QACTS[act_i];
        for set in all_available() {
            let mut acted = vec![0.0; pixels * ld_s];
            set.act_f32(&src, ld_s, &mut acted, ld_s, pixels, c, act).unwrap();
            let mut got = vec![7u8; pixels * ld_d];
            set.quantize_act_u8(&src, pixels, c, ld_s, act, p, &mut got, ld_d).unwrap();
            for px in 0..pixels {
                for ch in 0..ld_d {
                    let g = got[px * ld_d + ch];
                    let want = if ch < c { p.quantize(acted[px * ld_s + ch]) } else { 7 };
                    prop_assert_eq!(g, want, "{} pixel {} ch {}", set.name(), px, ch);
                }
            }
        }
    }

    /// The GEMM on quantised rows (`gemm_q8_u8`, at strides below, at and past `row_bytes`)
    /// gives the bits of the GEMM that quantises the same floats itself, in every set.
    #[test]
    fn u8_rows_equal_float_rows(
        m in 1usize..30,
        k in 1usize..200,
        n in 1usize..90,
        pad in 0usize..9,
        acc in any::<bool>(),
        act_i in 0usize..5,
        seed in 0u64..1000,
    ) {
        let (w, b, a) = case(seed, m, k, n, k);
        let p = QuantParams::from_range(-2.5, 2.5).unwrap();
        let q = QuantWeights::from_kn(&w, k, n, Some(&b), p).unwrap();
        let act = QACTS[act_i];
        // Stride k + pad (below row_bytes when pad < kp - k); the buffer ends at row_bytes.
        let lda = k + pad;
        let mut codes = vec![0u8; (m - 1) * lda + q.row_bytes()];
        for r in 0..m {
            for kk in 0..k {
                codes[r * lda + kk] = p.quantize(a[r * k + kk]);
            }
        }
        // Bytes past k are read but meet zero weights: fill the gaps with junk.
        for r in 0..m {
            let end = if r + 1 == m { q.row_bytes() } else { lda };
            for t in k..end {
                codes[r * lda + t] = 201;
            }
        }
        for set in all_available() {
            let want = run(set, m, &a, k, &q, act, n, acc);
            let mut got: Vec<f32> = data(99, m * n);
            set.gemm_q8_u8(m, &codes, lda, &q, act, &mut got, n, acc).unwrap();
            prop_assert!(got == want, "{}: m {} k {} n {} lda {}", set.name(), m, k, n, lda);
        }
    }
}

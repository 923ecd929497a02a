//! Tests of the kernel layer: the scalar reference against textbook loops on PyTorch-layout
//! weights and against PyTorch fixtures, then every SIMD set against the scalar reference
//! (proptest over shapes that hit the vector bodies and tails, fixed seeds).

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

use super::*;

/// Deterministic test data (splitmix64), values in `[-1, 1)`.
pub(super) fn data(seed: u64, n: usize) -> Vec<f32> {
    let mut s = seed ^ 0x9E37_79B9_7F4A_7C15;
    (0..n)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            ((z >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Proptest config: fixed seed, no persistence files.
pub(super) fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0x6d6f_7374),
        failure_persistence: None,
        ..Config::default()
    }
}

/// Max of `|a - b| / max(1, |b|)`.
pub(super) fn max_rel_err(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            if x.is_nan() || y.is_nan() {
                f32::INFINITY
            } else {
                (x - y).abs() / y.abs().max(1.0)
            }
        })
        .fold(0.0, f32::max)
}

pub(super) const TOL: f32 = 1e-4;

pub(super) const ACTS: [Act; 6] = [
    Act::None,
    Act::Relu,
    Act::Relu6,
    Act::HardSwish,
    Act::HardSigmoid,
    Act::Sigmoid,
];

/// The SIMD kernel sets this CPU can run (the shared loop of the ISA tests).
pub(super) fn simd_sets() -> Vec<&'static Kernels> {
    [Isa::Avx2, Isa::Avx512]
        .into_iter()
        .filter_map(for_isa)
        .collect()
}

fn scalar() -> &'static Kernels {
    for_isa(Isa::Scalar).unwrap()
}

/// Compare every SIMD set with the scalar reference: `run(k)` returns the op's output.
macro_rules! against_scalar {
    ($run:expr) => {{
        let reference = ($run)(scalar());
        for k in simd_sets() {
            let got = ($run)(k);
            let err = max_rel_err(&got, &reference);
            prop_assert!(err <= TOL, "{}: max rel err {}", k.isa(), err);
        }
    }};
}

#[test]
fn selection() {
    assert_eq!(select("scalar").unwrap().isa(), Isa::Scalar);
    assert_eq!(select(" AUTO ").unwrap().isa(), Isa::detect());
    assert!(matches!(
        select("neon"),
        Err(KernelError::UnknownIsa { .. })
    ));
    for isa in Isa::ALL {
        match select(isa.name()) {
            Ok(k) => assert!(isa.is_available() && k.isa() == isa),
            Err(e) => assert_eq!(e, KernelError::Unavailable { isa }),
        }
    }
    assert!(for_isa(Isa::Scalar).is_some());
    for (name, isa, dot) in [
        ("avx2-vnni", Isa::Avx2, Int8Dot::AvxVnni),
        ("AVX512-VNNI", Isa::Avx512, Int8Dot::Avx512Vnni),
    ] {
        match select(name) {
            Ok(k) => {
                assert!(dot.is_available());
                assert_eq!((k.isa(), k.int8_dot()), (isa, dot));
                assert_eq!(k.name(), name.to_ascii_lowercase());
                assert_eq!(fastest(isa).map(|f| f.int8_dot()), Some(dot));
            }
            Err(KernelError::Unavailable { isa: i }) => assert!(i == isa && !isa.is_available()),
            Err(e) => assert!(
                matches!(e, KernelError::UnavailableDot { dot: d, .. } if d == dot)
                    && !dot.is_available(),
                "{e}"
            ),
        }
    }
    // The plain names keep the body without VNNI.
    if let Some(k) = for_isa(Isa::Avx2) {
        assert_eq!(k.int8_dot(), Int8Dot::Madd);
    }
    let _ = best();
}

#[test]
fn activations_reference_values() {
    let xs = [-4.0f32, -3.0, -1.0, 0.0, 1.0, 3.0, 7.0];
    let hs: Vec<f32> = xs.iter().map(|&x| Act::HardSwish.apply(x)).collect();
    assert_eq!(hs, [-0.0, -0.0, -1.0 / 3.0, 0.0, 4.0 / 6.0, 3.0, 7.0]);
    assert_eq!(Act::HardSigmoid.apply(0.0), 0.5);
    assert_eq!(Act::Relu6.apply(7.0), 6.0);
    assert_eq!(Act::Relu.apply(-1.0), 0.0);
    assert!((Act::Sigmoid.apply(1.0) - 0.731_058_6).abs() < 1e-6);
}

#[test]
fn errors_not_panics() {
    let k = best();
    let w = PackedWeights::from_kn(&[1.0; 6], 2, 3, None).unwrap();
    let mut c = vec![0.0; 5];
    assert!(matches!(
        k.gemm_f32(2, &[0.0; 4], 2, &w, Act::None, &mut c, 3),
        Err(KernelError::BufferTooSmall { what: "gemm c", .. })
    ));
    assert!(matches!(
        k.gemm_f32(2, &[0.0; 4], 1, &w, Act::None, &mut c, 3),
        Err(KernelError::StrideTooSmall { .. })
    ));
    assert!(PackedWeights::from_kn(&[1.0; 5], 2, 3, None).is_err());
    let dw = DepthwiseWeights::from_pytorch(&[0.0; 9], 1, 3, None).unwrap();
    let mut out = vec![0.0; 4];
    assert!(matches!(
        k.depthwise_f32(&[0.0; 4], 2, 2, 1, &dw, 3, Act::None, &mut out, 1, 0..2),
        Err(KernelError::ShapeMismatch { .. })
    ));
    assert!(matches!(
        k.depthwise_f32(&[0.0; 4], 2, 2, 1, &dw, 1, Act::None, &mut out, 1, 0..3),
        Err(KernelError::BadRows { .. })
    ));
    // Padding before beyond k / 2 would read taps the output size does not allow for.
    let win = Window {
        stride: 1,
        pad_top: 2,
        pad_left: 1,
    };
    assert!(matches!(
        k.depthwise_rows_padded_f32(
            &[0.0; 4],
            0,
            2,
            2,
            1,
            &dw,
            win,
            Act::None,
            &mut out,
            1,
            0..2
        ),
        Err(KernelError::ShapeMismatch { .. })
    ));
    let cw = Conv3x3Weights::from_pytorch(&[0.0; 9], 1, 1, None).unwrap();
    let mut scratch = vec![0.0; cw.scratch_len()];
    let win = Window {
        stride: 2,
        pad_top: 0,
        pad_left: 2,
    };
    assert!(matches!(
        k.conv3x3_padded_f32(
            &[0.0; 4],
            2,
            2,
            1,
            &cw,
            win,
            Act::None,
            &mut out,
            1,
            0..1,
            &mut scratch
        ),
        Err(KernelError::ShapeMismatch { .. })
    ));
}

#[test]
fn out_sizes() {
    assert_eq!(conv_out_size(256, 3, 2), 128);
    assert_eq!(conv_out_size(7, 3, 2), 4);
    assert_eq!(conv_out_size(7, 5, 2), 4);
    assert_eq!(conv_out_size(8, 3, 1), 8);
    assert_eq!(conv_out_size(1, 5, 2), 1);
}

/// Textbook GEMM on PyTorch `[out, in]` weights.
fn naive_gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    w_oi: &[f32],
    b: &[f32],
    act: Act,
) -> Vec<f32> {
    let mut c = vec![0.0; m * n];
    for p in 0..m {
        for j in 0..n {
            let s: f64 = (0..k)
                .map(|kk| a[p * k + kk] as f64 * w_oi[j * k + kk] as f64)
                .sum();
            c[p * n + j] = act.apply(s as f32 + b[j]);
        }
    }
    c
}

proptest! {
    #![proptest_config(config(48))]

    #[test]
    fn gemm_matches_naive(m in 1usize..20, k in 1usize..70, n in 1usize..50, seed: u64, ai in 0usize..6) {
        let a = data(seed, m * k);
        let w = data(seed ^ 1, n * k);
        let b = data(seed ^ 2, n);
        let act = ACTS[ai];
        let pw = PackedWeights::from_out_in(&w, n, k, Some(&b)).unwrap();
        prop_assert_eq!(pw.get(k - 1, n - 1), w[(n - 1) * k + k - 1]);
        let expect = naive_gemm(m, k, n, &a, &w, &b, act);
        let mut c = vec![0.0; m * n];
        scalar().gemm_f32(m, &a, k, &pw, act, &mut c, n).unwrap();
        prop_assert!(max_rel_err(&c, &expect) <= TOL);
    }

    #[test]
    fn gemm_acc_matches_naive(m in 1usize..20, k in 1usize..70, n in 1usize..50, seed: u64, ai in 0usize..6) {
        let a = data(seed, m * k);
        let w = data(seed ^ 1, n * k);
        let b = data(seed ^ 2, n);
        let c0 = data(seed ^ 3, m * n);
        let act = ACTS[ai];
        let pw = PackedWeights::from_out_in(&w, n, k, Some(&b)).unwrap();
        let plain = naive_gemm(m, k, n, &a, &w, &b, Act::None);
        let expect: Vec<f32> = plain.iter().zip(&c0).map(|(p, c)| act.apply(p + c)).collect();
        let mut c = c0.clone();
        scalar().gemm_acc_f32(m, &a, k, &pw, act, &mut c, n).unwrap();
        prop_assert!(max_rel_err(&c, &expect) <= TOL);
    }

    #[test]
    fn conv3x3_matches_naive(h in 1usize..9, w in 1usize..9, cin in 1usize..6, cout in 1usize..20, stride in 1usize..3, pad in 0usize..2, pt in 0usize..2, pl in 0usize..2, seed: u64) {
        // pt, pl: the padding before the first row and column (1: PyTorch's; 0: TF "SAME").
        let win = Window { stride, pad_top: pt, pad_left: pl };
        // pad > 0: the input is a channel slice of a wider buffer (pixel stride cin + pad).
        let ld = cin + pad;
        let x = data(seed, h * w * ld);
        let wt = data(seed ^ 1, cout * cin * 9);
        let b = data(seed ^ 2, cout);
        let cw = Conv3x3Weights::from_pytorch(&wt, cout, cin, Some(&b)).unwrap();
        let (ho, wo) = (conv_out_size(h, 3, stride), conv_out_size(w, 3, stride));
        let mut expect = vec![0.0; ho * wo * cout];
        for oy in 0..ho { for ox in 0..wo { for co in 0..cout {
            let mut s = 0.0f64;
            for ci in 0..cin { for ky in 0..3 { for kx in 0..3 {
                let (iy, ix) = ((oy * stride + ky) as isize - pt as isize, (ox * stride + kx) as isize - pl as isize);
                if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                    s += x[((iy as usize) * w + ix as usize) * ld + ci] as f64
                        * wt[((co * cin + ci) * 3 + ky) * 3 + kx] as f64;
                }
            }}}
            expect[(oy * wo + ox) * cout + co] = s as f32 + b[co];
        }}}
        let mut out = vec![0.0; ho * wo * cout];
        let mut scratch = vec![0.0; cw.scratch_len()];
        scalar().conv3x3_padded_f32(&x, h, w, ld, &cw, win, Act::None, &mut out, cout, 0..ho, &mut scratch).unwrap();
        prop_assert!(max_rel_err(&out, &expect) <= TOL);
    }

    #[test]
    fn depthwise_matches_naive(h in 1usize..10, w in 1usize..10, c in 1usize..5, k5: bool, stride in 1usize..3, pt in 0usize..3, pl in 0usize..3, seed: u64) {
        let ks = if k5 { 5 } else { 3 };
        // The padding before the first row and column, 0..=ks/2 (ks/2: PyTorch's).
        let (pt, pl) = (pt.min(ks / 2), pl.min(ks / 2));
        let win = Window { stride, pad_top: pt, pad_left: pl };
        let x = data(seed, h * w * c);
        let wt = data(seed ^ 1, c * ks * ks);
        let dw = DepthwiseWeights::from_pytorch(&wt, c, ks, None).unwrap();
        let (ho, wo) = (conv_out_size(h, ks, stride), conv_out_size(w, ks, stride));
        let mut expect = vec![0.0; ho * wo * c];
        for oy in 0..ho { for ox in 0..wo { for ch in 0..c {
            let mut s = 0.0f64;
            for ky in 0..ks { for kx in 0..ks {
                let (iy, ix) = ((oy * stride + ky) as isize - pt as isize, (ox * stride + kx) as isize - pl as isize);
                if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                    s += x[((iy as usize) * w + ix as usize) * c + ch] as f64 * wt[(ch * ks + ky) * ks + kx] as f64;
                }
            }}
            expect[(oy * wo + ox) * c + ch] = s as f32;
        }}}
        let mut out = vec![0.0; ho * wo * c];
        scalar().depthwise_rows_padded_f32(&x, 0, h, w, c, &dw, win, Act::None, &mut out, c, 0..ho).unwrap();
        prop_assert!(max_rel_err(&out, &expect) <= TOL);
    }
}

// ---- every SIMD set against the scalar reference ----

proptest! {
    #![proptest_config(config(40))]

    #[test]
    fn simd_gemm(m in 1usize..40, k in 1usize..300, n in 1usize..100, pad_a in 0usize..3, pad_c in 0usize..20, seed: u64, ai in 0usize..6) {
        let (lda, ldc) = (k + pad_a, n + pad_c);
        let a = data(seed, m * lda);
        let pw = PackedWeights::from_kn(&data(seed ^ 1, k * n), k, n, Some(&data(seed ^ 2, n))).unwrap();
        let act = ACTS[ai];
        against_scalar!(|kern: &Kernels| {
            // Sentinel values in the stride gaps must survive.
            let mut c = vec![7.5f32; m * ldc];
            kern.gemm_f32(m, &a, lda, &pw, act, &mut c, ldc).unwrap();
            c
        });
    }

    #[test]
    fn simd_gemm_acc(m in 1usize..40, k in 1usize..300, n in 1usize..100, pad_a in 0usize..3, pad_c in 0usize..20, seed: u64, ai in 0usize..6) {
        let (lda, ldc) = (k + pad_a, n + pad_c);
        let a = data(seed, m * lda);
        let c0 = data(seed ^ 3, m * ldc);
        let pw = PackedWeights::from_kn(&data(seed ^ 1, k * n), k, n, Some(&data(seed ^ 2, n))).unwrap();
        let act = ACTS[ai];
        against_scalar!(|kern: &Kernels| {
            let mut c = c0.clone();
            kern.gemm_acc_f32(m, &a, lda, &pw, act, &mut c, ldc).unwrap();
            c
        });
    }

    #[test]
    fn simd_depthwise(h in 1usize..13, w in 1usize..21, c in 1usize..70, k5: bool, stride in 1usize..3, pad in 0usize..5, split in 0usize..13, pt in 0usize..3, pl in 0usize..3, seed: u64, ai in 0usize..6) {
        let ks = if k5 { 5 } else { 3 };
        let win = Window { stride, pad_top: pt.min(ks / 2), pad_left: pl.min(ks / 2) };
        let (ld_in, ld_out) = (c + pad, c + 2 * pad);
        let x = data(seed, h * w * ld_in);
        let dw = DepthwiseWeights::from_pytorch(&data(seed ^ 1, c * ks * ks), c, ks, Some(&data(seed ^ 2, c))).unwrap();
        let (ho, wo) = (conv_out_size(h, ks, stride), conv_out_size(w, ks, stride));
        let split = split.min(ho);
        let act = ACTS[ai];
        against_scalar!(|kern: &Kernels| {
            let mut out = vec![7.5f32; ho * wo * ld_out];
            let (top, bottom) = out.split_at_mut(split * wo * ld_out);
            kern.depthwise_rows_padded_f32(&x, 0, h, w, ld_in, &dw, win, act, top, ld_out, 0..split).unwrap();
            kern.depthwise_rows_padded_f32(&x, 0, h, w, ld_in, &dw, win, act, bottom, ld_out, split..ho).unwrap();
            out
        });
    }

    /// An input band (only the rows an output row range reads) gives the same bits as the
    /// whole image, in every set.
    #[test]
    fn depthwise_band_equals_whole(h in 1usize..14, w in 1usize..9, c in 1usize..40, k5: bool, stride in 1usize..3, a in 0usize..14, b in 0usize..14, pt in 0usize..3, seed: u64, ai in 0usize..6) {
        let ks = if k5 { 5 } else { 3 };
        let win = Window { stride, pad_top: pt.min(ks / 2), pad_left: ks / 2 };
        let x = data(seed, h * w * c);
        let dw = DepthwiseWeights::from_pytorch(&data(seed ^ 1, c * ks * ks), c, ks, Some(&data(seed ^ 2, c))).unwrap();
        let (ho, wo) = (conv_out_size(h, ks, stride), conv_out_size(w, ks, stride));
        let (r0, r1) = (a.min(b).min(ho), a.max(b).min(ho));
        let act = ACTS[ai];
        for kern in std::iter::once(scalar()).chain(simd_sets()) {
            let mut whole = vec![0.0f32; (r1 - r0) * wo * c];
            kern.depthwise_rows_padded_f32(&x, 0, h, w, c, &dw, win, act, &mut whole, c, r0..r1).unwrap();
            // The rows the outputs read, from the window's definition.
            let pt = win.pad_top;
            let lo = (r0 * stride).saturating_sub(pt).min(h);
            let hi = if r1 > r0 { ((r1 - 1) * stride + ks - 1).saturating_sub(pt).saturating_add(1).min(h).max(lo) } else { lo };
            prop_assert_eq!(win.input_rows(&(r0..r1), ks, h), if r1 > r0 { (lo, hi) } else { (0, 0) });
            let band = &x[lo * w * c..hi * w * c];
            let mut got = vec![0.0f32; (r1 - r0) * wo * c];
            kern.depthwise_rows_padded_f32(band, lo, h, w, c, &dw, win, act, &mut got, c, r0..r1).unwrap();
            prop_assert_eq!(&got, &whole, "{}", kern.isa());
            if r1 > r0 && lo < h {
                // A band that starts too late is an error, not a wrong answer.
                prop_assert!(kern.depthwise_rows_padded_f32(&x[(lo + 1) * w * c..], lo + 1, h, w, c, &dw, win, act, &mut got, c, r0..r1).is_err());
            }
        }
    }

    #[test]
    fn simd_conv3x3(h in 1usize..12, w in 1usize..12, cin in 1usize..20, cout in 1usize..40, stride in 1usize..3, pt in 0usize..2, pl in 0usize..2, seed: u64, ai in 0usize..6) {
        let win = Window { stride, pad_top: pt, pad_left: pl };
        let x = data(seed, h * w * cin);
        let cw = Conv3x3Weights::from_pytorch(&data(seed ^ 1, cout * cin * 9), cout, cin, Some(&data(seed ^ 2, cout))).unwrap();
        let (ho, wo) = (conv_out_size(h, 3, stride), conv_out_size(w, 3, stride));
        let act = ACTS[ai];
        against_scalar!(|kern: &Kernels| {
            let mut out = vec![0.0f32; ho * wo * cout];
            let mut scratch = vec![0.0; cw.scratch_len()];
            kern.conv3x3_padded_f32(&x, h, w, cin, &cw, win, act, &mut out, cout, 0..ho, &mut scratch).unwrap();
            out
        });
    }

    /// The direct kernel of few input channels (the stems): wide rows (pixel tiles and
    /// borders), channel slices of wider buffers, and row ranges.
    #[test]
    fn simd_conv3x3_small_cin(h in 1usize..10, w in 1usize..40, cin in 1usize..5, cout in 1usize..70, stride in 1usize..3, pad in 0usize..3, split in 0usize..6, pt in 0usize..2, pl in 0usize..2, seed: u64, ai in 0usize..6) {
        let win = Window { stride, pad_top: pt, pad_left: pl };
        let (ld_in, ld_out) = (cin + pad, cout + 2 * pad);
        let x = data(seed, h * w * ld_in);
        let cw = Conv3x3Weights::from_pytorch(&data(seed ^ 1, cout * cin * 9), cout, cin, Some(&data(seed ^ 2, cout))).unwrap();
        let (ho, wo) = (conv_out_size(h, 3, stride), conv_out_size(w, 3, stride));
        let split = split.min(ho);
        let act = ACTS[ai];
        against_scalar!(|kern: &Kernels| {
            let mut out = vec![7.5f32; ho * wo * ld_out];
            let mut scratch = vec![0.0; cw.scratch_len()];
            let (top, bottom) = out.split_at_mut(split * wo * ld_out);
            kern.conv3x3_padded_f32(&x, h, w, ld_in, &cw, win, act, top, ld_out, 0..split, &mut scratch).unwrap();
            kern.conv3x3_padded_f32(&x, h, w, ld_in, &cw, win, act, bottom, ld_out, split..ho, &mut scratch).unwrap();
            out
        });
    }

    #[test]
    fn simd_elementwise(pixels in 1usize..40, c in 1usize..80, pad in 0usize..4, seed: u64, ai in 0usize..6, accumulate: bool) {
        let ld = c + pad;
        let x = data(seed, pixels * ld).iter().map(|v| v * 8.0).collect::<Vec<_>>();
        let y = data(seed ^ 1, pixels * ld);
        let s = data(seed ^ 2, c.max(pixels));
        let act = ACTS[ai];
        against_scalar!(|kern: &Kernels| {
            let mut out = vec![0.0f32; pixels * ld];
            kern.act_f32(&x, ld, &mut out, ld, pixels, c, act).unwrap();
            let mut inplace = x.clone();
            kern.act_inplace_f32(&mut inplace, pixels, c, ld, act).unwrap();
            out.extend(inplace);
            let mut sc = x.clone();
            kern.scale_channels_f32(&mut sc, pixels, c, ld, &s, act).unwrap();
            out.extend(sc);
            let mut acc = y.clone();
            kern.scale_channels_add_f32(&x, ld, &s, &mut acc, ld, pixels, c, accumulate).unwrap();
            out.extend(acc);
            let mut ad = x.clone();
            kern.add_f32(&mut ad, ld, &y, ld, pixels, c, act).unwrap();
            out.extend(ad);
            let mut mm = x.clone();
            kern.mul_pixel_map_f32(&mut mm, pixels, c, ld, &s).unwrap();
            out.extend(mm);
            let (mut avg, mut max) = (vec![0.0; c], vec![0.0; c]);
            kern.global_avg_max_pool_f32(&x, pixels, c, ld, &mut avg, &mut max).unwrap();
            out.extend(avg);
            out.extend(max);
            let mut cs = vec![0.0; pixels];
            kern.cosine_similarity_f32(&x, pixels, c, ld, &s[..c], &mut cs).unwrap();
            out.extend(cs);
            out
        });
    }

    #[test]
    fn simd_resize(h_in in 1usize..10, w_in in 1usize..10, h_out in 1usize..24, w_out in 1usize..300, c in 1usize..40, pad in 0usize..3, first in 0usize..24, seed: u64) {
        // Wide outputs cross the column blocks; a band of rows starts anywhere.
        let (ld_in, ld_out) = (c + pad, c + 2 * pad);
        let x = data(seed, h_in * w_in * ld_in);
        let first = first % h_out;
        against_scalar!(|kern: &Kernels| {
            let mut out = vec![7.5f32; (h_out - first) * w_out * ld_out];
            kern.resize_bilinear_f32(&x, h_in, w_in, c, ld_in, &mut out, h_out, w_out, ld_out, first..h_out).unwrap();
            out
        });
    }
}

/// Realistic GEMM shapes at full size (one case each): vector bodies, panels, row tails, and
/// the blocked GEMM's row, column and k block edges.
#[test]
fn simd_gemm_network_shapes() {
    for &(m, k, n) in &[
        (64, 512, 1024),
        (256, 1136, 512),
        (100, 40, 120),
        (1, 960, 240),
        (4096, 128, 1),
        (5, 2100, 1),
        (3, 37, 1),
        (300, 16, 24),
        (4096, 24, 128),
        (1024, 40, 256),
        (256, 112, 512),
        (64, 2304, 256),
        // Blocked GEMM: row-block (240), column-block (256) and k-block (256) tails at once.
        (250, 300, 290),
        (241, 33, 257),
    ] {
        let a = data(m as u64, m * k);
        let pw = PackedWeights::from_kn(&data(7, k * n), k, n, Some(&data(8, n))).unwrap();
        let mut reference = vec![0.0; m * n];
        scalar()
            .gemm_f32(m, &a, k, &pw, Act::Relu, &mut reference, n)
            .unwrap();
        let c0 = data(9, m * n);
        let mut reference_acc = c0.clone();
        scalar()
            .gemm_acc_f32(m, &a, k, &pw, Act::Relu, &mut reference_acc, n)
            .unwrap();
        for kern in simd_sets() {
            let mut c = vec![0.0; m * n];
            kern.gemm_f32(m, &a, k, &pw, Act::Relu, &mut c, n).unwrap();
            let err = max_rel_err(&c, &reference);
            assert!(err <= TOL, "{} {m}x{k}x{n}: {err}", kern.isa());
            let mut c = c0.clone();
            kern.gemm_acc_f32(m, &a, k, &pw, Act::Relu, &mut c, n)
                .unwrap();
            let err = max_rel_err(&c, &reference_acc);
            assert!(err <= TOL, "{} accumulate {m}x{k}x{n}: {err}", kern.isa());
        }
    }
}

fn torch_fixture() -> serde_json::Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/kernels/torch_reference.json"
    );
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap()
}

fn floats(v: &serde_json::Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn usize_of(v: &serde_json::Value, key: &str) -> usize {
    v[key].as_u64().unwrap() as usize
}

/// Every kernel set against `F.interpolate(bilinear, align_corners=False)` computed by PyTorch.
#[test]
fn resize_matches_pytorch() {
    let fx = torch_fixture();
    for case in fx["resize"].as_array().unwrap() {
        let (c, hi, wi) = (
            usize_of(case, "c"),
            usize_of(case, "h_in"),
            usize_of(case, "w_in"),
        );
        let (ho, wo) = (usize_of(case, "h_out"), usize_of(case, "w_out"));
        let (x, expect) = (floats(&case["input"]), floats(&case["output"]));
        for kern in std::iter::once(scalar()).chain(simd_sets()) {
            let mut out = vec![0.0; ho * wo * c];
            kern.resize_bilinear_f32(&x, hi, wi, c, c, &mut out, ho, wo, c, 0..ho)
                .unwrap();
            let err = out
                .iter()
                .zip(&expect)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(
                err <= 1e-6,
                "{}: {hi}x{wi} -> {ho}x{wo}: max abs err {err}",
                kern.isa()
            );
        }
    }
}

/// Every kernel set against `nn.CosineSimilarity(dim=1, eps=1e-8)` computed by PyTorch,
/// including norms below eps.
#[test]
fn cosine_matches_pytorch() {
    let fx = torch_fixture();
    for case in fx["cosine"].as_array().unwrap() {
        let (c, pixels) = (usize_of(case, "c"), usize_of(case, "pixels"));
        let (x, r, expect) = (
            floats(&case["x"]),
            floats(&case["r"]),
            floats(&case["output"]),
        );
        for kern in std::iter::once(scalar()).chain(simd_sets()) {
            let mut out = vec![0.0; pixels];
            kern.cosine_similarity_f32(&x, pixels, c, c, &r, &mut out)
                .unwrap();
            let err = max_rel_err(&out, &expect);
            assert!(err <= 1e-6, "{}: c={c}: err {err}", kern.isa());
        }
    }
}

/// Depthwise shapes beside the proptest's (one case each): runs of 8-, 4-, 2- and 1-pixel
/// interior blocks, both strides and kernel sizes, full and partial channel vectors, padded
/// leading dimensions, a row band, and narrow maps of clipped blocks only.
#[test]
fn simd_depthwise_blocks() {
    for &(h, w, c, ks, stride) in &[
        (6, 37, 16, 3, 1),
        (5, 45, 33, 5, 1),
        (7, 38, 24, 3, 2),
        (6, 53, 17, 5, 2),
        (4, 14, 8, 3, 1),
        (3, 13, 72, 5, 1),
        (9, 128, 16, 3, 1),
        // Narrow maps: clipped blocks at both borders, or the whole row one clipped block.
        (8, 8, 40, 5, 1),
        (10, 16, 24, 5, 1),
        (5, 6, 9, 3, 1),
        (4, 3, 16, 5, 1),
    ] {
        let (ld_in, ld_out) = (c + 3, c + 1);
        let x = data(c as u64 ^ w as u64, h * w * ld_in);
        let dw = DepthwiseWeights::from_pytorch(&data(5, c * ks * ks), c, ks, Some(&data(6, c)))
            .unwrap();
        let (ho, wo) = (conv_out_size(h, ks, stride), conv_out_size(w, ks, stride));
        let rows = 1..ho;
        let run = |kern: &Kernels| {
            let mut out = vec![7.5f32; rows.len() * wo * ld_out];
            kern.depthwise_f32(
                &x,
                h,
                w,
                ld_in,
                &dw,
                stride,
                Act::HardSwish,
                &mut out,
                ld_out,
                rows.clone(),
            )
            .unwrap();
            out
        };
        let reference = run(scalar());
        for kern in simd_sets() {
            let err = max_rel_err(&run(kern), &reference);
            assert!(
                err <= TOL,
                "{} {:?}: max rel err {}",
                kern.isa(),
                (h, w, c, ks, stride),
                err
            );
        }
    }
}

//! Every SIMD body of the ground-plane kernels against the scalar reference, bit for bit
//! (proptest over lengths that hit the vector bodies and the tails, fixed seeds).

use proptest::prelude::*;

use super::super::tests::config;
use super::*;

/// Deterministic bytes (splitmix64).
fn bytes(seed: u64, n: usize) -> Vec<u8> {
    let mut s = seed ^ 0x9E37_79B9_7F4A_7C15;
    (0..n)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            (z ^ (z >> 31)) as u8
        })
        .collect()
}

fn simd_sets() -> Vec<&'static CloudKernels> {
    [Isa::Avx2, Isa::Avx512]
        .iter()
        .filter_map(|&i| for_isa(i))
        .collect()
}

#[test]
fn scalar_labels_by_hand() {
    let k = for_isa(Isa::Scalar).expect("scalar");
    // Plane 1 m below a level camera looking along z: height = -z * yn-ish term + d.
    let p = PlaneLabelParams {
        scale_m: 0.001,
        row_term: -0.5,
        d: 1.0,
        threshold_m: 0.05,
        threshold_per_m: 0.0,
    };
    let depth = [0u16, 2000, 1000, 2100, 3000];
    let col = [0.0f32; 5];
    let mut labels = [9u8; 5];
    let (on, nd) = k
        .plane_labels_u16(&depth, &col, p, &mut labels)
        .expect("sizes");
    assert_eq!(labels, [0, 1, 2, 2, 2]);
    assert_eq!((on, nd), (1, 1));
    assert!(k
        .plane_labels_u16(&depth, &col[..4], p, &mut labels)
        .is_err());
}

proptest! {
    #![proptest_config(config(64))]

    #[test]
    fn plane_labels_match_scalar(n in 0usize..200, seed in 0u64..1000, rt in -1.0f32..1.0,
                                 d in 0.0f32..2.0, t0 in 0.0f32..0.1, t1 in 0.0f32..0.02) {
        let raw = bytes(seed, 2 * n);
        // Depths up to ~6.5 m with about one in eight missing.
        let depth: Vec<u16> = raw
            .chunks_exact(2)
            .map(|c| if c[0] < 32 { 0 } else { u16::from_le_bytes([c[0], c[1] & 0x1f]) })
            .collect();
        let col: Vec<f32> = bytes(seed + 1, n).iter().map(|&b| b as f32 / 128.0 - 1.0).collect();
        let p = PlaneLabelParams { scale_m: 0.001, row_term: rt, d, threshold_m: t0,
                                   threshold_per_m: t1 };
        let s = for_isa(Isa::Scalar).expect("scalar");
        let mut want = vec![7u8; n];
        let wc = s.plane_labels_u16(&depth, &col, p, &mut want).expect("sizes");
        for k in simd_sets() {
            let mut got = vec![7u8; n];
            let gc = k.plane_labels_u16(&depth, &col, p, &mut got).expect("sizes");
            prop_assert_eq!(&got, &want, "{}", k.isa());
            prop_assert_eq!(gc, wc);
        }
    }

    #[test]
    fn mask_matches_scalar(n in 0usize..200, seed in 0u64..1000) {
        let labels: Vec<u8> = bytes(seed, n).iter().map(|&b| b % 3).collect();
        let color = bytes(seed + 7, 3 * n);
        let s = for_isa(Isa::Scalar).expect("scalar");
        let mut want = vec![5u8; 3 * n];
        s.mask_rgb8(&color, &labels, 1, &mut want).expect("sizes");
        for k in simd_sets() {
            let mut got = vec![5u8; 3 * n];
            k.mask_rgb8(&color, &labels, 1, &mut got).expect("sizes");
            prop_assert_eq!(&got, &want, "{}", k.isa());
        }
    }

    #[test]
    fn weighted_rows_match_scalar(cols in 0usize..120, pad in 0usize..20, taps in 0usize..6,
                                  seed in 0u64..1000) {
        let stride = cols + pad;
        let src = bytes(seed, taps * stride + 3);
        let w: Vec<f32> = bytes(seed + 3, taps).iter().map(|&b| b as f32 / 300.0).collect();
        let s = for_isa(Isa::Scalar).expect("scalar");
        let mut want = vec![9.0f32; cols + 2];
        s.weighted_rows_u8_f32(&src, stride, cols, &w, &mut want).expect("sizes");
        for k in simd_sets() {
            let mut got = vec![9.0f32; cols + 2];
            k.weighted_rows_u8_f32(&src, stride, cols, &w, &mut got).expect("sizes");
            let (g, e): (Vec<u32>, Vec<u32>) =
                got.iter().zip(&want).map(|(a, b)| (a.to_bits(), b.to_bits())).unzip();
            prop_assert_eq!(g, e, "{}", k.isa());
        }
    }

    #[test]
    fn resample_matches_scalar(src_w in 1usize..80, dst_w in 1usize..40, taps in 1usize..6,
                               extra in 0usize..4, seed in 0u64..1000) {
        let row: Vec<f32> = bytes(seed, 3 * src_w + extra).iter().map(|&b| b as f32 * 1.01).collect();
        let starts: Vec<u32> = bytes(seed + 1, dst_w).iter()
            .map(|&b| (b as usize % (src_w + 2)) as u32).collect();
        let w: Vec<f32> = bytes(seed + 2, dst_w * taps).iter()
            .map(|&b| b as f32 / (255.0 * taps as f32)).collect();
        let s = for_isa(Isa::Scalar).expect("scalar");
        let mut want = vec![1u8; 3 * dst_w];
        s.resample_rgb_f32_u8(&row, src_w, &starts, &w, taps, &mut want).expect("sizes");
        for k in simd_sets() {
            let mut got = vec![1u8; 3 * dst_w];
            k.resample_rgb_f32_u8(&row, src_w, &starts, &w, taps, &mut got).expect("sizes");
            prop_assert_eq!(&got, &want, "{}", k.isa());
        }
    }
}

//! Kernel benches: `kernels/<op>/<shape>` with one entry per kernel set (`scalar`, `avx2`,
//! `avx512`, and `faer` for GEMM), at the network's shapes (256x256 input). Throughput is FLOPs
//! (2 per multiply-add) for GEMM and convolutions, elements for the rest.
//!
//! Run briefly: `cargo bench --bench kernels -- --warm-up-time 1 --measurement-time 3`.
//! On a shared machine set `MOSTS_BENCH_CPU_TIME=1`: each sample is then the thread's CPU time
//! (`kernels::thread_cpu_time`) instead of wall time, so time spent waiting for a core is not
//! counted.

mod common;

use common::run;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
use mosts::kernels::{
    conv_out_size, for_isa, Act, Conv3x3Weights, DepthwiseWeights, Isa, Kernels, PackedWeights,
    QuantParams, QuantWeights,
};
use std::hint::black_box;

fn data(seed: u64, n: usize) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Kernel sets to bench: SIMD sets always, scalar only when `with_scalar` (slow shapes skip it).
fn sets(with_scalar: bool) -> Vec<&'static Kernels> {
    Isa::ALL
        .into_iter()
        .filter(|&i| with_scalar || i != Isa::Scalar)
        .filter_map(for_isa)
        .collect()
}

fn gemm(c: &mut Criterion) {
    // (m, k, n): backbone 1x1 convs, head, decoder; the last is DESIGN.md's faer figure.
    let shapes: &[(usize, usize, usize)] = &[
        (16384, 16, 64),
        (4096, 24, 72),
        (4096, 72, 24),
        (1024, 40, 120),
        (1024, 120, 40),
        (256, 80, 480),
        (256, 480, 112),
        (64, 160, 960),
        (64, 960, 160),
        (64, 960, 256),
        (64, 2304, 256),
        (64, 512, 1024),
        (256, 1136, 512),
        (1024, 552, 256),
        (4096, 280, 128),
        (4096, 128, 1),
        (960, 256, 4096),
    ];
    let mut g = c.benchmark_group("kernels/gemm");
    for &(m, k, n) in shapes {
        let a = data(1, m * k);
        let w_kn = data(2, k * n);
        let pw = PackedWeights::from_kn(&w_kn, k, n, Some(&data(3, n))).unwrap();
        let mut out = vec![0.0f32; m * n];
        let flops = 2 * m * k * n;
        g.throughput(Throughput::Elements(flops as u64));
        let shape = format!("{m}x{k}x{n}");
        for kern in sets(flops <= 20_000_000) {
            run(&mut g, BenchmarkId::new(kern.isa().name(), &shape), || {
                kern.gemm_f32(m, black_box(&a), k, &pw, Act::Relu, &mut out, n)
                    .unwrap()
            });
        }
        // faer: plain GEMM, no bias or activation.
        run(&mut g, BenchmarkId::new("faer", &shape), || {
            matmul(
                MatMut::from_row_major_slice_mut(&mut out, m, n),
                Accum::Replace,
                MatRef::from_row_major_slice(black_box(&a), m, k),
                MatRef::from_row_major_slice(&w_kn, k, n),
                1.0f32,
                Par::Seq,
            )
        });
    }
    g.finish();
    // The decoder's skip convs accumulate into the upsampled coarse part.
    let mut g = c.benchmark_group("kernels/gemm_acc");
    for &(m, k, n) in &[
        (4096usize, 24usize, 128usize),
        (1024, 40, 256),
        (256, 112, 512),
    ] {
        let a = data(1, m * k);
        let pw = PackedWeights::from_kn(&data(2, k * n), k, n, Some(&data(3, n))).unwrap();
        let mut out = data(4, m * n);
        g.throughput(Throughput::Elements((2 * m * k * n) as u64));
        let shape = format!("{m}x{k}x{n}");
        for kern in sets(false) {
            run(&mut g, BenchmarkId::new(kern.isa().name(), &shape), || {
                kern.gemm_acc_f32(m, black_box(&a), k, &pw, Act::Relu, &mut out, n)
                    .unwrap()
            });
        }
    }
    g.finish();
}

/// The quantised GEMM beside the fp32 one on EfficientNet-Lite0's 1x1 convs at 256x256 (the
/// default model's backbone: expand and project of blocks 1, 2, 4, 6 and 12, and the head conv;
/// the MOSTS head's texture embedding and grouping 1x1s), input quantisation included: `int8-<set>` against `fp32-<set>` in one group,
/// with the `-vnni` sets' int8 bodies beside them where the CPU has them.
fn gemm_q8(c: &mut Criterion) {
    let shapes: &[(usize, usize, usize)] = &[
        (16384, 16, 96),
        (4096, 24, 144),
        (4096, 144, 24),
        (1024, 40, 240),
        (1024, 240, 40),
        (256, 80, 480),
        (256, 480, 80),
        (64, 192, 1152),
        (64, 1152, 192),
        (64, 320, 1280),
        (64, 1280, 256),
        (256, 512, 1024),
    ];
    let mut g = c.benchmark_group("kernels/gemm_q8");
    for &(m, k, n) in shapes {
        let a = data(1, m * k);
        let (w_kn, bias) = (data(2, k * n), data(3, n));
        let pw = PackedWeights::from_kn(&w_kn, k, n, Some(&bias)).unwrap();
        let qp = QuantParams::from_range(-1.0, 1.0).unwrap();
        let qw = QuantWeights::from_kn(&w_kn, k, n, Some(&bias), qp).unwrap();
        let mut out = vec![0.0f32; m * n];
        g.throughput(Throughput::Elements((2 * m * k * n) as u64));
        let shape = format!("{m}x{k}x{n}");
        // Every set with its own int8 body (the -vnni ones too); fp32 once per ISA.
        for kern in mosts::kernels::all_available()
            .into_iter()
            .filter(|k| k.isa() != Isa::Scalar)
        {
            let isa = kern.name();
            if kern.int8_dot() == mosts::kernels::Int8Dot::Madd {
                run(
                    &mut g,
                    BenchmarkId::new(format!("fp32-{isa}"), &shape),
                    || {
                        kern.gemm_f32(m, black_box(&a), k, &pw, Act::Relu6, &mut out, n)
                            .unwrap()
                    },
                );
            }
            run(
                &mut g,
                BenchmarkId::new(format!("int8-{isa}"), &shape),
                || {
                    kern.gemm_q8_f32(m, black_box(&a), k, &qw, Act::Relu6, &mut out, n, false)
                        .unwrap()
                },
            );
        }
    }
    g.finish();
}

/// The machine's multiply-accumulate peak for the fp32 FMA step and the int8 step of the
/// quantised GEMM (`kernels::peak`): their ratio bounds what int8 can gain here.
fn peak(c: &mut Criterion) {
    use mosts::kernels::peak::{run as peak_run, PeakLoop};
    let mut g = c.benchmark_group("kernels/peak");
    let iters = 100_000;
    for (name, which) in [
        ("fma_f32", PeakLoop::FmaF32),
        ("madd_u8i8", PeakLoop::MaddU8I8),
        ("dpbusd_avx_vnni", PeakLoop::DpbusdAvx),
        ("dpbusd_avx512_vnni", PeakLoop::Dpbusd512),
    ] {
        if peak_run(which, 1).is_none() {
            continue;
        }
        g.throughput(Throughput::Elements(which.macs(iters)));
        run(&mut g, BenchmarkId::new(name, iters), || {
            black_box(peak_run(which, black_box(iters)));
        });
    }
    g.finish();
}

fn depthwise(c: &mut Criterion) {
    // (h, w, c, ksize, stride): MobileNetV3-Large blocks at 256x256, and the head's grouping.
    let shapes: &[(usize, usize, usize, usize, usize)] = &[
        (128, 128, 16, 3, 1),
        (128, 128, 64, 3, 2),
        (64, 64, 72, 3, 1),
        (64, 64, 72, 5, 2),
        (32, 32, 120, 5, 1),
        (32, 32, 240, 3, 2),
        (16, 16, 200, 3, 1),
        (16, 16, 672, 5, 1),
        (8, 8, 960, 5, 1),
        (8, 8, 512, 3, 1),
    ];
    let mut g = c.benchmark_group("kernels/depthwise");
    for &(h, w, ch, ks, s) in shapes {
        let x = data(1, h * w * ch);
        let dw = DepthwiseWeights::from_pytorch(&data(2, ch * ks * ks), ch, ks, Some(&data(3, ch)))
            .unwrap();
        let (ho, wo) = (conv_out_size(h, ks, s), conv_out_size(w, ks, s));
        let mut out = vec![0.0f32; ho * wo * ch];
        g.throughput(Throughput::Elements((2 * ho * wo * ch * ks * ks) as u64));
        let shape = format!("{h}x{w}x{ch}_k{ks}s{s}");
        for kern in sets(true) {
            run(&mut g, BenchmarkId::new(kern.isa().name(), &shape), || {
                kern.depthwise_f32(
                    black_box(&x),
                    h,
                    w,
                    ch,
                    &dw,
                    s,
                    Act::HardSwish,
                    &mut out,
                    ch,
                    0..ho,
                )
                .unwrap()
            });
        }
    }
    g.finish();
}

fn conv3x3(c: &mut Criterion) {
    // stem 3->16 stride 2 on 256x256; texture embedding 256->256 on 8x8.
    let shapes: &[(usize, usize, usize, usize, usize)] =
        &[(256, 256, 3, 16, 2), (8, 8, 256, 256, 1)];
    let mut g = c.benchmark_group("kernels/conv3x3");
    for &(h, w, cin, cout, s) in shapes {
        let x = data(1, h * w * cin);
        let cw = Conv3x3Weights::from_pytorch(&data(2, cout * cin * 9), cout, cin, None).unwrap();
        let (ho, wo) = (conv_out_size(h, 3, s), conv_out_size(w, 3, s));
        let mut out = vec![0.0f32; ho * wo * cout];
        let mut scratch = vec![0.0f32; cw.scratch_len()];
        g.throughput(Throughput::Elements((2 * ho * wo * cout * cin * 9) as u64));
        let shape = format!("{h}x{w}x{cin}to{cout}_s{s}");
        for kern in sets(true) {
            run(&mut g, BenchmarkId::new(kern.isa().name(), &shape), || {
                kern.conv3x3_f32(
                    black_box(&x),
                    h,
                    w,
                    cin,
                    &cw,
                    s,
                    Act::HardSwish,
                    &mut out,
                    cout,
                    0..ho,
                    &mut scratch,
                )
                .unwrap()
            });
        }
    }
    g.finish();
}

fn elementwise(c: &mut Criterion) {
    // In-place h-swish over a 128x128x64 expansion tensor; sigmoid over the 256x256 output.
    let mut g = c.benchmark_group("kernels/act");
    for (shape, pixels, ch, act) in [
        ("hswish_128x128x64", 16384, 64, Act::HardSwish),
        ("sigmoid_256x256x1", 65536, 1, Act::Sigmoid),
    ] {
        let mut x = data(1, pixels * ch);
        g.throughput(Throughput::Elements((pixels * ch) as u64));
        for kern in sets(true) {
            run(&mut g, BenchmarkId::new(kern.isa().name(), shape), || {
                kern.act_inplace_f32(&mut x, pixels, ch, ch, act).unwrap()
            });
        }
    }
    g.finish();
    // Channel attention pooling and the similarity map on the 8x8x1024 embedding.
    let x = data(2, 64 * 1024);
    let r = data(3, 1024);
    let (mut avg, mut max, mut sim) = (vec![0.0; 1024], vec![0.0; 1024], vec![0.0; 64]);
    let mut g = c.benchmark_group("kernels/pool_avg_max");
    g.throughput(Throughput::Elements(64 * 1024));
    for kern in sets(true) {
        run(
            &mut g,
            BenchmarkId::new(kern.isa().name(), "8x8x1024"),
            || {
                kern.global_avg_max_pool_f32(black_box(&x), 64, 1024, 1024, &mut avg, &mut max)
                    .unwrap()
            },
        );
    }
    g.finish();
    let mut g = c.benchmark_group("kernels/cosine");
    g.throughput(Throughput::Elements(64 * 1024));
    for kern in sets(true) {
        run(
            &mut g,
            BenchmarkId::new(kern.isa().name(), "8x8x1024"),
            || {
                kern.cosine_similarity_f32(black_box(&x), 64, 1024, 1024, &r, &mut sim)
                    .unwrap()
            },
        );
    }
    g.finish();
    // Decoder upsampling into the concat buffer (x2 into a 280-wide pixel stride), final x4.
    let mut g = c.benchmark_group("kernels/resize");
    for (shape, hi, ch, ho, ld_out) in [
        ("32x32x256_to_64x64_ld280", 32, 256, 64, 280),
        ("64x64x1_to_256x256", 64, 1, 256, 1),
    ] {
        let x = data(4, hi * hi * ch);
        let mut out = vec![0.0f32; ho * ho * ld_out];
        g.throughput(Throughput::Elements((ho * ho * ch) as u64));
        for kern in sets(true) {
            run(&mut g, BenchmarkId::new(kern.isa().name(), shape), || {
                kern.resize_bilinear_f32(
                    black_box(&x),
                    hi,
                    hi,
                    ch,
                    ch,
                    &mut out,
                    ho,
                    ho,
                    ld_out,
                    0..ho,
                )
                .unwrap()
            });
        }
    }
    g.finish();
}

criterion_group!(
    benches,
    gemm,
    gemm_q8,
    peak,
    depthwise,
    conv3x3,
    elementwise
);
criterion_main!(benches);

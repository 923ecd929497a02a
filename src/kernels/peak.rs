//! Register-only loops that measure a CPU's multiply-accumulate peak for the two inner loops of
//! the GEMMs: fp32 FMA (`vfmadd231ps`, 8 MACs) and the int8 step of the quantised GEMM
//! (`vpmaddubsw` + `vpmaddwd` + `vpaddd`, 32 MACs). Their ratio bounds what int8 can gain on a
//! machine: where the integer multiplies share one pipe (AMD Zen 2) it is about 1, where they have
//! two (Intel Skylake and its successors, the UP Xtreme's Whiskey Lake) about 2. For
//! `benches/kernels.rs` (`kernels/peak`); no memory traffic, independent accumulators enough to
//! hide the latencies.

/// Which loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeakLoop {
    /// fp32 FMA, 8 MACs per instruction.
    FmaF32,
    /// u8 x i8 `vpmaddubsw`, `vpmaddwd` with ones, `vpaddd`: 32 MACs per step.
    MaddU8I8,
}

impl PeakLoop {
    /// Multiply-accumulates per call of [`run`] with `iters`.
    pub fn macs(self, iters: usize) -> u64 {
        let per = match self {
            PeakLoop::FmaF32 => 8,
            PeakLoop::MaddU8I8 => 32,
        };
        (iters * UNROLL * per) as u64
    }
}

/// Independent dependency chains (enough to hide the latencies).
const UNROLL: usize = 12;

/// Run `iters` x 12 steps (12 independent chains) of the loop; returns a value derived from the
/// accumulators (so the work is not optimised away), or `None` without AVX2 + FMA.
pub fn run(which: PeakLoop, iters: usize) -> Option<u32> {
    #[cfg(target_arch = "x86_64")]
    {
        if super::Isa::Avx2.is_available() {
            // SAFETY: the CPU has avx2 and fma (checked above).
            return Some(unsafe {
                match which {
                    PeakLoop::FmaF32 => fma_loop(iters),
                    PeakLoop::MaddU8I8 => madd_loop(iters),
                }
            });
        }
    }
    let _ = (which, iters);
    None
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_loop(iters: usize) -> u32 {
    use std::arch::x86_64::*;
    // Register-only arithmetic: safe inside this avx2 + fma function. Each accumulator is a
    // dependent chain (`acc = acc * b + c`), so no step can be computed once for all; twelve
    // chains hide the FMA latency.
    let mut acc: [__m256; UNROLL] = std::array::from_fn(|j| _mm256_set1_ps(1.0 + j as f32));
    let (b, c) = (_mm256_set1_ps(0.999_9), _mm256_set1_ps(1e-3));
    for _ in 0..iters {
        for acc in acc.iter_mut() {
            *acc = _mm256_fmadd_ps(*acc, b, c);
        }
    }
    let s = acc
        .iter()
        .fold(_mm256_setzero_ps(), |s, v| _mm256_add_ps(s, *v));
    _mm256_cvtss_f32(s).to_bits()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn madd_loop(iters: usize) -> u32 {
    use std::arch::x86_64::*;
    // Register-only arithmetic: safe inside this avx2 + fma function. Each chain feeds its i32
    // sums back as the next step's bytes (`x = madd(maddubs(x, w), 1)`, plus the `vpaddd` into
    // an accumulator the GEMM does), so no step can be computed once for all.
    let mut x: [__m256i; UNROLL] = std::array::from_fn(|j| _mm256_set1_epi8(j as i8 + 1));
    let mut acc = [_mm256_setzero_si256(); UNROLL];
    let (w, ones) = (_mm256_set1_epi8(-7), _mm256_set1_epi16(1));
    for _ in 0..iters {
        for (x, acc) in x.iter_mut().zip(acc.iter_mut()) {
            *x = _mm256_madd_epi16(_mm256_maddubs_epi16(*x, w), ones);
            *acc = _mm256_add_epi32(*acc, *x);
        }
    }
    let s = acc
        .iter()
        .fold(_mm256_setzero_si256(), |s, v| _mm256_add_epi32(s, *v));
    _mm256_extract_epi32(s, 0) as u32
}

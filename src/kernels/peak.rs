//! Register-only loops that measure a CPU's multiply-accumulate peak for the two inner loops of
//! the GEMMs: fp32 FMA (`vfmadd231ps`, 8 MACs) and the int8 step of the quantised GEMM
//! (`vpmaddubsw` + `vpmaddwd` + `vpaddd`, 32 MACs). Their ratio bounds what int8 can gain on a
//! machine's GEMMs (about 2 where the two integer multiplies have two pipes, as on Intel since
//! Skylake and on AMD Zen 3). For `benches/kernels.rs` (`kernels/peak`); no memory traffic,
//! independent chains enough to hide the latencies, all in registers.

/// Which loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeakLoop {
    /// fp32 FMA, 8 MACs per instruction.
    FmaF32,
    /// u8 x i8 `vpmaddubsw`, `vpmaddwd` with ones, `vpaddd`: 32 MACs per step.
    MaddU8I8,
    /// u8 x i8 `vpdpbusd` on 256 bits (AVX-VNNI): 32 MACs per instruction.
    DpbusdAvx,
    /// u8 x i8 `vpdpbusd` on 512 bits (AVX-512 VNNI): 64 MACs per instruction.
    Dpbusd512,
}

impl PeakLoop {
    /// Multiply-accumulates per call of [`run`] with `iters`.
    pub fn macs(self, iters: usize) -> u64 {
        match self {
            PeakLoop::FmaF32 => (iters * UNROLL * 8) as u64,
            PeakLoop::MaddU8I8 | PeakLoop::DpbusdAvx => (iters * UNROLL * 32) as u64,
            PeakLoop::Dpbusd512 => (iters * UNROLL * 64) as u64,
        }
    }
}

/// Independent dependency chains of both loops: enough to hide the latencies, few enough to stay
/// in registers (the int8 loop with eight measured 7 % below twelve on a Zen 3 VM).
const UNROLL: usize = 12;

/// Run `iters` x 12 steps (12 independent chains) of the loop; returns a value derived from the
/// accumulators (so the work is not optimised away), or `None` where the CPU lacks the loop's
/// instructions (AVX2 + FMA; `avxvnni`, `avx512vnni` for the VNNI loops).
pub fn run(which: PeakLoop, iters: usize) -> Option<u32> {
    #[cfg(target_arch = "x86_64")]
    {
        use super::{Int8Dot, Isa};
        let available = match which {
            PeakLoop::FmaF32 | PeakLoop::MaddU8I8 => Isa::Avx2.is_available(),
            PeakLoop::DpbusdAvx => Int8Dot::AvxVnni.is_available(),
            PeakLoop::Dpbusd512 => Int8Dot::Avx512Vnni.is_available(),
        };
        if !available {
            return None;
        }
        // SAFETY: the CPU has the loop's instructions (checked above).
        Some(unsafe {
            match which {
                PeakLoop::FmaF32 => fma_loop(iters),
                PeakLoop::MaddU8I8 => madd_loop(iters),
                PeakLoop::DpbusdAvx => dpbusd_avx_loop(iters),
                PeakLoop::Dpbusd512 => dpbusd_512_loop(iters),
            }
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (which, iters);
        None
    }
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
    // sums back as the next step's bytes (`x = madd(maddubs(x, w), 1) + c`: the GEMM's three
    // instructions per step), so no step can be computed once for all. Twelve chains, 15 ymm
    // registers in all: a separate accumulator per chain (this loop's first version) needed 26
    // of the 16, and the spills, not the multiplies, set its pace (50 against 81 GMAC/s on a
    // Zen 3 VM).
    let mut x: [__m256i; UNROLL] = std::array::from_fn(|j| _mm256_set1_epi8(j as i8 + 1));
    let (w, ones, c) = (
        _mm256_set1_epi8(-7),
        _mm256_set1_epi16(1),
        _mm256_set1_epi32(0x0101_0101),
    );
    for _ in 0..iters {
        for x in x.iter_mut() {
            *x = _mm256_add_epi32(_mm256_madd_epi16(_mm256_maddubs_epi16(*x, w), ones), c);
        }
    }
    let s = x
        .iter()
        .fold(_mm256_setzero_si256(), |s, v| _mm256_add_epi32(s, *v));
    _mm256_extract_epi32(s, 0) as u32
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avxvnni")]
unsafe fn dpbusd_avx_loop(iters: usize) -> u32 {
    use std::arch::x86_64::*;
    // Register-only arithmetic, as in `madd_loop`: each chain's i32 sums are the next step's
    // bytes (`x = dpbusd(x, x, w)`), twelve chains.
    let mut x: [__m256i; UNROLL] = std::array::from_fn(|j| _mm256_set1_epi8(j as i8 + 1));
    let w = _mm256_set1_epi8(-7);
    for _ in 0..iters {
        for x in x.iter_mut() {
            *x = _mm256_dpbusd_avx_epi32(*x, *x, w);
        }
    }
    let s = x
        .iter()
        .fold(_mm256_setzero_si256(), |s, v| _mm256_add_epi32(s, *v));
    _mm256_extract_epi32(s, 0) as u32
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vnni")]
unsafe fn dpbusd_512_loop(iters: usize) -> u32 {
    use std::arch::x86_64::*;
    // As `dpbusd_avx_loop`, on 512 bits.
    let mut x: [__m512i; UNROLL] = std::array::from_fn(|j| _mm512_set1_epi8(j as i8 + 1));
    let w = _mm512_set1_epi8(-7);
    for _ in 0..iters {
        for x in x.iter_mut() {
            *x = _mm512_dpbusd_epi32(*x, *x, w);
        }
    }
    let s = x
        .iter()
        .fold(_mm512_setzero_si512(), |s, v| _mm512_add_epi32(s, *v));
    _mm512_reduce_add_epi32(s) as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loops_run_where_the_cpu_has_them() {
        #[cfg(target_arch = "x86_64")]
        {
            use crate::kernels::{Int8Dot, Isa};
            let has = [
                (PeakLoop::FmaF32, Isa::Avx2.is_available()),
                (PeakLoop::MaddU8I8, Isa::Avx2.is_available()),
                (PeakLoop::DpbusdAvx, Int8Dot::AvxVnni.is_available()),
                (PeakLoop::Dpbusd512, Int8Dot::Avx512Vnni.is_available()),
            ];
            for (which, available) in has {
                assert_eq!(run(which, 3).is_some(), available, "{which:?}");
            }
        }
        assert_eq!(
            PeakLoop::Dpbusd512.macs(10),
            2 * PeakLoop::DpbusdAvx.macs(10)
        );
    }
}

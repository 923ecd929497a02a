//! Denormal (subnormal) floats flushed to zero for the calling thread, for as long as a guard
//! lives.
//!
//! On Intel cores an arithmetic instruction with a subnormal operand or result takes a microcode
//! assist of about a hundred cycles; AMD's Zen cores handle most of them at full speed. Training
//! produces subnormals (Adam's second moments of tiny gradients, products of small activations
//! and gradients), and on the 2-vCPU AVX-512 Xeon VM of 2026-12-20 they made the head's forward
//! pass 4.6x and its backward pass 2.7x slower (`mosts train` from `fixtures/models/real-run`,
//! 30 steps: 7.3 against 19.6 samples/s, same loss to the printed digits). Values below `f32::MIN_POSITIVE`
//! (1.2e-38) carry no information the network can use, so they are treated as zero (DAZ) and
//! results that small are written as zero (FTZ), as the ML runtimes do by default.
//!
//! The inference engine gains as much: the head's activations produce subnormals, and with them
//! flushed the cached query-only forward of `real-best.safetensors` took 25.6-26.7 ms instead of
//! 67.0-67.9 ms, the Siamese forward 43.7-44.2 against 85.8-87.7 ms (`mosts bench --model
//! fixtures/models/real-best.safetensors --threads 1`, medians of two alternating runs each, same
//! VM). The engine's pool ([`crate::kernels::pool`]) therefore flushes on its own worker threads
//! and, inside [`crate::kernels::pool::ThreadPool::install`], on the caller.
//!
//! The guard sets the two MXCSR bits and restores the previous value when dropped, so a caller's
//! own floating-point mode is left as it was. Threads started while it lives inherit the mode
//! (POSIX: a new thread inherits the floating-point environment); threads started before do
//! not. Elsewhere than x86-64 it does nothing.
//!
//! `MOSTS_DENORMALS=ieee` in the environment (read once per process, [`flush_enabled`]) keeps
//! IEEE subnormals everywhere: the guard then changes nothing. It exists to measure the
//! difference and for anyone who needs IEEE results bit for bit.

/// MXCSR flush-to-zero (bit 15) and denormals-are-zero (bit 6).
#[cfg(target_arch = "x86_64")]
const FTZ_DAZ: u32 = 0x8040;

/// Environment variable that keeps IEEE subnormals (`ieee`); anything else or unset: flush.
pub const ENV_VAR: &str = "MOSTS_DENORMALS";

/// Whether the guards flush (not `MOSTS_DENORMALS=ieee`); read once per process.
pub fn flush_enabled() -> bool {
    static FLUSH: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FLUSH.get_or_init(|| {
        std::env::var(ENV_VAR).map_or(true, |v| !v.trim().eq_ignore_ascii_case("ieee"))
    })
}

/// The mode in words, for logs and `mosts bench`.
pub fn mode_name() -> &'static str {
    if flush_enabled() {
        "subnormals flushed to zero"
    } else {
        "IEEE subnormals (MOSTS_DENORMALS=ieee)"
    }
}

/// While alive, the calling thread flushes subnormal floats to zero (see the module doc).
#[derive(Debug)]
#[must_use = "the mode is restored when the guard is dropped"]
pub struct FlushDenormals {
    #[cfg(target_arch = "x86_64")]
    prev: u32,
}

impl FlushDenormals {
    /// Switch the calling thread to flush subnormals until the guard is dropped (unless
    /// `MOSTS_DENORMALS=ieee`: then the guard changes nothing).
    pub fn new() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            let prev = read_mxcsr();
            if flush_enabled() {
                write_mxcsr(prev | FTZ_DAZ);
            }
            Self { prev }
        }
        #[cfg(not(target_arch = "x86_64"))]
        Self {}
    }

    /// Whether the calling thread flushes subnormals now.
    pub fn active() -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            read_mxcsr() & FTZ_DAZ == FTZ_DAZ
        }
        #[cfg(not(target_arch = "x86_64"))]
        false
    }
}

impl Default for FlushDenormals {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for FlushDenormals {
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        write_mxcsr(self.prev);
    }
}

#[cfg(target_arch = "x86_64")]
fn read_mxcsr() -> u32 {
    let mut v: u32 = 0;
    // SAFETY: `stmxcsr` stores the 32-bit MXCSR register to the given address, a live local;
    // SSE is part of the x86-64 baseline.
    unsafe {
        std::arch::asm!("stmxcsr [{}]", in(reg) &mut v, options(nostack, preserves_flags));
    }
    v
}

#[cfg(target_arch = "x86_64")]
fn write_mxcsr(v: u32) {
    // SAFETY: `ldmxcsr` loads MXCSR from a live local. Only the FTZ and DAZ bits differ from a
    // value read from the register itself, and both are valid on every x86-64 core with SSE2
    // (the baseline).
    unsafe {
        std::arch::asm!("ldmxcsr [{}]", in(reg) &v, options(nostack, readonly, preserves_flags));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn subnormals_flush_while_the_guard_lives_and_the_mode_comes_back() {
        if !flush_enabled() {
            eprintln!("skipped: {ENV_VAR}=ieee in the environment");
            return;
        }
        let tiny = std::hint::black_box(f32::MIN_POSITIVE);
        let half = std::hint::black_box(0.5f32);
        let before = FlushDenormals::active();
        assert!(!before, "the test thread starts in the IEEE mode");
        assert!((tiny * half).is_subnormal());
        {
            let _g = FlushDenormals::new();
            assert!(FlushDenormals::active());
            assert_eq!(std::hint::black_box(tiny * half), 0.0);
            // A subnormal input reads as zero (DAZ).
            let sub = std::hint::black_box(f32::from_bits(1));
            assert_eq!(std::hint::black_box(sub * 2.0), 0.0);
            // Threads started now inherit the mode.
            assert!(std::thread::spawn(FlushDenormals::active)
                .join()
                .expect("thread"));
            // Nested guards restore in order.
            drop(FlushDenormals::new());
            assert!(FlushDenormals::active());
        }
        assert_eq!(FlushDenormals::active(), before);
        assert!(std::hint::black_box(tiny * half).is_subnormal());
    }
}

//! Numeric kernels for the network engine: a scalar reference for each op, AVX2+FMA and AVX-512
//! bodies, one table of function pointers per instruction set, chosen once at run time.
//! Imports nothing else of the crate.
//!
//! # Choosing a kernel set
//! * [`best()`] probes the CPU once (cached), honours
//!   `MOSTS_KERNELS=scalar|avx2|avx2-vnni|avx512|avx512-vnni|auto` and logs the chosen set once
//!   with `log::info!`. An unknown or unavailable value in the variable is logged as an error and
//!   `auto` is used; call [`from_env()`] to get it as an error.
//! * [`select(name)`](select) maps those names to a table, or returns
//!   [`KernelError::UnknownIsa`] / [`KernelError::Unavailable`] (for `--kernels` / config).
//! * [`for_isa(isa)`](for_isa) returns `None` when the CPU lacks the ISA (tests, benches); it
//!   gives the set without VNNI, [`fastest(isa)`](fastest) the one with it where the CPU has it.
//!
//! AVX2 requires `avx2` + `fma`; AVX-512 requires `avx512f` (plus `avx2` + `fma`). The `-vnni`
//! sets are the same fp32 kernels with another body of the quantised GEMM ([`Int8Dot`]):
//! `avx2-vnni` needs `avxvnni` (Alder Lake and later Intel cores, AMD Zen 5), `avx512-vnni`
//! needs `avx512vnni` (Ice Lake / Tiger Lake and later, Zen 4 and later). All give the same bits.
//!
//! # Tensor layout
//! All tensors are `f32`, batch 1, NHWC (pixel-major): element `(y, x, ch)` of an image `h x w`
//! with pixel stride `ld` lives at index `(y * w + x) * ld + ch`. `ld >= channels` lets a kernel
//! read or write a channel slice of a wider buffer (channel concat without copies: pass
//! `&mut buf[offset..]` and the wide buffer's `ld`). A "pixels x c with stride ld" buffer needs
//! at least `(pixels - 1) * ld + c` floats. Every entry point checks lengths and strides and
//! returns [`KernelError`] instead of panicking; none allocates.
//!
//! # GEMM
//! Weights are repacked once ([`PackedWeights`], row-major and panel-major). The SIMD sets run
//! `k >= 32, m >= 4` through a cache-blocked GEMM over the panel-major weights (AVX-512 12x32,
//! AVX2 6x16 register tiles, `a` read in place, bias in registers, activation over the finished
//! tile while it is in L1); it replaced faer's micro-kernels (`private-gemm-x86`), which repack
//! the weights on every call, at 1.1-1.6x the speed on the network's shapes. The rest (stem,
//! the backbone's 16/24-channel 1x1 convs, FC layers with `m < 4`) runs a register-tiled kernel
//! over the row-major weights (AVX2 6x16, AVX-512 6x64 accumulators); `n == 1` (the decoder's
//! last 1x1 conv) is one dot product per row. Measured on the network's shapes in
//! `benches/kernels.rs` (run it with `MOSTS_BENCH_CPU_TIME=1` on a shared machine: see
//! [`thread_cpu_time`]). [`Kernels::gemm_acc_f32`] is the same GEMM adding into `c`
//! (`c = act(c + a W + bias)`: the tiles start from `c`), for a 1x1 conv over a channel concat
//! whose other half is already in `c`.
//!
//! # Dense 3x3
//! `cin <= 4` (the RGB stems) runs a direct SIMD kernel (broadcast input x weight vectors, 8 /
//! 4 / 2 pixels per step, bias and activation in registers; `conv3x3.rs`); wider inputs run
//! im2col blocks of [`Conv3x3Weights::CHUNK_PIXELS`] pixels through the GEMM.
//!
//! # Numerics
//! SIMD results match the scalar reference within 1e-4 relative (FMA and summation order
//! differ; h-sigmoid multiplies by 1/6 where the scalar divides; sigmoid uses a polynomial
//! `exp`, relative error about 2e-7). Bilinear resize gives the same bits in every set.
//!
//! # Threads
//! Kernels are single-threaded and callable on sub-ranges so a caller can split work:
//! * GEMM and the elementwise/pointwise ops work on `m` / `pixels` rows starting at the slices
//!   given: pass `&a[p0 * lda..]`, `&mut c[p0 * ldc..]` (split with `split_at_mut`).
//! * Spatial ops ([`Kernels::depthwise_f32`], [`Kernels::conv3x3_f32`],
//!   [`Kernels::resize_bilinear_f32`]) read the whole input and compute the output rows
//!   `rows`; their `out` slice starts at output pixel `(rows.start, 0)`.
//!   [`Kernels::depthwise_rows_f32`] reads only a band of input rows (row-strip fusion).
//! * [`pool`]: the persistent intra-op thread pool callers split these ranges over (workers
//!   started once, work handed over without allocation).
//!
//! # Ops
//! | op | method |
//! |---|---|
//! | GEMM / 1x1 conv / FC, bias + activation fused | [`Kernels::gemm_f32`], [`Kernels::fc_f32`], weights [`PackedWeights`] |
//! | dense 3x3 conv, pad 1 (or a [`Window`]'s padding before: TF "SAME"), stride 1/2 | [`Kernels::conv3x3_f32`], [`Kernels::conv3x3_padded_f32`], weights [`Conv3x3Weights`] |
//! | accumulating GEMM `c = act(c + a W + b)` | [`Kernels::gemm_acc_f32`] |
//! | depthwise kxk conv (3, 5), pad k/2 (or a [`Window`]'s), stride 1/2 | [`Kernels::depthwise_f32`], on an input band [`Kernels::depthwise_rows_f32`], any padding before [`Kernels::depthwise_rows_padded_f32`], weights [`DepthwiseWeights`] |
//! | activations, out of place / in place | [`Kernels::act_f32`], [`Kernels::act_inplace_f32`] |
//! | global average / max pool | [`Kernels::global_avg_pool_f32`], [`Kernels::global_max_pool_f32`], [`Kernels::global_avg_max_pool_f32`] |
//! | per-channel scale (SE), scale-accumulate | [`Kernels::scale_channels_f32`], [`Kernels::scale_channels_add_f32`] |
//! | residual add | [`Kernels::add_f32`] |
//! | per-pixel scalar map multiply | [`Kernels::mul_pixel_map_f32`] |
//! | bilinear resize, `align_corners=False` | [`Kernels::resize_bilinear_f32`] |
//! | cosine similarity with a vector | [`Kernels::cosine_similarity_f32`] |
//!
//! Output spatial size of the strided ops: [`conv_out_size`].
//!
//! [`pool`] holds the persistent intra-op thread pool the network splits these calls over.

#![allow(clippy::too_many_arguments)]

mod api;
pub mod cloud;
pub mod peak;
pub mod pool;
mod quant;
mod scalar;
mod weights;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "x86_64")]
mod conv3x3;
#[cfg(target_arch = "x86_64")]
mod depthwise;
#[cfg(target_arch = "x86_64")]
mod gemm;
#[cfg(target_arch = "x86_64")]
mod quant_avx2;
#[cfg(target_arch = "x86_64")]
mod quant_avx512;
#[cfg(target_arch = "x86_64")]
mod simd;

#[cfg(test)]
mod quant_tests;
#[cfg(test)]
mod tests;

use std::fmt;
use std::ops::Range;
use std::sync::OnceLock;

pub use quant::{
    supports_act as quant_supports_act, QuantParams, QuantWeights, K_MAX as QUANT_K_MAX, QW_MAX,
};
pub use weights::{Conv3x3Weights, DepthwiseWeights, PackedWeights};

/// Instruction set of a kernel table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Isa {
    /// Portable Rust, the reference for every op.
    Scalar,
    /// AVX2 + FMA, 256-bit (the target board).
    Avx2,
    /// AVX-512F, 512-bit with masked tails.
    Avx512,
}

impl Isa {
    /// All ISAs, slowest first.
    pub const ALL: [Isa; 3] = [Isa::Scalar, Isa::Avx2, Isa::Avx512];

    /// Lower-case name as accepted by [`select`]: `scalar`, `avx2`, `avx512`.
    pub const fn name(self) -> &'static str {
        match self {
            Isa::Scalar => "scalar",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }

    /// Whether this CPU can run the ISA's kernels.
    pub fn is_available(self) -> bool {
        match self {
            Isa::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                Isa::Avx2.is_available() && std::arch::is_x86_feature_detected!("avx512f")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The fastest ISA this CPU supports.
    pub fn detect() -> Isa {
        *Isa::ALL
            .iter()
            .rev()
            .find(|i| i.is_available())
            .unwrap_or(&Isa::Scalar)
    }
}

impl fmt::Display for Isa {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The instructions that add u8 x i8 products in the quantised GEMM ([`Kernels::gemm_q8_f32`]).
/// Every choice computes the same exact i32 sums (7-bit weights, [`QW_MAX`]), so the same bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Int8Dot {
    /// Portable Rust (the scalar set).
    Scalar,
    /// `vpmaddubsw` + `vpmaddwd` + `vpaddd` on 256 bits (AVX2; the AVX-512 set without VNNI
    /// runs it too).
    Madd,
    /// `vpdpbusd` on 256 bits, VEX-encoded (AVX-VNNI).
    AvxVnni,
    /// `vpdpbusd` on 512 bits (AVX-512 VNNI).
    Avx512Vnni,
}

impl Int8Dot {
    /// Whether this CPU has the instructions.
    pub fn is_available(self) -> bool {
        match self {
            Int8Dot::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Int8Dot::Madd => Isa::Avx2.is_available(),
            #[cfg(target_arch = "x86_64")]
            Int8Dot::AvxVnni => {
                Isa::Avx2.is_available() && std::arch::is_x86_feature_detected!("avxvnni")
            }
            #[cfg(target_arch = "x86_64")]
            Int8Dot::Avx512Vnni => {
                Isa::Avx512.is_available() && std::arch::is_x86_feature_detected!("avx512vnni")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}

/// Activation fused into a kernel's epilogue (applied after the bias).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Act {
    /// Identity.
    #[default]
    None,
    /// `max(x, 0)`.
    Relu,
    /// `min(max(x, 0), 6)`.
    Relu6,
    /// h-swish: `x * (relu6(x + 3) / 6)` (MobileNetV3's `h_swish`, evaluated in that order).
    HardSwish,
    /// h-sigmoid: `relu6(x + 3) / 6` (MobileNetV3's `h_sigmoid`; equals PyTorch `Hardsigmoid`).
    HardSigmoid,
    /// `1 / (1 + exp(-x))`.
    Sigmoid,
}

impl Act {
    /// Scalar reference of the activation.
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Act::None => x,
            Act::Relu => x.max(0.0),
            Act::Relu6 => x.clamp(0.0, 6.0),
            Act::HardSwish => x * ((x + 3.0).clamp(0.0, 6.0) / 6.0),
            Act::HardSigmoid => (x + 3.0).clamp(0.0, 6.0) / 6.0,
            Act::Sigmoid => 1.0 / (1.0 + (-x).exp()),
        }
    }
}

/// Errors of the kernel layer: bad selection, or arguments that do not fit together.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KernelError {
    /// The name is not one of `scalar`, `avx2`, `avx2-vnni`, `avx512`, `avx512-vnni`, `auto`.
    #[error(
        "unknown kernel set {name:?}: expected scalar, avx2, avx2-vnni, avx512, avx512-vnni or auto"
    )]
    UnknownIsa {
        /// The name given.
        name: String,
    },
    /// The CPU lacks the instructions of the requested set.
    #[error("kernel set {isa} is not supported by this CPU")]
    Unavailable {
        /// The set asked for.
        isa: Isa,
    },
    /// The CPU lacks the int8 dot-product instructions of the requested set.
    #[error("kernel set {name} is not supported by this CPU (no {dot:?})")]
    UnavailableDot {
        /// The set asked for.
        name: &'static str,
        /// Its dot product.
        dot: Int8Dot,
    },
    /// A buffer is shorter than the shape and stride require.
    #[error("{what}: buffer holds {len} floats, needs at least {needed}")]
    BufferTooSmall {
        /// Which argument.
        what: &'static str,
        /// Its length.
        len: usize,
        /// Required length.
        needed: usize,
    },
    /// A pixel / row stride is smaller than the number of channels / columns it must hold.
    #[error("{what}: stride {ld} is smaller than the row width {width}")]
    StrideTooSmall {
        /// Which argument.
        what: &'static str,
        /// The stride given.
        ld: usize,
        /// Channels or columns per row.
        width: usize,
    },
    /// Dimensions that do not agree (weights vs tensor, unsupported stride or kernel size...).
    #[error("{what}: got {got}, expected {expected}")]
    ShapeMismatch {
        /// Which quantity.
        what: &'static str,
        /// The value given.
        got: usize,
        /// The value required.
        expected: usize,
    },
    /// A quantisation range that is not finite or has `min > max` (or a scale that is not
    /// positive).
    #[error("quantisation range [{min}, {max}] is not a finite range with min <= max")]
    BadQuantRange {
        /// Low end.
        min: f32,
        /// High end.
        max: f32,
    },
    /// A weight or bias to quantise is NaN or infinite.
    #[error("weight or bias {value} is not finite: cannot quantise it")]
    NonFiniteWeight {
        /// The value.
        value: f32,
    },
    /// An output row range outside the output image.
    #[error("output rows {start}..{end} outside 0..{h_out}")]
    BadRows {
        /// Range start.
        start: usize,
        /// Range end.
        end: usize,
        /// Output height.
        h_out: usize,
    },
}

/// Output size of a convolution with kernel `ksize`, zero padding `ksize / 2` and `stride`,
/// PyTorch's `floor((size + 2 * pad - ksize) / stride) + 1` (for odd `ksize`: `ceil(size / stride)`).
pub fn conv_out_size(size: usize, ksize: usize, stride: usize) -> usize {
    let pad = ksize / 2;
    if size + 2 * pad < ksize || stride == 0 {
        return 0;
    }
    (size + 2 * pad - ksize) / stride + 1
}

/// Stride and zero padding before the first row and column of a spatial convolution
/// ([`Kernels::depthwise_rows_padded_f32`], [`Kernels::conv3x3_padded_f32`]). The output size
/// stays [`conv_out_size`]`(n, k, stride)`; input rows and columns past the image read as zeros,
/// however many the last outputs need. PyTorch's symmetric padding is `k / 2` before
/// ([`Window::symmetric`]); TensorFlow's "SAME" for an odd `k` has the same output size and a
/// padding before of `((out - 1) * stride + k - n) / 2`, which can be smaller (EfficientNet-Lite's
/// stride-2 layers: 0 for `k = 3` on an even side).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// 1 or 2.
    pub stride: usize,
    /// Zero rows before row 0 (at most `k / 2`).
    pub pad_top: usize,
    /// Zero columns before column 0 (at most `k / 2`).
    pub pad_left: usize,
}

impl Window {
    /// PyTorch's symmetric zero padding `k / 2` for an odd kernel size `k`.
    pub fn symmetric(k: usize, stride: usize) -> Self {
        Self {
            stride,
            pad_top: k / 2,
            pad_left: k / 2,
        }
    }

    /// The input rows `lo..hi` (clipped to `0..h`) that output rows `rows` of a `k x k` window
    /// read; `lo == hi` when `rows` is empty or reads only padding.
    pub fn input_rows(&self, rows: &Range<usize>, k: usize, h: usize) -> (usize, usize) {
        if rows.is_empty() {
            return (0, 0);
        }
        let lo = (rows.start * self.stride)
            .saturating_sub(self.pad_top)
            .min(h);
        let hi = ((rows.end - 1) * self.stride + k)
            .saturating_sub(self.pad_top)
            .min(h);
        (lo, hi.max(lo))
    }
}

// Internal entry-point signatures, identical in scalar.rs, avx2.rs, avx512.rs. Arguments are
// validated by the `Kernels` methods (api.rs) before the call; the SIMD bodies rely on it.
type GemmFn = unsafe fn(usize, &[f32], usize, &PackedWeights, Act, &mut [f32], usize);
/// (m, a with its stride, weights, act, c, ldc, accumulate)
type GemmQ8Fn = unsafe fn(usize, quant::Q8Rows<'_>, &QuantWeights, Act, &mut [f32], usize, bool);
/// (src, ld_src, pixels, c, act, params, dst, ld_dst): dst = q(act(src))
type QuantActFn = unsafe fn(&[f32], usize, usize, usize, Act, QuantParams, &mut [u8], usize);
/// (input, in_row0, h, w, ld_in, weights, window, act, out, ld_out, rows)
type DepthwiseFn = unsafe fn(
    &[f32],
    usize,
    usize,
    usize,
    usize,
    &DepthwiseWeights,
    Window,
    Act,
    &mut [f32],
    usize,
    Range<usize>,
);
/// (input, h, w, ld_in, weights, window, act, out, ld_out, rows, scratch)
type Conv3x3Fn = unsafe fn(
    &[f32],
    usize,
    usize,
    usize,
    &Conv3x3Weights,
    Window,
    Act,
    &mut [f32],
    usize,
    Range<usize>,
    &mut [f32],
);
/// (src, ld_src, dst, ld_dst, pixels, c, act); src == None means in place on dst.
type ActFn = unsafe fn(Option<&[f32]>, usize, &mut [f32], usize, usize, usize, Act);
/// (x, pixels, c, ld, avg_out, max_out)
type PoolFn = unsafe fn(&[f32], usize, usize, usize, Option<&mut [f32]>, Option<&mut [f32]>);
/// (x, pixels, c, ld, s, act): x = act(x * s[ch])
type ScaleFn = unsafe fn(&mut [f32], usize, usize, usize, &[f32], Act);
/// (x, ld_x, s, acc, ld_acc, pixels, c, accumulate)
type ScaleAddFn = unsafe fn(&[f32], usize, &[f32], &mut [f32], usize, usize, usize, bool);
/// (x, ld_x, y, ld_y, pixels, c, act): x = act(x + y)
type AddFn = unsafe fn(&mut [f32], usize, &[f32], usize, usize, usize, Act);
/// (x, pixels, c, ld, s): x[p, ch] *= s[p]
type MulMapFn = unsafe fn(&mut [f32], usize, usize, usize, &[f32]);
/// (input, h_in, w_in, c, ld_in, out, h_out, w_out, ld_out, rows)
type ResizeFn =
    unsafe fn(&[f32], usize, usize, usize, usize, &mut [f32], usize, usize, usize, Range<usize>);
/// (x, pixels, c, ld, r, out)
type CosineFn = unsafe fn(&[f32], usize, usize, usize, &[f32], &mut [f32]);

/// A table of kernels for one instruction set. Obtain one with [`best`], [`select`] or
/// [`for_isa`]; the methods (see the module docs) check their arguments and dispatch.
pub struct Kernels {
    isa: Isa,
    dot: Int8Dot,
    name: &'static str,
    gemm: GemmFn,
    gemm_acc: GemmFn,
    gemm_q8: GemmQ8Fn,
    quantize_act: QuantActFn,
    depthwise: DepthwiseFn,
    conv3x3: Conv3x3Fn,
    act: ActFn,
    pool: PoolFn,
    scale: ScaleFn,
    scale_add: ScaleAddFn,
    add: AddFn,
    mul_map: MulMapFn,
    resize: ResizeFn,
    cosine: CosineFn,
}

impl fmt::Debug for Kernels {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Kernels")
            .field("isa", &self.isa)
            .field("dot", &self.dot)
            .finish()
    }
}

macro_rules! kernel_table {
    ($isa:expr, $m:ident) => {
        kernel_table!($isa, $m, Int8Dot::Madd, $isa.name(), $m::gemm_q8)
    };
    ($isa:expr, $m:ident, $dot:expr, $name:expr, $q8:path) => {
        Kernels {
            isa: $isa,
            dot: $dot,
            name: $name,
            gemm: $m::gemm,
            gemm_acc: $m::gemm_acc,
            gemm_q8: $q8,
            quantize_act: $m::quantize_act_rows,
            depthwise: $m::depthwise,
            conv3x3: $m::conv3x3,
            act: $m::act,
            pool: $m::pool,
            scale: $m::scale,
            scale_add: $m::scale_add,
            add: $m::add,
            mul_map: $m::mul_map,
            resize: $m::resize,
            cosine: $m::cosine,
        }
    };
}

static SCALAR: Kernels = kernel_table!(
    Isa::Scalar,
    scalar,
    Int8Dot::Scalar,
    "scalar",
    scalar::gemm_q8
);
#[cfg(target_arch = "x86_64")]
static AVX2: Kernels = kernel_table!(Isa::Avx2, avx2);
#[cfg(target_arch = "x86_64")]
static AVX2_VNNI: Kernels = kernel_table!(
    Isa::Avx2,
    avx2,
    Int8Dot::AvxVnni,
    "avx2-vnni",
    quant_avx2::gemm_q8_vnni
);
#[cfg(target_arch = "x86_64")]
static AVX512: Kernels = kernel_table!(Isa::Avx512, avx512);
#[cfg(target_arch = "x86_64")]
static AVX512_VNNI: Kernels = kernel_table!(
    Isa::Avx512,
    avx512,
    Int8Dot::Avx512Vnni,
    "avx512-vnni",
    quant_avx512::gemm_q8
);

/// Every kernel table of this build, slowest first: the scalar set, then per ISA the set without
/// and with VNNI.
fn all_tables() -> Vec<&'static Kernels> {
    let mut v = vec![&SCALAR];
    #[cfg(target_arch = "x86_64")]
    v.extend([&AVX2, &AVX2_VNNI, &AVX512, &AVX512_VNNI]);
    v
}

/// Every kernel table this CPU can run, slowest first (tests and benches that compare the
/// quantised GEMM's bodies).
pub fn all_available() -> Vec<&'static Kernels> {
    all_tables()
        .into_iter()
        .filter(|k| k.isa.is_available() && k.dot.is_available())
        .collect()
}

/// The table of `isa` with the fastest int8 dot product this CPU has for it (VNNI where
/// present), or `None` if the CPU cannot run `isa`.
pub fn fastest(isa: Isa) -> Option<&'static Kernels> {
    all_available().into_iter().rev().find(|k| k.isa == isa)
}

/// The kernel table of `isa`, or `None` if this CPU cannot run it.
pub fn for_isa(isa: Isa) -> Option<&'static Kernels> {
    if !isa.is_available() {
        return None;
    }
    match isa {
        Isa::Scalar => Some(&SCALAR),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => Some(&AVX2),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => Some(&AVX512),
        #[cfg(not(target_arch = "x86_64"))]
        _ => None,
    }
}

/// Kernel table by name: `scalar`, `avx2`, `avx2-vnni`, `avx512`, `avx512-vnni`, or `auto` (the
/// fastest available); case-insensitive, surrounding blanks ignored.
pub fn select(name: &str) -> Result<&'static Kernels, KernelError> {
    let name = name.trim().to_ascii_lowercase();
    if name.is_empty() || name == "auto" {
        let isa = Isa::detect();
        return fastest(isa).ok_or(KernelError::Unavailable { isa });
    }
    let Some(k) = all_tables().into_iter().find(|k| k.name == name) else {
        // A set this build has no table for (off x86) is unavailable, not unknown.
        return Err(match Isa::ALL.into_iter().find(|i| i.name() == name) {
            Some(isa) => KernelError::Unavailable { isa },
            None => KernelError::UnknownIsa { name },
        });
    };
    if !k.isa.is_available() {
        Err(KernelError::Unavailable { isa: k.isa })
    } else if !k.dot.is_available() {
        Err(KernelError::UnavailableDot {
            name: k.name,
            dot: k.dot,
        })
    } else {
        Ok(k)
    }
}

/// Name of the environment variable that forces a kernel set.
pub const ENV_VAR: &str = "MOSTS_KERNELS";

/// Kernel table named by `MOSTS_KERNELS` (unset: `auto`), as [`select`] does; not cached.
pub fn from_env() -> Result<&'static Kernels, KernelError> {
    match std::env::var(ENV_VAR) {
        Ok(v) => select(&v),
        Err(_) => select("auto"),
    }
}

/// The process-wide kernel table: `MOSTS_KERNELS` if set and valid, else the fastest available.
/// Probed once and logged once.
pub fn best() -> &'static Kernels {
    static BEST: OnceLock<&'static Kernels> = OnceLock::new();
    BEST.get_or_init(|| {
        let k = match from_env() {
            Ok(k) => k,
            Err(e) => {
                log::error!("{ENV_VAR}: {e}; using auto");
                fastest(Isa::detect()).unwrap_or(&SCALAR)
            }
        };
        log::info!(
            "kernels: using {} (cpu supports: {})",
            k.name,
            all_available()
                .iter()
                .map(|k| k.name)
                .collect::<Vec<_>>()
                .join(", ")
        );
        k
    })
}

/// CPU time consumed by the calling thread (Linux `CLOCK_THREAD_CPUTIME_ID`), or `None` where
/// unavailable. For benches on shared machines: unlike wall time it does not count the time the
/// thread waits for a core.
pub fn thread_cpu_time() -> Option<std::time::Duration> {
    #[cfg(all(target_os = "linux", target_pointer_width = "64"))]
    {
        #[repr(C)]
        struct Timespec {
            tv_sec: i64,
            tv_nsec: i64,
        }
        extern "C" {
            fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
        }
        const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
        let mut ts = Timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: clock_gettime writes one timespec (two i64 on 64-bit Linux) into `ts`.
        let rc = unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        if rc == 0 {
            return Some(std::time::Duration::new(
                ts.tv_sec as u64,
                ts.tv_nsec as u32,
            ));
        }
        None
    }
    #[cfg(not(all(target_os = "linux", target_pointer_width = "64")))]
    {
        None
    }
}

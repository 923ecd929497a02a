//! Weight containers repacked once at load into the layouts the kernels read.
//!
//! * [`PackedWeights`]: a `k x n` matrix (GEMM right-hand side) in column panels of
//!   [`PackedWeights::PANEL`] columns, zero padded, plus a bias vector.
//! * [`DepthwiseWeights`]: per-channel `ksize x ksize` filters stored tap-major (`[tap][c]`).
//! * [`Conv3x3Weights`]: a dense 3x3 convolution as a `(9 * cin) x cout` [`PackedWeights`].
//!
//! Constructors take PyTorch's layouts (`[out, in]`, `[out, in, kh, kw]`, `[c, 1, kh, kw]`)
//! and fail with [`KernelError`] when lengths do not match.

use super::KernelError;

fn check_len(what: &'static str, len: usize, expected: usize) -> Result<(), KernelError> {
    if len != expected {
        return Err(KernelError::ShapeMismatch {
            what,
            got: len,
            expected,
        });
    }
    Ok(())
}

/// GEMM weights `W[k, n]` with bias `b[n]`, repacked once at load.
///
/// Layout (private to the kernels): row-major `k x ldb` with `ldb = n` rounded up to a multiple
/// of [`PackedWeights::PANEL`] (16), columns past `n` zero, so every 16-column panel can be read
/// with full vector loads (the scalar reference and the small-k tiles read this), and the same
/// matrix panel-major, `panels[(p * k + kk) * 16 + j] = W[kk, 16 p + j]`, for the blocked SIMD
/// GEMM: a tile streams its panels contiguously instead of striding by `ldb` (at `n = 1024` a
/// 4 KB stride that maps every weight row to the same L1 set). The bias is zero padded to `ldb`.
#[derive(Debug, Clone, PartialEq)]
pub struct PackedWeights {
    pub(super) k: usize,
    pub(super) n: usize,
    pub(super) ldb: usize,
    pub(super) w: Vec<f32>,
    pub(super) panels: Vec<f32>,
    pub(super) bias: Vec<f32>,
}

impl PackedWeights {
    /// Columns per panel.
    pub const PANEL: usize = 16;

    /// From a row-major `k x n` matrix `w_kn[kk * n + j]` (input channel `kk`, output `j`)
    /// and an optional bias of length `n` (absent: zeros).
    pub fn from_kn(
        w_kn: &[f32],
        k: usize,
        n: usize,
        bias: Option<&[f32]>,
    ) -> Result<Self, KernelError> {
        check_len("PackedWeights::from_kn weights", w_kn.len(), k * n)?;
        Self::build(k, n, bias, |kk, j| w_kn[kk * n + j])
    }

    /// From PyTorch's `[out, in]` order (a `Linear` weight, or a 1x1 `Conv2d` weight
    /// `[out, in, 1, 1]` flattened): `w_oi[j * k + kk]`, with `n = out`, `k = in`.
    pub fn from_out_in(
        w_oi: &[f32],
        n_out: usize,
        k_in: usize,
        bias: Option<&[f32]>,
    ) -> Result<Self, KernelError> {
        check_len(
            "PackedWeights::from_out_in weights",
            w_oi.len(),
            k_in * n_out,
        )?;
        Self::build(k_in, n_out, bias, |kk, j| w_oi[j * k_in + kk])
    }

    fn build(
        k: usize,
        n: usize,
        bias: Option<&[f32]>,
        get: impl Fn(usize, usize) -> f32,
    ) -> Result<Self, KernelError> {
        if k == 0 || n == 0 {
            return Err(KernelError::ShapeMismatch {
                what: "PackedWeights dimension (k or n)",
                got: 0,
                expected: 1,
            });
        }
        if let Some(b) = bias {
            check_len("PackedWeights bias", b.len(), n)?;
        }
        let ldb = n.div_ceil(Self::PANEL) * Self::PANEL;
        let mut w = vec![0.0f32; k * ldb];
        for kk in 0..k {
            for j in 0..n {
                w[kk * ldb + j] = get(kk, j);
            }
        }
        let mut bias_p = vec![0.0f32; ldb];
        if let Some(b) = bias {
            bias_p[..n].copy_from_slice(b);
        }
        let p = Self::PANEL;
        let mut panels = vec![0.0f32; k * ldb];
        for (pj, panel) in panels.chunks_exact_mut(k * p).enumerate() {
            for (kk, dst) in panel.chunks_exact_mut(p).enumerate() {
                dst.copy_from_slice(&w[kk * ldb + pj * p..kk * ldb + pj * p + p]);
            }
        }
        Ok(Self {
            k,
            n,
            ldb,
            w,
            panels,
            bias: bias_p,
        })
    }

    /// Inner dimension (input channels).
    pub fn k(&self) -> usize {
        self.k
    }

    /// Output columns (output channels).
    pub fn n(&self) -> usize {
        self.n
    }

    /// The bias, length `n`.
    pub fn bias(&self) -> &[f32] {
        &self.bias[..self.n]
    }

    /// Element `W[kk, j]` (for tests and debugging).
    pub fn get(&self, kk: usize, j: usize) -> f32 {
        self.w[kk * self.ldb + j]
    }

    /// Number of 16-column panels.
    pub(super) fn n_panels(&self) -> usize {
        self.ldb / Self::PANEL
    }
}

/// Depthwise convolution weights: one `ksize x ksize` filter and a bias per channel.
///
/// Stored tap-major: `taps[(ky * ksize + kx) * c + ch]`, so SIMD bodies load channel vectors.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthwiseWeights {
    pub(super) c: usize,
    pub(super) ksize: usize,
    pub(super) taps: Vec<f32>,
    pub(super) bias: Vec<f32>,
}

impl DepthwiseWeights {
    /// From PyTorch's depthwise `Conv2d` weight `[c, 1, ksize, ksize]` (`w[(ch * ksize + ky) *
    /// ksize + kx]`) and an optional bias of length `c`. `ksize` must be odd, 1..=7.
    pub fn from_pytorch(
        w: &[f32],
        c: usize,
        ksize: usize,
        bias: Option<&[f32]>,
    ) -> Result<Self, KernelError> {
        if ksize.is_multiple_of(2) || ksize > 7 {
            return Err(KernelError::ShapeMismatch {
                what: "depthwise kernel size (odd, <= 7)",
                got: ksize,
                expected: 3,
            });
        }
        if c == 0 {
            return Err(KernelError::ShapeMismatch {
                what: "depthwise channels",
                got: 0,
                expected: 1,
            });
        }
        let kk = ksize * ksize;
        check_len("DepthwiseWeights weights", w.len(), c * kk)?;
        let mut taps = vec![0.0f32; kk * c];
        for ch in 0..c {
            for t in 0..kk {
                taps[t * c + ch] = w[ch * kk + t];
            }
        }
        let bias = match bias {
            Some(b) => {
                check_len("DepthwiseWeights bias", b.len(), c)?;
                b.to_vec()
            }
            None => vec![0.0; c],
        };
        Ok(Self {
            c,
            ksize,
            taps,
            bias,
        })
    }

    /// Channels.
    pub fn channels(&self) -> usize {
        self.c
    }

    /// Kernel size (3 or 5 in the network).
    pub fn ksize(&self) -> usize {
        self.ksize
    }
}

/// Dense 3x3 convolution weights (pad 1), as a GEMM over im2col rows.
///
/// The inner index is `(ky * 3 + kx) * cin + ci`.
#[derive(Debug, Clone, PartialEq)]
pub struct Conv3x3Weights {
    pub(super) cin: usize,
    pub(super) cout: usize,
    pub(super) packed: PackedWeights,
}

impl Conv3x3Weights {
    /// Output pixels per im2col chunk (see [`Conv3x3Weights::scratch_len`]).
    pub const CHUNK_PIXELS: usize = 64;

    /// From PyTorch's `Conv2d` weight `[cout, cin, 3, 3]` (`w[((co * cin + ci) * 3 + ky) * 3 +
    /// kx]`) and an optional bias of length `cout`.
    pub fn from_pytorch(
        w: &[f32],
        cout: usize,
        cin: usize,
        bias: Option<&[f32]>,
    ) -> Result<Self, KernelError> {
        check_len("Conv3x3Weights weights", w.len(), cout * cin * 9)?;
        if cin == 0 {
            return Err(KernelError::ShapeMismatch {
                what: "conv3x3 input channels",
                got: 0,
                expected: 1,
            });
        }
        let k = 9 * cin;
        let mut w_kn = vec![0.0f32; k * cout];
        for co in 0..cout {
            for ci in 0..cin {
                for t in 0..9 {
                    w_kn[(t * cin + ci) * cout + co] = w[(co * cin + ci) * 9 + t];
                }
            }
        }
        let packed = PackedWeights::from_kn(&w_kn, k, cout, bias)?;
        Ok(Self { cin, cout, packed })
    }

    /// Input channels.
    pub fn cin(&self) -> usize {
        self.cin
    }

    /// Output channels.
    pub fn cout(&self) -> usize {
        self.cout
    }

    /// Floats of scratch space [`super::Kernels::conv3x3_f32`] needs:
    /// `CHUNK_PIXELS * 9 * cin` (an im2col block). Allocate once at load.
    pub fn scratch_len(&self) -> usize {
        Self::CHUNK_PIXELS * 9 * self.cin
    }
}

//! The MOSTS network engine: weights in the authors' checkpoint names ([`weights`]), layers with
//! folded BatchNorm ([`layers`], inner loops in [`ops`]), backbones behind one description
//! ([`backbone`], run by [`features`]), the MOSTS head ([`head`]) and the engine with Siamese and
//! cached-reference modes ([`model`]).

pub mod backbone;
pub mod calibrate;
pub mod checkpoint;
pub mod error;
pub mod features;
pub mod head;
pub mod layers;
pub mod model;
pub mod npy;
pub mod ops;
pub mod profile;
pub mod soup;
pub mod weights;

pub use error::NnError;
pub use model::{chw_to_hwc, Engine};

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::config::{check_range, ConfigError};
use weights::ModelMeta;

/// Which kernel set the engine uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum KernelChoice {
    /// The fastest set this CPU supports (`MOSTS_KERNELS` may force one).
    #[default]
    Auto,
    /// AVX-512F with the AVX-512 VNNI int8 GEMM.
    Avx512Vnni,
    /// AVX-512F (its int8 GEMM without VNNI).
    Avx512,
    /// AVX2 + FMA with the AVX-VNNI int8 GEMM (Alder Lake-class boards).
    Avx2Vnni,
    /// AVX2 + FMA (the target board).
    Avx2,
    /// Portable scalar reference.
    Scalar,
}

impl KernelChoice {
    /// The spelling of `crate::kernels::select`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Avx512Vnni => "avx512-vnni",
            Self::Avx512 => "avx512",
            Self::Avx2Vnni => "avx2-vnni",
            Self::Avx2 => "avx2",
            Self::Scalar => "scalar",
        }
    }
}

/// Which GEMM runs the 1x1 and dense convolutions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum GemmChoice {
    /// faer's matmul (its own runtime SIMD dispatch, ignores `kernels`), then bias + activation.
    Faer,
    /// The kernel set's packed GEMM with fused bias + activation (follows `kernels`).
    #[default]
    Kernels,
}

/// Arithmetic of the network's layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Precision {
    /// Every layer in float32.
    #[default]
    Fp32,
    /// The 1x1 convolutions the model file's int8 calibration covers (`mosts quantize`) in int8
    /// (u8 inputs, 7-bit per-channel weights, i32 sums, fused fp32 output); the rest in float32.
    Int8,
}

impl Precision {
    /// The spelling of the command line and configuration.
    pub fn name(self) -> &'static str {
        match self {
            Self::Fp32 => "fp32",
            Self::Int8 => "int8",
        }
    }
}

/// How an [`Engine`] is built.
#[derive(Debug, Clone, PartialEq)]
pub struct EngineOptions {
    /// Intra-op threads (1 = the calling thread only).
    pub threads: usize,
    /// Kernel set.
    pub kernels: KernelChoice,
    /// GEMM backend.
    pub gemm: GemmChoice,
    /// Capacity of the cached-reference store (several floor textures at once).
    pub max_references: usize,
    /// Layer arithmetic (int8 needs a calibrated model file).
    pub precision: Precision,
}

impl Default for EngineOptions {
    fn default() -> Self {
        Self {
            threads: 1,
            kernels: KernelChoice::Auto,
            gemm: GemmChoice::Kernels,
            max_references: 4,
            precision: Precision::Fp32,
        }
    }
}

/// Most intra-op threads accepted.
pub const MAX_THREADS: usize = 64;
/// Most cached references accepted.
pub const MAX_REFERENCES: usize = 64;

/// Configuration section `[network]` (see `deploy/mosts.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworkConfig {
    /// Kernel set: auto, avx512-vnni, avx512, avx2-vnni, avx2 or scalar.
    pub kernels: KernelChoice,
    /// GEMM backend: faer or kernels.
    pub gemm: GemmChoice,
    /// Intra-op threads of the network stage.
    pub threads: usize,
    /// Layer arithmetic: fp32, or int8 (the model file must carry an int8 calibration, made by
    /// `mosts quantize`).
    pub precision: Precision,
    /// Model file (safetensors, authors' names). Absent: the embedded default.
    pub model_path: Option<PathBuf>,
    /// Reference images of the drivable floor texture(s), cached at start (cached mode).
    pub reference_paths: Vec<PathBuf>,
    /// Capacity of the cached-reference store (references can be swapped at run time).
    pub max_references: usize,
    /// Probability at or above which a ground pixel counts as drivable. Absent (the default): the
    /// model file's own operating threshold (`mosts.drivable_threshold` metadata, chosen on
    /// validation data when the model was made: 0.1 for the default model v3), else the paper's
    /// 0.5 ([`NetworkConfig::threshold_for`]). Set it to override the model.
    pub drivable_threshold: Option<f32>,
    /// When the fusion ignores the network for a frame (`[network.fail_safe]`).
    pub fail_safe: FailSafeConfig,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            kernels: KernelChoice::Auto,
            gemm: GemmChoice::Kernels,
            threads: 1,
            precision: Precision::Fp32,
            model_path: None,
            reference_paths: Vec::new(),
            max_references: 4,
            drivable_threshold: None,
            fail_safe: FailSafeConfig::default(),
        }
    }
}

/// Threshold of a model that states none and a configuration that sets none (the paper's).
pub const FALLBACK_THRESHOLD: f32 = 0.5;

impl NetworkConfig {
    /// The drivable threshold in force with a model of `meta`: the configuration's when set, else
    /// the model file's, else [`FALLBACK_THRESHOLD`]; and where it came from.
    pub fn threshold_for(&self, meta: &ModelMeta) -> (f32, &'static str) {
        match (self.drivable_threshold, meta.drivable_threshold) {
            (Some(t), _) => (t, "network.drivable_threshold of the configuration"),
            (None, Some(t)) => (t, "the model file's mosts.drivable_threshold"),
            (None, None) => (
                FALLBACK_THRESHOLD,
                "the paper's 0.5: neither the configuration nor the model sets one",
            ),
        }
    }

    /// Check value ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range("network.threads", self.threads, 1, MAX_THREADS)?;
        check_range(
            "network.max_references",
            self.max_references,
            1,
            MAX_REFERENCES,
        )?;
        if let Some(t) = self.drivable_threshold {
            check_range("network.drivable_threshold", t, 0.0, 1.0)?;
        }
        self.fail_safe.validate()?;
        if self.reference_paths.len() > self.max_references {
            return Err(ConfigError::OutOfRange {
                field: "network.reference_paths".into(),
                value: format!("{} paths", self.reference_paths.len()),
                expected: format!("at most network.max_references = {}", self.max_references),
            });
        }
        Ok(())
    }

    /// The engine options this section asks for.
    pub fn engine_options(&self) -> EngineOptions {
        EngineOptions {
            threads: self.threads,
            kernels: self.kernels,
            gemm: self.gemm,
            max_references: self.max_references,
            precision: self.precision,
        }
    }
}

/// Largest `network.fail_safe.min_ground_px` accepted (more pixels than any camera image has).
pub const MAX_FAIL_SAFE_GROUND_PX: u32 = 1 << 24;

/// Configuration section `[network.fail_safe]`: when the fusion publishes the ground plane's
/// drivable map (geometry only) instead of the network's verdict for a frame.
///
/// The network can only ever take drivable floor away (a ground pixel is drivable when its texture
/// probability is at least `drivable_threshold`). A reference that matches nothing, a broken model
/// or a lighting change can make it veto the whole floor, and the robot would then see a wall of
/// texture obstacles. Two tests over the ground-stage ground pixels, on the probabilities the
/// fusion itself uses (the network's map bilinearly upsampled to camera pixels):
/// * **front veto**: in the region straight in front of the robot (a bottom-centre box of the
///   image: the bottom `front_rows_fraction` of the rows, the middle `front_cols_fraction` of the
///   columns), more than `max_front_veto_fraction` of the ground pixels are vetoed. The floor the
///   robot is about to drive on is almost always drivable (it came from there); the service takes
///   no reference crop of its own, so the region is configured here.
/// * **degenerate output**: more than `degenerate_fraction` of all ground pixels are below
///   `degenerate_low` (uninformative, everything vetoed) or above `degenerate_high`
///   (uninformative, everything accepted).
///
/// A front veto or an all-low output makes the frame fall back to geometry; an all-high output
/// is only flagged, never a fallback: its map already equals the geometry-only one except for the
/// few pixels the network did veto (a small obstacle on a clean floor), which a fallback would
/// erase. Each test decides only with at least `min_ground_px` ground pixels (in the front region
/// for the veto, in the image for the degenerate test). Flags: `FLAG_NETWORK_VETO_FRONT`,
/// `FLAG_NETWORK_DEGENERATE`, `FLAG_GEOMETRY_FALLBACK`; fallback frames are counted in
/// `Status::network_fallbacks`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FailSafeConfig {
    /// Run the tests (default true). Off: the network's verdict is always published.
    pub enabled: bool,
    /// Height of the front region as a fraction of the image rows, from the bottom (0.25).
    pub front_rows_fraction: f32,
    /// Width of the front region as a fraction of the image columns, centred (0.5).
    pub front_cols_fraction: f32,
    /// Fraction of the front region's ground pixels the network may veto before the frame falls
    /// back to geometry (0.6: more than 60 % vetoed is a fallback).
    pub max_front_veto_fraction: f32,
    /// Probability below which a ground pixel counts as "near 0" for the degenerate test (0.02).
    pub degenerate_low: f32,
    /// Probability above which a ground pixel counts as "near 1" for the degenerate test (0.98).
    pub degenerate_high: f32,
    /// Fraction of the ground pixels that must be near 0 (or near 1) for the output to be
    /// degenerate (0.98).
    pub degenerate_fraction: f32,
    /// Fewest ground pixels for a test to decide: in the front region for the front veto, in the
    /// whole image for the degenerate test (1000; fewer: no decision, the network's map stands).
    pub min_ground_px: u32,
}

impl Default for FailSafeConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            front_rows_fraction: 0.25,
            front_cols_fraction: 0.5,
            max_front_veto_fraction: 0.6,
            degenerate_low: 0.02,
            degenerate_high: 0.98,
            degenerate_fraction: 0.98,
            min_ground_px: 1000,
        }
    }
}

impl FailSafeConfig {
    /// Check value ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let p = "network.fail_safe.";
        for (key, v) in [
            ("front_rows_fraction", self.front_rows_fraction),
            ("front_cols_fraction", self.front_cols_fraction),
        ] {
            check_range(&format!("{p}{key}"), v, 0.01, 1.0)?;
        }
        check_range(
            &format!("{p}max_front_veto_fraction"),
            self.max_front_veto_fraction,
            0.0,
            1.0,
        )?;
        // Low at most 0.5 and high at least 0.5 (both strict comparisons), and a fraction above
        // one half: a pixel is never both, and an output is never degenerate both ways.
        check_range(&format!("{p}degenerate_low"), self.degenerate_low, 0.0, 0.5)?;
        check_range(
            &format!("{p}degenerate_high"),
            self.degenerate_high,
            0.5,
            1.0,
        )?;
        check_range(
            &format!("{p}degenerate_fraction"),
            self.degenerate_fraction,
            0.5,
            1.0,
        )?;
        check_range(
            &format!("{p}min_ground_px"),
            self.min_ground_px,
            1,
            MAX_FAIL_SAFE_GROUND_PX,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fail_safe_defaults_validate_and_ranges_are_named() {
        assert!(NetworkConfig::default().validate().is_ok());
        let bad = [
            FailSafeConfig {
                front_rows_fraction: 0.0,
                ..FailSafeConfig::default()
            },
            FailSafeConfig {
                front_cols_fraction: 1.5,
                ..FailSafeConfig::default()
            },
            FailSafeConfig {
                max_front_veto_fraction: f32::NAN,
                ..FailSafeConfig::default()
            },
            FailSafeConfig {
                degenerate_low: 0.6,
                ..FailSafeConfig::default()
            },
            FailSafeConfig {
                degenerate_high: 0.4,
                ..FailSafeConfig::default()
            },
            FailSafeConfig {
                degenerate_fraction: 0.3,
                ..FailSafeConfig::default()
            },
            FailSafeConfig {
                min_ground_px: 0,
                ..FailSafeConfig::default()
            },
        ];
        for fs in bad {
            let cfg = NetworkConfig {
                fail_safe: fs,
                ..NetworkConfig::default()
            };
            let err = cfg.validate().expect_err("out of range");
            assert!(err.to_string().contains("network.fail_safe."), "{err}");
        }
    }
}

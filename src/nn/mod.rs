//! The MOSTS network engine: weights in the authors' checkpoint names ([`weights`]), layers with
//! folded BatchNorm ([`layers`], inner loops in [`ops`]), backbones behind one description
//! ([`backbone`], run by [`features`]), the MOSTS head ([`head`]) and the engine with Siamese and
//! cached-reference modes ([`model`]).

pub mod backbone;
pub mod checkpoint;
pub mod error;
pub mod features;
pub mod head;
pub mod layers;
pub mod model;
pub mod npy;
pub mod ops;
pub mod profile;
pub mod weights;

pub use error::NnError;
pub use model::{chw_to_hwc, Engine};

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::config::{check_range, ConfigError};

/// Which kernel set the engine uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum KernelChoice {
    /// The fastest set this CPU supports (`MOSTS_KERNELS` may force one).
    #[default]
    Auto,
    /// AVX-512F.
    Avx512,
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
            Self::Avx512 => "avx512",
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
}

impl Default for EngineOptions {
    fn default() -> Self {
        Self {
            threads: 1,
            kernels: KernelChoice::Auto,
            gemm: GemmChoice::Kernels,
            max_references: 4,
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
    /// Kernel set: auto, avx512, avx2 or scalar.
    pub kernels: KernelChoice,
    /// GEMM backend: faer or kernels.
    pub gemm: GemmChoice,
    /// Intra-op threads of the network stage.
    pub threads: usize,
    /// Model file (safetensors, authors' names). Absent: the embedded default.
    pub model_path: Option<PathBuf>,
    /// Reference images of the drivable floor texture(s), cached at start (cached mode).
    pub reference_paths: Vec<PathBuf>,
    /// Capacity of the cached-reference store (references can be swapped at run time).
    pub max_references: usize,
    /// Probability at or above which a ground pixel counts as drivable (0.1 for the default model
    /// v2: chosen on a synthetic DAS validation set, `fixtures/models/README.md`; the paper uses
    /// 0.5; re-validate with `mosts eval-das --thresholds` for another model).
    pub drivable_threshold: f32,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            kernels: KernelChoice::Auto,
            gemm: GemmChoice::Kernels,
            threads: 1,
            model_path: None,
            reference_paths: Vec::new(),
            max_references: 4,
            drivable_threshold: 0.1,
        }
    }
}

impl NetworkConfig {
    /// Check value ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range("network.threads", self.threads, 1, MAX_THREADS)?;
        check_range(
            "network.max_references",
            self.max_references,
            1,
            MAX_REFERENCES,
        )?;
        check_range(
            "network.drivable_threshold",
            self.drivable_threshold,
            0.0,
            1.0,
        )?;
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
        }
    }
}

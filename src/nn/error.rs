//! The one error type of the network engine: every variant carries the offending names, shapes or
//! file so a user can fix a bad model file without a debugger.

use std::path::PathBuf;

/// Errors from loading a model, reading images or arrays, or running the network.
#[derive(Debug, thiserror::Error)]
pub enum NnError {
    /// The intra-op worker threads could not be started.
    #[error("cannot start {threads} intra-op threads: {source}")]
    Threads {
        /// Threads asked for.
        threads: usize,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file could not be read or written.
    #[error("cannot access {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not a valid safetensors file.
    #[error("{path} is not a valid safetensors file: {message}")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// Tensors the model needs are absent from the file.
    #[error("{path}: {} missing tensor(s): {}", names.len(), names.join(", "))]
    MissingTensors {
        /// The file.
        path: PathBuf,
        /// The absent names.
        names: Vec<String>,
    },
    /// The file holds tensors the model does not use (wrong backbone or not a MOSTS model).
    #[error("{path}: {} unexpected tensor(s): {}", names.len(), names.join(", "))]
    UnexpectedTensors {
        /// The file.
        path: PathBuf,
        /// The unused names.
        names: Vec<String>,
    },
    /// Tensors have a shape other than the model's.
    #[error("{path}: {} mis-shaped tensor(s): {}", mismatches.len(), mismatches.join(", "))]
    ShapeMismatch {
        /// The file.
        path: PathBuf,
        /// One `name: expected [..], found [..]` entry per tensor.
        mismatches: Vec<String>,
    },
    /// A tensor has an element type the engine does not read.
    #[error("{path}: tensor {name} has dtype {dtype}, expected F32")]
    Dtype {
        /// The file.
        path: PathBuf,
        /// The tensor.
        name: String,
        /// The dtype found.
        dtype: String,
    },
    /// `--precision int8` / `network.precision = "int8"` with a model file that has no int8
    /// calibration.
    #[error("{path}: no int8 calibration in the model file (metadata mosts.int8): make one with `mosts quantize --model {path} --calibration DIR --out M.int8.safetensors`, or run fp32")]
    NotCalibrated {
        /// The file.
        path: PathBuf,
    },
    /// A metadata value is not understood.
    #[error("{path}: metadata {key} = {value:?} is invalid: {expected}")]
    Metadata {
        /// The file.
        path: PathBuf,
        /// The metadata key.
        key: String,
        /// The value found.
        value: String,
        /// What would be accepted.
        expected: String,
    },
    /// An input has the wrong size.
    #[error("input {what} has shape {found:?}, expected {expected:?}")]
    InputShape {
        /// Which input.
        what: String,
        /// Shape received.
        found: Vec<usize>,
        /// Shape required.
        expected: Vec<usize>,
    },
    /// The query-only forward was called before any reference was set.
    #[error("no reference set: call set_reference before forward_query")]
    NoReference,
    /// A model with a baseline residual was given reference embeddings without images.
    #[error(
        "this model has a baseline residual (mosts.baseline_residual): it needs each reference's \
         image (set_references), not only its embedding"
    )]
    NeedsReferenceImage,
    /// A kernel set was requested that this CPU cannot run.
    #[error("kernel set {requested} is not available on this CPU (available: {available})")]
    KernelsUnavailable {
        /// The requested set.
        requested: String,
        /// What this CPU supports.
        available: String,
    },
    /// A kernel rejected its arguments (a planning bug: buffers are sized at load).
    #[error("kernel call in {layer}: {source}")]
    Kernel {
        /// The layer.
        layer: &'static str,
        /// The kernel's error.
        source: crate::kernels::KernelError,
    },
    /// An image could not be decoded or encoded.
    #[error("image {path}: {message}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The codec's message.
        message: String,
    },
    /// A `.npy` file is malformed or not float32.
    #[error("npy file {path}: {message}")]
    Npy {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

//! Checkpoint -> safetensors conversion (what `mosts convert` runs).
//!
//! Input: a PyTorch checkpoint and [`ConvertOptions`]. Output: a safetensors file whose tensor
//! names are the state_dict names verbatim, floats stored as f32 (f16/bf16 kept with
//! `keep_half`), integer tensors (`num_batches_tracked`) kept as they are, and the `mosts.*`
//! metadata of [`ModelMeta`]; kind and backbone are detected from the names unless given.

use std::collections::BTreeMap;
use std::path::Path;

use super::{
    detect, read_checkpoint, write_safetensors, Backbone, CheckpointError, DType, Kind, ModelMeta,
    StateDict, Tensor,
};

/// Options of a conversion.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvertOptions {
    /// Backbone family; detected from tensor names when `None`.
    pub backbone: Option<Backbone>,
    /// Model or backbone; detected from tensor names when `None`.
    pub kind: Option<Kind>,
    /// Square input side in pixels.
    pub input_size: u32,
    /// Input normalisation (mean, std) after /255; `None` = RGB/255 (the MOSTS authors').
    pub mean_std: Option<([f32; 3], [f32; 3])>,
    /// Keep f16 and bf16 tensors as they are instead of converting them to f32.
    pub keep_half: bool,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        ConvertOptions {
            backbone: None,
            kind: None,
            input_size: 256,
            mean_std: None,
            keep_half: false,
        }
    }
}

/// What a conversion wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvertSummary {
    /// Number of tensors written.
    pub tensors: usize,
    /// Elements of all float tensors except BatchNorm running statistics (the usual
    /// "parameters" count).
    pub parameters: u64,
    /// Elements of all tensors.
    pub elements: u64,
    /// The metadata written.
    pub meta: ModelMeta,
    /// Where the state_dict was found in the checkpoint (empty = top level).
    pub found_under: Vec<String>,
    /// Whether a `module.` prefix was stripped.
    pub stripped_module_prefix: bool,
}

impl std::fmt::Display for ConvertSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} tensors, {} parameters ({} elements with BN statistics), kind {}, backbone {}",
            self.tensors, self.parameters, self.elements, self.meta.kind, self.meta.backbone
        )?;
        if !self.found_under.is_empty() {
            write!(f, ", state_dict under {}", self.found_under.join("."))?;
        }
        if self.stripped_module_prefix {
            write!(f, ", `module.` prefix stripped")?;
        }
        Ok(())
    }
}

/// Whether a tensor name is a BatchNorm buffer rather than a learnt parameter.
fn is_buffer(name: &str) -> bool {
    name.ends_with("running_mean")
        || name.ends_with("running_var")
        || name.ends_with("num_batches_tracked")
}

/// Decide metadata and dtypes for `sd` (no I/O). `source` names the input in the metadata and in
/// errors.
pub fn prepare(
    sd: &StateDict,
    source: &str,
    opts: &ConvertOptions,
) -> Result<(Vec<(String, Tensor)>, ConvertSummary), CheckpointError> {
    let (kind_guess, backbone_guess) = detect(sd.tensors.iter().map(|(n, _)| n.as_str()));
    let meta_err = |what: String| CheckpointError::Safetensors {
        file: source.to_string(),
        what,
    };
    let first: Vec<&str> = sd.tensors.iter().take(3).map(|(n, _)| n.as_str()).collect();
    let kind = opts.kind.or(kind_guess).ok_or_else(|| meta_err(format!("cannot tell whether this is a model or a backbone from its tensor names (first: {first:?}); pass --kind")))?;
    let backbone = opts.backbone.or(backbone_guess).ok_or_else(|| {
        meta_err(format!(
            "cannot tell the backbone from the tensor names (first: {first:?}); pass --backbone"
        ))
    })?;
    let meta = ModelMeta {
        kind,
        backbone,
        input_size: opts.input_size,
        mean: opts.mean_std.map(|m| m.0),
        std: opts.mean_std.map(|m| m.1),
        source: source.to_string(),
    };
    meta.validate().map_err(meta_err)?;
    let mut out = Vec::with_capacity(sd.tensors.len());
    let (mut parameters, mut elements) = (0u64, 0u64);
    for (name, t) in &sd.tensors {
        let n = t.numel() as u64;
        elements += n;
        if t.dtype.is_float() && !is_buffer(name) {
            parameters += n;
        }
        let c = t.converted(opts.keep_half);
        debug_assert!(c.dtype != DType::F64);
        out.push((name.clone(), c));
    }
    let summary = ConvertSummary {
        tensors: out.len(),
        parameters,
        elements,
        meta,
        found_under: sd.found_under.clone(),
        stripped_module_prefix: sd.stripped_module_prefix,
    };
    Ok((out, summary))
}

/// Convert the checkpoint `input` into the safetensors file `output`.
pub fn convert_checkpoint(
    input: &Path,
    output: &Path,
    opts: &ConvertOptions,
) -> Result<ConvertSummary, CheckpointError> {
    let sd = read_checkpoint(input)?;
    let source = input
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| input.display().to_string());
    let (tensors, summary) = prepare(&sd, &source, opts)?;
    let meta: BTreeMap<String, String> = summary.meta.to_map();
    write_safetensors(output, tensors.iter().map(|(n, t)| (n.as_str(), t)), &meta)?;
    Ok(summary)
}

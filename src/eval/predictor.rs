//! What an evaluation runs: a MOSTS model, the training-free baseline, or the trivial "every pixel
//! is the target" predictor, behind one interface.
//!
//! Use: [`Predictor::set_reference`] once per reference image, then [`Predictor::predict`] per
//! query. Inputs are RGB8 of any size (each predictor resizes to its input); the output is one
//! probability per pixel of an `out_w x out_h` map (the label's size), bilinearly resized
//! (align_corners = false) from the predictor's own map. The baseline's output is already
//! thresholded (0 or 1).

use super::baseline::Baseline;
use super::EvalError;
use crate::nn::ops::resize_bilinear;
use crate::nn::Engine;

/// A MOSTS engine with its input buffers.
#[derive(Debug, Clone)]
pub struct ModelPredictor {
    engine: Engine,
    name: String,
    input: Vec<f32>,
}

impl ModelPredictor {
    /// Wrap an engine; `name` is what reports call it (e.g. the model file).
    pub fn new(engine: Engine, name: impl Into<String>) -> Self {
        let n = engine.input_size();
        Self {
            engine,
            name: name.into(),
            input: vec![0.0; n * n * 3],
        }
    }

    /// The engine.
    pub fn engine(&self) -> &Engine {
        &self.engine
    }
}

/// A segmenter under evaluation.
#[derive(Debug, Clone)]
pub enum Predictor {
    /// A MOSTS model (cached-reference mode: the reference branch runs once per reference).
    Model(Box<ModelPredictor>),
    /// The training-free cosine-similarity baseline.
    Baseline(Box<Baseline>),
    /// Every pixel is the target (the trivial baseline; its texture mIoU is the mean target
    /// fraction per class).
    AllTarget,
}

impl Predictor {
    /// A model predictor.
    pub fn model(engine: Engine, name: impl Into<String>) -> Self {
        Self::Model(Box::new(ModelPredictor::new(engine, name)))
    }

    /// What reports call this predictor.
    pub fn name(&self) -> String {
        match self {
            Self::Model(m) => m.name.clone(),
            Self::Baseline(b) => b.name(),
            Self::AllTarget => "all-target".into(),
        }
    }

    /// The method: `model`, `baseline` or `all-target`.
    pub fn method(&self) -> &'static str {
        match self {
            Self::Model(_) => "model",
            Self::Baseline(_) => "baseline",
            Self::AllTarget => "all-target",
        }
    }

    /// Set the reference texture (RGB8, `width x height`).
    pub fn set_reference(
        &mut self,
        rgb: &[u8],
        width: usize,
        height: usize,
    ) -> Result<(), EvalError> {
        match self {
            Self::Model(m) => {
                m.engine.prepare_rgb8(rgb, width, height, &mut m.input)?;
                m.engine.set_reference(&m.input)?;
                Ok(())
            }
            Self::Baseline(b) => b.set_reference(rgb, width, height),
            Self::AllTarget => Ok(()),
        }
    }

    /// Predict the query (RGB8, `width x height`) against the reference into `out`
    /// (`out_w * out_h` probabilities, row-major).
    #[allow(clippy::too_many_arguments)]
    pub fn predict(
        &mut self,
        rgb: &[u8],
        width: usize,
        height: usize,
        out_w: usize,
        out_h: usize,
        out: &mut [f32],
    ) -> Result<(), EvalError> {
        if out.len() != out_w * out_h {
            return Err(EvalError::OutOfRange {
                field: "prediction buffer",
                value: format!("{} for {out_w}x{out_h}", out.len()),
                expected: "out_w * out_h values",
            });
        }
        match self {
            Self::Model(m) => {
                let n = m.engine.input_size();
                m.engine.prepare_rgb8(rgb, width, height, &mut m.input)?;
                let prob = m.engine.forward_query(&m.input)?;
                resize_map(prob, n, n, out, out_w, out_h);
                Ok(())
            }
            Self::Baseline(b) => b.predict(rgb, width, height, out_w, out_h, out),
            Self::AllTarget => {
                out.fill(1.0);
                Ok(())
            }
        }
    }
}

/// Bilinear (align_corners = false) resize of a one-channel map; a plain copy at equal size.
pub fn resize_map(src: &[f32], w: usize, h: usize, out: &mut [f32], out_w: usize, out_h: usize) {
    if (w, h) == (out_w, out_h) {
        out.copy_from_slice(&src[..w * h]);
    } else {
        resize_bilinear(src, 1, h, w, 1, out, 1, out_h, out_w, false);
    }
}

//! Drivable-area segmentation (DAS) evaluation over (masked query, reference, label) triples.
//!
//! Layout of a DAS folder (close to the paper's ISOD set: RGB frames grouped by recording, a
//! reference image per floor type, a binary drivable label per frame):
//!
//! ```text
//! DIR/<scene>/reference.png        the scene's drivable floor texture (RGB, any size)
//! DIR/<scene>/query/NNNNNN.png     RGB frame with every non-ground pixel black (the ground
//!                                  stage's masked image, camera resolution)
//! DIR/<scene>/label/NNNNNN.png     8-bit, same size: non-zero = drivable (255 written), 0 = not
//! DIR/<scene>/ground/NNNNNN.png    optional, same size: the ground-plane mask (non-zero = ground)
//! DIR/<scene>/ignore/NNNNNN.png    optional, same size: non-zero = left out of every score (e.g.
//!                                  pixels without depth, whose truth is unknown)
//! ```
//!
//! Scenes are the sub-folders holding `query/` (sorted by name), frames the `query/*.png` files
//! (sorted); every query needs its label (and, when `ground/` exists, its mask) under the same
//! name (and, when `ignore/` exists, its ignore mask). A scene that sees two floor types is two scene
//! folders. Without `ground/` the ground mask is read off the query: a pixel is ground unless it is
//! exactly black. The network always sees the whole query; ignored pixels only leave the counts.
//!
//! Metric (the paper's DAS mIoU): a 2-class confusion matrix (drivable, not drivable) accumulated
//! over every pixel of every frame; IoU of each class; mIoU = their mean. Three predictions are
//! scored: the pipeline (`ground && p >= 0.5`: what the robot drives on, the network behind the
//! ground stage), the network alone (`p >= 0.5`), and the ground plane alone (the mask). The
//! network sees the masked query resized to its input and its probability map is resized back to
//! the label's size (bilinear, align_corners = false). [`evaluate_das_sweep`] also scores the
//! pipeline and the network at other thresholds `t` (`ground && p >= t`, `p >= t`) in the same
//! pass, for choosing the threshold on a validation set.

use std::path::{Path, PathBuf};

use super::predictor::Predictor;
use super::{read_gray8, read_rgb8, EvalError};
use crate::train::metrics::ConfusionMatrix;

/// One frame of a DAS folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DasFrame {
    /// Index into [`DasDataset::scenes`].
    pub scene: usize,
    /// The masked query.
    pub query: PathBuf,
    /// The drivable label.
    pub label: PathBuf,
    /// The ground mask, when the scene has `ground/`.
    pub ground: Option<PathBuf>,
    /// The ignore mask, when the scene has `ignore/`.
    pub ignore: Option<PathBuf>,
}

/// One scene of a DAS folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DasScene {
    /// Folder name.
    pub name: String,
    /// The reference image.
    pub reference: PathBuf,
}

/// The files of a DAS folder (nothing decoded yet).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DasDataset {
    /// The folder.
    pub root: PathBuf,
    /// Scenes, sorted by name.
    pub scenes: Vec<DasScene>,
    /// Frames, by scene then name.
    pub frames: Vec<DasFrame>,
}

fn sorted_dir(dir: &Path) -> Result<Vec<PathBuf>, EvalError> {
    use crate::train::TrainDataError;
    crate::train::dataset::sorted_entries(dir).map_err(|e| EvalError::Read {
        path: dir.to_path_buf(),
        message: match e {
            TrainDataError::Io { source, .. } => source.to_string(),
            other => other.to_string(),
        },
    })
}

impl DasDataset {
    /// List the scenes and frames under `root`; missing references, labels and masks are errors
    /// naming the file.
    pub fn open(root: &Path) -> Result<Self, EvalError> {
        if !root.is_dir() {
            return Err(EvalError::Missing {
                what: "DAS folder",
                path: root.to_path_buf(),
            });
        }
        let mut scenes = Vec::new();
        let mut frames = Vec::new();
        for dir in sorted_dir(root)?
            .into_iter()
            .filter(|p| p.join("query").is_dir())
        {
            let name = dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let reference = dir.join("reference.png");
            if !reference.is_file() {
                return Err(EvalError::Missing {
                    what: "scene reference",
                    path: reference,
                });
            }
            let has_ground = dir.join("ground").is_dir();
            let has_ignore = dir.join("ignore").is_dir();
            let scene = scenes.len();
            for q in sorted_dir(&dir.join("query"))?.into_iter().filter(|p| {
                p.is_file()
                    && p.extension()
                        .and_then(|e| e.to_str())
                        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
            }) {
                let file = q.file_name().map(PathBuf::from).unwrap_or_default();
                let label = dir.join("label").join(&file);
                if !label.is_file() {
                    return Err(EvalError::Missing {
                        what: "label",
                        path: label,
                    });
                }
                // An optional per-frame mask: required for every frame once its folder exists.
                let optional = |present: bool, sub: &str, what: &'static str| {
                    if !present {
                        return Ok(None);
                    }
                    let g = dir.join(sub).join(&file);
                    if g.is_file() {
                        Ok(Some(g))
                    } else {
                        Err(EvalError::Missing { what, path: g })
                    }
                };
                let ground = optional(has_ground, "ground", "ground mask")?;
                let ignore = optional(has_ignore, "ignore", "ignore mask")?;
                frames.push(DasFrame {
                    scene,
                    query: q,
                    label,
                    ground,
                    ignore,
                });
            }
            scenes.push(DasScene { name, reference });
        }
        if frames.is_empty() {
            return Err(EvalError::Format {
                path: root.to_path_buf(),
                message: "no frames: expected <scene>/reference.png, <scene>/query/*.png and \
                          <scene>/label/*.png"
                    .into(),
            });
        }
        Ok(Self {
            root: root.to_path_buf(),
            scenes,
            frames,
        })
    }
}

/// Scores of one prediction over the set.
#[derive(Debug, Clone, PartialEq)]
pub struct DasScore {
    /// IoU of the drivable class.
    pub drivable_iou: Option<f64>,
    /// IoU of the not-drivable class.
    pub not_drivable_iou: Option<f64>,
    /// Mean of the two.
    pub miou: Option<f64>,
    /// The 2-class confusion matrix (class 1 = drivable, 0 = not drivable).
    pub confusion: ConfusionMatrix,
}

impl DasScore {
    /// Scores of a 2-class confusion matrix (as [`ConfusionMatrix::new`]`(1)`).
    pub fn from_confusion(confusion: ConfusionMatrix) -> Self {
        let iou = confusion.iou_all();
        let (not_drivable_iou, drivable_iou) = (iou[0], iou[1]);
        let vals: Vec<f64> = iou.iter().flatten().copied().collect();
        let miou = (!vals.is_empty()).then(|| vals.iter().sum::<f64>() / vals.len() as f64);
        Self {
            drivable_iou,
            not_drivable_iou,
            miou,
            confusion,
        }
    }

    fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "miou": self.miou,
            "drivable_iou": self.drivable_iou,
            "not_drivable_iou": self.not_drivable_iou,
        })
    }
}

/// The scores at one threshold of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct ThresholdScore {
    /// The threshold `t`.
    pub threshold: f32,
    /// The pipeline at `t` (`ground && p >= t`).
    pub pipeline: DasScore,
    /// The network alone at `t` (`p >= t`).
    pub network: DasScore,
}

/// Result of a DAS evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct DasReport {
    /// Scenes evaluated.
    pub scenes: usize,
    /// Frames evaluated.
    pub frames: usize,
    /// The pipeline: ground mask and network (`ground && p >= 0.5`).
    pub pipeline: DasScore,
    /// The network alone (`p >= 0.5`).
    pub network: DasScore,
    /// The ground plane alone.
    pub ground: DasScore,
    /// Scores at the thresholds of a sweep, in the order asked (empty without one).
    pub sweep: Vec<ThresholdScore>,
}

impl DasReport {
    /// The JSON report.
    pub fn to_json(&self, model: &str, method: &str) -> serde_json::Value {
        let mut j = serde_json::json!({
            "miou": self.pipeline.miou,
            "pipeline": self.pipeline.to_json(),
            "network_only": self.network.to_json(),
            "ground_only": self.ground.to_json(),
            "scenes": self.scenes,
            "frames": self.frames,
            "model": model,
            "method": method,
        });
        if let (false, Some(o)) = (self.sweep.is_empty(), j.as_object_mut()) {
            let sweep: Vec<serde_json::Value> = self
                .sweep
                .iter()
                .map(|s| {
                    serde_json::json!({
                        "threshold": s.threshold,
                        "pipeline": s.pipeline.to_json(),
                        "network_only": s.network.to_json(),
                    })
                })
                .collect();
            o.insert("thresholds".into(), sweep.into());
        }
        j
    }
}

/// The three confusion matrices of one frame's worth of pixels.
#[derive(Debug, Clone)]
struct Tally {
    pipeline: ConfusionMatrix,
    network: ConfusionMatrix,
    ground: ConfusionMatrix,
    /// (pipeline, network) per threshold of the sweep.
    sweep: Vec<(ConfusionMatrix, ConfusionMatrix)>,
}

impl Tally {
    fn new(thresholds: usize) -> Self {
        Self {
            pipeline: ConfusionMatrix::new(1),
            network: ConfusionMatrix::new(1),
            ground: ConfusionMatrix::new(1),
            sweep: vec![(ConfusionMatrix::new(1), ConfusionMatrix::new(1)); thresholds],
        }
    }
}

/// A decoded frame: masked query, label and ground mask, each checked against the query's size.
/// With an ignore mask, `label` and `ground` hold only the scored pixels, in image order, and
/// `scored` their indices; [`DecodedFrame::keep_scored`] brings a full-size map to the same pixels.
#[derive(Debug, Clone)]
pub struct DecodedFrame {
    /// Masked query RGB8.
    pub query: Vec<u8>,
    /// Width of every image of the frame.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// Drivable label, 0/1, of the scored pixels.
    pub label: Vec<u8>,
    /// Ground mask, 0/1, of the scored pixels.
    pub ground: Vec<u8>,
    /// Indices of the scored pixels when the frame has an ignore mask (`None`: every pixel).
    pub scored: Option<Vec<usize>>,
}

impl DecodedFrame {
    /// `full` (one value per pixel of the frame) restricted to the scored pixels, into `out`.
    pub fn keep_scored(&self, full: &[f32], out: &mut Vec<f32>) {
        out.clear();
        match &self.scored {
            Some(idx) => out.extend(idx.iter().map(|&i| full[i])),
            None => out.extend_from_slice(full),
        }
    }
}

/// Decode one frame; wrong sizes are errors naming the file.
pub fn decode_frame(frame: &DasFrame) -> Result<DecodedFrame, EvalError> {
    let (query, w, h) = read_rgb8(&frame.query)?;
    let check = |path: &Path, gw: usize, gh: usize, what| {
        if (gw, gh) != (w, h) {
            return Err(EvalError::Size {
                path: path.to_path_buf(),
                what,
                got_w: gw,
                got_h: gh,
                expected_w: w,
                expected_h: h,
            });
        }
        Ok(())
    };
    let (label, lw, lh) = read_gray8(&frame.label)?;
    check(&frame.label, lw, lh, "the label must have its query's size")?;
    let label: Vec<u8> = label.iter().map(|&v| u8::from(v != 0)).collect();
    let ground: Vec<u8> = match &frame.ground {
        Some(path) => {
            let (g, gw, gh) = read_gray8(path)?;
            check(path, gw, gh, "the ground mask must have its query's size")?;
            g.iter().map(|&v| u8::from(v != 0)).collect()
        }
        None => query
            .chunks_exact(3)
            .map(|p| u8::from(p != [0, 0, 0]))
            .collect(),
    };
    let (label, ground, scored) = match &frame.ignore {
        Some(path) => {
            let (ig, iw, ih) = read_gray8(path)?;
            check(path, iw, ih, "the ignore mask must have its query's size")?;
            let idx: Vec<usize> = (0..ig.len()).filter(|&i| ig[i] == 0).collect();
            let pick = |v: &[u8]| idx.iter().map(|&i| v[i]).collect::<Vec<u8>>();
            (pick(&label), pick(&ground), Some(idx))
        }
        None => (label, ground, None),
    };
    Ok(DecodedFrame {
        query,
        width: w,
        height: h,
        label,
        ground,
        scored,
    })
}

/// The ground-plane-only score of a set (no network).
pub fn ground_only_score(ds: &DasDataset) -> Result<DasScore, EvalError> {
    let mut cm = ConfusionMatrix::new(1);
    let mut prob = Vec::new();
    for f in &ds.frames {
        let d = decode_frame(f)?;
        prob.clear();
        prob.extend(d.ground.iter().map(|&g| f32::from(g)));
        cm.add(0, &d.label, &prob)?;
    }
    Ok(DasScore::from_confusion(cm))
}

/// Evaluate `predictor` on every frame of `ds` with `threads` workers.
pub fn evaluate_das(
    ds: &DasDataset,
    predictor: &Predictor,
    threads: usize,
) -> Result<DasReport, EvalError> {
    evaluate_das_sweep(ds, predictor, threads, &[])
}

/// [`evaluate_das`], also scoring the pipeline and the network at each of `thresholds` (each in
/// [0, 1]; the main scores stay at 0.5) from the same probability maps.
pub fn evaluate_das_sweep(
    ds: &DasDataset,
    predictor: &Predictor,
    threads: usize,
    thresholds: &[f32],
) -> Result<DasReport, EvalError> {
    if let Some(t) = thresholds
        .iter()
        .find(|t| !(t.is_finite() && (0.0..=1.0).contains(*t)))
    {
        return Err(EvalError::OutOfRange {
            field: "threshold",
            value: t.to_string(),
            expected: "a probability in [0, 1]",
        });
    }
    let n = ds.frames.len();
    let threads = threads.clamp(1, 64).min(n.max(1));
    let references: Vec<(Vec<u8>, usize, usize)> = ds
        .scenes
        .iter()
        .map(|s| read_rgb8(&s.reference))
        .collect::<Result<_, _>>()?;
    let results: Vec<Result<Tally, EvalError>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let mut predictor = predictor.clone();
                let references = &references;
                s.spawn(move || {
                    let mut tally = Tally::new(thresholds.len());
                    let mut current = None;
                    let (mut prob, mut both, mut ground) = (Vec::new(), Vec::new(), Vec::new());
                    let mut full = Vec::new();
                    let mut at = Vec::new();
                    for f in ds.frames.iter().skip(t).step_by(threads) {
                        if current != Some(f.scene) {
                            let (rgb, w, h) = &references[f.scene];
                            predictor.set_reference(rgb, *w, *h).map_err(|e| {
                                EvalError::Format {
                                    path: ds.scenes[f.scene].reference.clone(),
                                    message: e.to_string(),
                                }
                            })?;
                            current = Some(f.scene);
                        }
                        let d = decode_frame(f)?;
                        full.resize(d.width * d.height, 0.0);
                        predictor
                            .predict(&d.query, d.width, d.height, d.width, d.height, &mut full)?;
                        d.keep_scored(&full, &mut prob);
                        both.clear();
                        both.extend(
                            prob.iter()
                                .zip(&d.ground)
                                .map(|(&p, &g)| if g != 0 { p } else { 0.0 }),
                        );
                        ground.clear();
                        ground.extend(d.ground.iter().map(|&g| f32::from(g)));
                        tally.network.add(0, &d.label, &prob)?;
                        tally.pipeline.add(0, &d.label, &both)?;
                        tally.ground.add(0, &d.label, &ground)?;
                        for (&t, (pipe, net)) in thresholds.iter().zip(&mut tally.sweep) {
                            let hard = |p: f32| if p >= t { 1.0 } else { 0.0 };
                            at.clear();
                            at.extend(prob.iter().map(|&p| hard(p)));
                            net.add(0, &d.label, &at)?;
                            at.clear();
                            at.extend(prob.iter().zip(&d.ground).map(|(&p, &g)| {
                                if g != 0 {
                                    hard(p)
                                } else {
                                    0.0
                                }
                            }));
                            pipe.add(0, &d.label, &at)?;
                        }
                    }
                    Ok(tally)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    let mut total = Tally::new(thresholds.len());
    for r in results {
        let t = r?;
        total.pipeline.merge(&t.pipeline);
        total.network.merge(&t.network);
        total.ground.merge(&t.ground);
        for (a, b) in total.sweep.iter_mut().zip(&t.sweep) {
            a.0.merge(&b.0);
            a.1.merge(&b.1);
        }
    }
    Ok(DasReport {
        scenes: ds.scenes.len(),
        frames: n,
        pipeline: DasScore::from_confusion(total.pipeline),
        network: DasScore::from_confusion(total.network),
        ground: DasScore::from_confusion(total.ground),
        sweep: thresholds
            .iter()
            .zip(total.sweep)
            .map(|(&threshold, (pipe, net))| ThresholdScore {
                threshold,
                pipeline: DasScore::from_confusion(pipe),
                network: DasScore::from_confusion(net),
            })
            .collect(),
    })
}

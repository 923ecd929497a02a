//! Training logs: the CSV log, the PNG plot of its curves, and the progress line.
//!
//! `train.csv` columns: `step` (steps done), `samples` (samples seen), `loss` (mean Combo loss
//! over the rows' window), `lr`, `samples_per_s` (over the window, wall clock), `val_miou` and
//! `val_loss` (empty unless validated at that step), `data_s`, `backbone_s`, `head_fwd_s`,
//! `head_bwd_s`, `optim_s` (seconds per step in each part over the window; data and backbone are
//! summed over worker threads, the head parts are wall time).
//!
//! `curves.png`: left panel the loss, right panel the validation mIoU (0..1), x = step; drawn with
//! tiny-skia (no text: the CSV has the numbers).
//!
//! `real_val.csv` (runs validated on the real held-out sets, [`super::realsets`]): one row per set
//! and validation point, columns `step,samples,set,miou,loss,per_class` (`per_class` is
//! `class=iou` pairs joined by `;`). `real_curves.png`: the mIoU of each set over the steps (0..1;
//! blue `fabric3`, green `floors3`, red `floor-same`), with the training-free baseline of each set
//! as a thin horizontal line of the same colour when `real_baseline.csv` (`set,miou`, written by
//! `mosts train` before the first step) is in the run directory.

use std::io::Write;
use std::path::{Path, PathBuf};

use tiny_skia::{Color, Paint, PathBuilder, Pixmap, Stroke, Transform};

use super::trainer::TrainError;

/// CSV header.
pub const CSV_HEADER: &str = "step,samples,loss,lr,samples_per_s,val_miou,val_loss,data_s,backbone_s,head_fwd_s,head_bwd_s,optim_s";

/// One CSV row.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LogRow {
    /// Steps done.
    pub step: u64,
    /// Samples seen.
    pub samples: u64,
    /// Mean loss over the window.
    pub loss: f64,
    /// Learning rate of the last step.
    pub lr: f32,
    /// Throughput over the window.
    pub samples_per_s: f64,
    /// Validation mIoU, when validated.
    pub val_miou: Option<f64>,
    /// Validation loss, when validated.
    pub val_loss: Option<f64>,
    /// Seconds per step: data, backbone, head forward, head backward, optimiser.
    pub parts: [f64; 5],
}

impl LogRow {
    fn to_csv(self) -> String {
        let opt = |v: Option<f64>| v.map(|x| format!("{x:.5}")).unwrap_or_default();
        format!(
            "{},{},{:.5},{:.3e},{:.3},{},{},{:.4},{:.4},{:.4},{:.4},{:.4}",
            self.step,
            self.samples,
            self.loss,
            self.lr,
            self.samples_per_s,
            opt(self.val_miou),
            opt(self.val_loss),
            self.parts[0],
            self.parts[1],
            self.parts[2],
            self.parts[3],
            self.parts[4]
        )
    }

    fn parse(line: &str) -> Option<Self> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 12 {
            return None;
        }
        let opt = |s: &str| if s.is_empty() { None } else { s.parse().ok() };
        let mut parts = [0.0; 5];
        for (p, s) in parts.iter_mut().zip(&f[7..]) {
            *p = s.parse().ok()?;
        }
        Some(Self {
            step: f[0].parse().ok()?,
            samples: f[1].parse().ok()?,
            loss: f[2].parse().ok()?,
            lr: f[3].parse().ok()?,
            samples_per_s: f[4].parse().ok()?,
            val_miou: opt(f[5]),
            val_loss: opt(f[6]),
            parts,
        })
    }
}

/// The CSV log of a run directory (`train.csv`), rows kept in memory for the plot.
#[derive(Debug, Clone)]
pub struct CsvLog {
    path: PathBuf,
    /// Rows so far.
    pub rows: Vec<LogRow>,
}

impl CsvLog {
    /// Open `dir/train.csv`, keeping the rows up to `step` (a resumed run drops rows written after
    /// its checkpoint); a new file gets the header.
    pub fn open(dir: &Path, step: u64) -> Result<Self, TrainError> {
        let path = dir.join("train.csv");
        let rows: Vec<LogRow> = match std::fs::read_to_string(&path) {
            Ok(text) => text
                .lines()
                .skip(1)
                .filter_map(LogRow::parse)
                .filter(|r| r.step <= step)
                .collect(),
            Err(_) => Vec::new(),
        };
        let log = Self { path, rows };
        log.rewrite()?;
        Ok(log)
    }

    fn rewrite(&self) -> Result<(), TrainError> {
        write_csv(&self.path, CSV_HEADER, self.rows.iter().map(|r| r.to_csv()))
    }

    /// Append a row.
    pub fn push(&mut self, row: LogRow) -> Result<(), TrainError> {
        append_line(&self.path, &row.to_csv())?;
        self.rows.push(row);
        Ok(())
    }

    /// Draw `curves.png` next to the CSV.
    pub fn plot(&self) -> Result<PathBuf, TrainError> {
        let path = self.path.with_file_name("curves.png");
        let loss: Vec<(f64, f64)> = self.rows.iter().map(|r| (r.step as f64, r.loss)).collect();
        let miou: Vec<(f64, f64)> = self
            .rows
            .iter()
            .filter_map(|r| r.val_miou.map(|v| (r.step as f64, v)))
            .collect();
        let png = plot_png(&loss, &miou).ok_or_else(|| TrainError::Config {
            field: "plot",
            value: "curves.png".into(),
            expected: "a drawable size",
        })?;
        std::fs::write(&path, png).map_err(|source| TrainError::Io {
            path: path.clone(),
            source,
        })?;
        Ok(path)
    }
}

const W: u32 = 900;
const H: u32 = 360;
const MARGIN: f32 = 24.0;

fn panel(pix: &mut Pixmap, x0: f32, pts: &[(f64, f64)], y_range: Option<(f64, f64)>, color: Color) {
    let (w, h) = (W as f32 / 2.0 - 2.0 * MARGIN, H as f32 - 2.0 * MARGIN);
    let mut axis = PathBuilder::new();
    axis.move_to(x0 + MARGIN, MARGIN);
    axis.line_to(x0 + MARGIN, MARGIN + h);
    axis.line_to(x0 + MARGIN + w, MARGIN + h);
    let mut paint = Paint::default();
    paint.set_color(Color::from_rgba8(90, 90, 90, 255));
    if let Some(p) = axis.finish() {
        pix.stroke_path(&p, &paint, &Stroke::default(), Transform::identity(), None);
    }
    if pts.is_empty() {
        return;
    }
    let (xmin, xmax) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (ymin, ymax) = y_range.unwrap_or_else(|| {
        pts.iter()
            .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)))
    });
    let sx = |x: f64| x0 + MARGIN + (w as f64 * (x - xmin) / (xmax - xmin).max(1e-9)) as f32;
    let sy = |y: f64| MARGIN + h - (h as f64 * (y - ymin) / (ymax - ymin).max(1e-9)) as f32;
    let mut pb = PathBuilder::new();
    pb.move_to(sx(pts[0].0), sy(pts[0].1));
    for p in &pts[1..] {
        pb.line_to(sx(p.0), sy(p.1));
    }
    if pts.len() == 1 {
        pb.line_to(sx(pts[0].0) + 2.0, sy(pts[0].1));
    }
    paint.set_color(color);
    paint.anti_alias = true;
    let stroke = Stroke {
        width: 2.0,
        ..Stroke::default()
    };
    if let Some(p) = pb.finish() {
        pix.stroke_path(&p, &paint, &stroke, Transform::identity(), None);
    }
}

/// PNG bytes of the two panels (loss; validation mIoU on 0..1).
pub fn plot_png(loss: &[(f64, f64)], miou: &[(f64, f64)]) -> Option<Vec<u8>> {
    let mut pix = Pixmap::new(W, H)?;
    pix.fill(Color::WHITE);
    panel(
        &mut pix,
        0.0,
        loss,
        None,
        Color::from_rgba8(200, 40, 40, 255),
    );
    panel(
        &mut pix,
        W as f32 / 2.0,
        miou,
        Some((0.0, 1.0)),
        Color::from_rgba8(30, 90, 200, 255),
    );
    pix.encode_png().ok()
}

/// Write `header` and `lines` to `path` (replacing it).
fn write_csv(
    path: &Path,
    header: &str,
    lines: impl Iterator<Item = String>,
) -> Result<(), TrainError> {
    let mut text = format!("{header}\n");
    for l in lines {
        text.push_str(&l);
        text.push('\n');
    }
    std::fs::write(path, text).map_err(|source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Append one line to the file at `path`.
fn append_line(path: &Path, line: &str) -> Result<(), TrainError> {
    let io = |source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(io)?;
    writeln!(f, "{line}").map_err(io)
}

/// Header of `real_val.csv`.
pub const REAL_CSV_HEADER: &str = "step,samples,set,miou,loss,per_class";

/// One row of `real_val.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct RealRow {
    /// Steps done.
    pub step: u64,
    /// Samples seen.
    pub samples: u64,
    /// Name of the real set.
    pub set: String,
    /// Its mIoU (0..1).
    pub miou: f64,
    /// Its mean validation loss.
    pub loss: f64,
    /// `class=iou` pairs joined by `;`.
    pub per_class: String,
}

impl RealRow {
    fn to_csv(&self) -> String {
        format!(
            "{},{},{},{:.6},{:.6},{}",
            self.step, self.samples, self.set, self.miou, self.loss, self.per_class
        )
    }

    fn parse(line: &str) -> Option<Self> {
        let f: Vec<&str> = line.splitn(6, ',').collect();
        if f.len() != 6 {
            return None;
        }
        Some(Self {
            step: f[0].parse().ok()?,
            samples: f[1].parse().ok()?,
            set: f[2].to_string(),
            miou: f[3].parse().ok()?,
            loss: f[4].parse().ok()?,
            per_class: f[5].to_string(),
        })
    }
}

/// `real_val.csv` of a run directory and its plot.
#[derive(Debug)]
pub struct RealLog {
    path: PathBuf,
    /// Rows so far.
    pub rows: Vec<RealRow>,
}

/// Colours of the real sets in `real_curves.png`, by name.
const REAL_COLORS: [(&str, [u8; 3]); 3] = [
    ("fabric3", [30, 90, 200]),
    ("floors3", [30, 150, 60]),
    ("floor-same", [200, 40, 40]),
];

impl RealLog {
    /// Open `dir/real_val.csv`, keeping the rows up to `step`.
    pub fn open(dir: &Path, step: u64) -> Result<Self, TrainError> {
        let path = dir.join("real_val.csv");
        let rows = match std::fs::read_to_string(&path) {
            Ok(text) => text
                .lines()
                .skip(1)
                .filter_map(RealRow::parse)
                .filter(|r| r.step <= step)
                .collect(),
            Err(_) => Vec::new(),
        };
        write_csv(&path, REAL_CSV_HEADER, rows.iter().map(RealRow::to_csv))?;
        Ok(Self { path, rows })
    }

    /// Append a row.
    pub fn push(&mut self, row: RealRow) -> Result<(), TrainError> {
        append_line(&self.path, &row.to_csv())?;
        self.rows.push(row);
        Ok(())
    }

    /// Draw `real_curves.png` next to the CSV (baselines from `real_baseline.csv` when present).
    pub fn plot(&self) -> Result<PathBuf, TrainError> {
        let path = self.path.with_file_name("real_curves.png");
        let baselines = read_real_baseline(&self.path.with_file_name("real_baseline.csv"));
        let mut pix = Pixmap::new(W, H).ok_or_else(|| TrainError::Config {
            field: "plot",
            value: "real_curves.png".into(),
            expected: "a drawable size",
        })?;
        pix.fill(Color::WHITE);
        let (xmin, xmax) = self.rows.iter().fold((f64::MAX, f64::MIN), |(a, b), r| {
            (a.min(r.step as f64), b.max(r.step as f64))
        });
        let (w, h) = (W as f32 - 2.0 * MARGIN, H as f32 - 2.0 * MARGIN);
        let sx = |x: f64| MARGIN + (w as f64 * (x - xmin) / (xmax - xmin).max(1e-9)) as f32;
        let sy = |y: f64| MARGIN + h - (h as f64 * y.clamp(0.0, 1.0)) as f32;
        let mut paint = Paint {
            anti_alias: true,
            ..Paint::default()
        };
        let mut axis = PathBuilder::new();
        axis.move_to(MARGIN, MARGIN);
        axis.line_to(MARGIN, MARGIN + h);
        axis.line_to(MARGIN + w, MARGIN + h);
        paint.set_color(Color::from_rgba8(90, 90, 90, 255));
        if let Some(p) = axis.finish() {
            pix.stroke_path(&p, &paint, &Stroke::default(), Transform::identity(), None);
        }
        for (name, [r, g, b]) in REAL_COLORS {
            paint.set_color(Color::from_rgba8(r, g, b, 255));
            let pts: Vec<(f64, f64)> = self
                .rows
                .iter()
                .filter(|row| row.set == name)
                .map(|row| (row.step as f64, row.miou))
                .collect();
            if let Some(first) = pts.first() {
                let mut pb = PathBuilder::new();
                pb.move_to(sx(first.0), sy(first.1));
                for p in &pts[1..] {
                    pb.line_to(sx(p.0), sy(p.1));
                }
                if pts.len() == 1 {
                    pb.line_to(sx(first.0) + 2.0, sy(first.1));
                }
                if let Some(p) = pb.finish() {
                    let stroke = Stroke {
                        width: 2.0,
                        ..Stroke::default()
                    };
                    pix.stroke_path(&p, &paint, &stroke, Transform::identity(), None);
                }
            }
            if let Some((_, v)) = baselines.iter().find(|(s, _)| s == name) {
                let mut pb = PathBuilder::new();
                pb.move_to(MARGIN, sy(*v));
                pb.line_to(MARGIN + w, sy(*v));
                if let Some(p) = pb.finish() {
                    pix.stroke_path(&p, &paint, &Stroke::default(), Transform::identity(), None);
                }
            }
        }
        let png = pix.encode_png().map_err(|e| TrainError::Config {
            field: "plot",
            value: e.to_string(),
            expected: "an encodable PNG",
        })?;
        std::fs::write(&path, png).map_err(|source| TrainError::Io {
            path: path.clone(),
            source,
        })?;
        Ok(path)
    }
}

/// The progress line: `step 120/1000 loss 2.9100 lr 1.0e-3 12.3 samples/s ETA 5m10s`.
pub fn progress_line(step: u64, steps: u64, loss: f64, lr: f32, sps: f64, batch: usize) -> String {
    let left = steps.saturating_sub(step) as f64 * batch as f64 / sps.max(1e-9);
    let eta = left as u64;
    format!(
        "step {step}/{steps} loss {loss:.4} lr {lr:.1e} {sps:.1} samples/s ETA {}h{:02}m{:02}s",
        eta / 3600,
        eta / 60 % 60,
        eta % 60
    )
}

/// `(set, mIoU)` rows of a `real_baseline.csv` (`set,miou`); empty when the file is missing or
/// unreadable (rows that do not parse are skipped).
pub fn read_real_baseline(path: &Path) -> Vec<(String, f64)> {
    std::fs::read_to_string(path)
        .map(|t| {
            t.lines()
                .skip(1)
                .filter_map(|l| {
                    let (a, b) = l.split_once(',')?;
                    Some((a.to_string(), b.trim().parse().ok()?))
                })
                .collect()
        })
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trip_and_truncation_on_resume() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut log = CsvLog::open(dir.path(), 0).expect("open");
        for s in 1..=4u64 {
            let row = LogRow {
                step: s * 10,
                samples: s * 80,
                loss: 3.0 - s as f64 * 0.1,
                lr: 1e-3,
                samples_per_s: 10.0,
                val_miou: (s % 2 == 0).then_some(0.3),
                val_loss: None,
                parts: [0.1, 0.2, 0.3, 0.4, 0.05],
            };
            log.push(row).expect("push");
        }
        log.plot().expect("plot");
        let again = CsvLog::open(dir.path(), 25).expect("reopen");
        assert_eq!(again.rows.len(), 2);
        assert_eq!(again.rows[1].step, 20);
        assert_eq!(again.rows[1].val_miou, Some(0.3));
        assert!(dir.path().join("curves.png").exists());
    }

    #[test]
    fn real_log_round_trip_and_plot() {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(
            dir.path().join("real_baseline.csv"),
            "set,miou\nfabric3,0.4\n",
        )
        .unwrap();
        let mut log = RealLog::open(dir.path(), 0).expect("open");
        for s in 1..=3u64 {
            for set in ["fabric3", "floor-same"] {
                log.push(RealRow {
                    step: s * 100,
                    samples: s * 800,
                    set: set.into(),
                    miou: 0.3 + 0.05 * s as f64,
                    loss: 1.0,
                    per_class: "a=0.5;b=0.25".into(),
                })
                .expect("push");
            }
        }
        log.plot().expect("plot");
        let again = RealLog::open(dir.path(), 200).expect("reopen");
        assert_eq!(again.rows.len(), 4);
        assert_eq!(again.rows[3].per_class, "a=0.5;b=0.25");
        assert!(dir.path().join("real_curves.png").exists());
    }
}

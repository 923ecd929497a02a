//! The writing side of the replay format (see [`super`] for the layout): [`ReplayWriter`] and
//! [`record_synthetic`], which `mosts record --synthetic` runs.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use super::{
    fmt_err, frame_path, io_err, CameraToml, ExtrinsicsToml, IntrinsicsToml, FRAMES_HEADER,
    IMU_ACCEL_HEADER, IMU_HEADER, TRUTH_HEADER,
};
use crate::ingest::synthetic::{SyntheticCamera, SyntheticConfig, Truth};
use crate::ingest::{Frame, ImuKind, IngestError, Next};

/// Writes frames (and optionally truth) in the replay format.
pub struct ReplayWriter {
    dir: PathBuf,
    fps: f32,
    camera: Option<CameraToml>,
    frames_csv: BufWriter<File>,
    imu: ImuKind,
    imu_csv: Option<BufWriter<File>>,
    truth_csv: Option<BufWriter<File>>,
    last_imu_ns: Option<u64>,
    scratch: Vec<u8>,
    count: u64,
}

fn create_csv(path: &Path, header: &str) -> Result<BufWriter<File>, IngestError> {
    let mut w = BufWriter::new(File::create(path).map_err(io_err(path))?);
    writeln!(w, "{header}").map_err(io_err(path))?;
    Ok(w)
}

fn write_png(
    path: &Path,
    w: u32,
    h: u32,
    ct: png::ColorType,
    bd: png::BitDepth,
    data: &[u8],
) -> Result<(), IngestError> {
    let file = File::create(path).map_err(io_err(path))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), w, h);
    enc.set_color(ct);
    enc.set_depth(bd);
    enc.set_compression(png::Compression::Fast);
    let mut writer = enc
        .write_header()
        .map_err(|e| fmt_err(path, format!("PNG encoder: {e}")))?;
    writer
        .write_image_data(data)
        .map_err(|e| fmt_err(path, format!("PNG encoder: {e}")))?;
    writer
        .finish()
        .map_err(|e| fmt_err(path, format!("PNG encoder: {e}")))
}

/// camera.toml text, with floats in their shortest round-trip form (toml would widen f32 to f64).
fn camera_toml_text(c: &CameraToml) -> String {
    let mut t = String::from(
        "# mosts replay recording: depth intrinsics (pixels), depth scale, nominal fps\n",
    );
    let k = |t: &mut String, k: &IntrinsicsToml| {
        t.push_str(&format!(
            "width = {}\nheight = {}\nfx = {:?}\nfy = {:?}\ncx = {:?}\ncy = {:?}\n",
            k.width, k.height, k.fx, k.fy, k.cx, k.cy
        ));
    };
    let depth = IntrinsicsToml {
        width: c.width,
        height: c.height,
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
    };
    k(&mut t, &depth);
    t.push_str(&format!(
        "depth_scale_m = {:?}\nfps = {:?}\n",
        c.depth_scale_m, c.fps
    ));
    if let Some(color) = &c.color {
        t.push_str(
            "\n# Colour intrinsics (the colour image differs from the depth image).\n[color]\n",
        );
        k(&mut t, color);
    }
    if let Some(e) = &c.color_from_depth {
        t.push_str(&format!(
            "\n# p_color = rotation * p_depth + translation_m (rotation row-major).\n[color_from_depth]\n\
             rotation = {:?}\ntranslation_m = {:?}\n",
            e.rotation, e.translation_m
        ));
    }
    t
}

impl ReplayWriter {
    /// Create a recording in `dir` (created if needed; an existing recording there is not
    /// overwritten). `fps` is the nominal rate written to camera.toml; `with_truth` adds truth.csv
    /// and the truth/ folder.
    pub fn create(dir: &Path, fps: f32, with_truth: bool) -> Result<Self, IngestError> {
        Self::create_with_imu(dir, fps, with_truth, ImuKind::AccelGyro)
    }

    /// [`Self::create`] for an IMU with the channels `imu`: `AccelOnly` writes imu.csv without
    /// gyroscope columns, `None` writes no imu.csv (frames must then carry no samples).
    pub fn create_with_imu(
        dir: &Path,
        fps: f32,
        with_truth: bool,
        imu: ImuKind,
    ) -> Result<Self, IngestError> {
        let cam = dir.join("camera.toml");
        if cam.exists() {
            return Err(fmt_err(
                &cam,
                "a recording already exists here; refusing to overwrite it",
            ));
        }
        let mut subs = vec!["color", "depth"];
        if with_truth {
            subs.push("truth");
        }
        for sub in subs {
            let p = dir.join(sub);
            std::fs::create_dir_all(&p).map_err(io_err(&p))?;
        }
        Ok(Self {
            frames_csv: create_csv(&dir.join("frames.csv"), FRAMES_HEADER)?,
            imu_csv: match imu {
                ImuKind::AccelGyro => Some(create_csv(&dir.join("imu.csv"), IMU_HEADER)?),
                ImuKind::AccelOnly => Some(create_csv(&dir.join("imu.csv"), IMU_ACCEL_HEADER)?),
                ImuKind::Absent => None,
            },
            imu,
            truth_csv: if with_truth {
                Some(create_csv(&dir.join("truth.csv"), TRUTH_HEADER)?)
            } else {
                None
            },
            dir: dir.to_path_buf(),
            fps,
            camera: None,
            last_imu_ns: None,
            scratch: Vec::new(),
            count: 0,
        })
    }

    /// Frames written so far.
    pub fn frames_written(&self) -> u64 {
        self.count
    }

    /// Append one frame (camera.toml is written with the first; later frames must match it).
    pub fn write_frame(&mut self, frame: &Frame) -> Result<(), IngestError> {
        frame.validate()?;
        let cam = CameraToml {
            width: frame.intrinsics.width,
            height: frame.intrinsics.height,
            fx: frame.intrinsics.fx,
            fy: frame.intrinsics.fy,
            cx: frame.intrinsics.cx,
            cy: frame.intrinsics.cy,
            depth_scale_m: frame.depth.scale_m,
            fps: self.fps,
            color: (frame.color_intrinsics != frame.intrinsics)
                .then(|| frame.color_intrinsics.into()),
            color_from_depth: (!frame.color_from_depth.is_identity()).then(|| ExtrinsicsToml {
                rotation: frame.color_from_depth.rotation.transpose().to_cols_array(),
                translation_m: frame.color_from_depth.translation_m.to_array(),
            }),
        };
        let cam_path = self.dir.join("camera.toml");
        match &self.camera {
            None => {
                let text = camera_toml_text(&cam);
                std::fs::write(&cam_path, text).map_err(io_err(&cam_path))?;
                self.camera = Some(cam);
            }
            Some(c) if *c != cam => {
                return Err(fmt_err(
                    &cam_path,
                    format!(
                        "frame {} has other camera parameters than the first frame",
                        frame.seq
                    ),
                ));
            }
            Some(_) => {}
        }
        let color_path = frame_path(&self.dir, "color", frame.seq);
        write_png(
            &color_path,
            frame.color.width,
            frame.color.height,
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &frame.color.data,
        )?;
        self.scratch.clear();
        self.scratch
            .extend(frame.depth.data.iter().flat_map(|d| d.to_be_bytes()));
        let depth_path = frame_path(&self.dir, "depth", frame.seq);
        write_png(
            &depth_path,
            frame.depth.width,
            frame.depth.height,
            png::ColorType::Grayscale,
            png::BitDepth::Sixteen,
            &self.scratch,
        )?;
        let ip = self.dir.join("imu.csv");
        let Some(imu_csv) = self.imu_csv.as_mut() else {
            if !frame.imu.is_empty() {
                return Err(fmt_err(
                    &ip,
                    format!(
                        "frame {} carries IMU samples but the recording has no IMU",
                        frame.seq
                    ),
                ));
            }
            return self.write_frame_row(frame);
        };
        for s in &frame.imu {
            if self.last_imu_ns.is_some_and(|l| l >= s.stamp_ns) {
                continue; // already written with an earlier frame
            }
            let (a, g) = (s.accel_mps2, s.gyro_radps);
            if self.imu == ImuKind::AccelOnly {
                writeln!(imu_csv, "{},{},{},{}", s.stamp_ns, a.x, a.y, a.z)
            } else {
                writeln!(
                    imu_csv,
                    "{},{},{},{},{},{},{}",
                    s.stamp_ns, a.x, a.y, a.z, g.x, g.y, g.z
                )
            }
            .map_err(io_err(&ip))?;
            self.last_imu_ns = Some(s.stamp_ns);
        }
        self.write_frame_row(frame)
    }

    fn write_frame_row(&mut self, frame: &Frame) -> Result<(), IngestError> {
        let fp = self.dir.join("frames.csv");
        writeln!(self.frames_csv, "{},{}", frame.seq, frame.capture_ns).map_err(io_err(&fp))?;
        self.count += 1;
        Ok(())
    }

    /// Append the truth of a frame written with [`Self::write_frame`].
    pub fn write_truth(&mut self, truth: &Truth) -> Result<(), IngestError> {
        let tp = self.dir.join("truth.csv");
        let Some(csv) = self.truth_csv.as_mut() else {
            return Err(fmt_err(&tp, "this recording was created without truth"));
        };
        let n = truth.floor_normal;
        writeln!(
            csv,
            "{},{},{},{},{},{},{},{}",
            truth.seq,
            n.x,
            n.y,
            n.z,
            truth.floor_d_m,
            truth.pitch_rad,
            truth.roll_rad,
            truth.height_m
        )
        .map_err(io_err(&tp))?;
        let path = frame_path(&self.dir, "truth", truth.seq);
        write_png(
            &path,
            truth.width,
            truth.height,
            png::ColorType::Grayscale,
            png::BitDepth::Eight,
            &truth.labels,
        )
    }

    /// Flush the CSV files.
    pub fn finish(mut self) -> Result<(), IngestError> {
        let fp = self.dir.join("frames.csv");
        self.frames_csv.flush().map_err(io_err(&fp))?;
        if let Some(w) = self.imu_csv.as_mut() {
            let ip = self.dir.join("imu.csv");
            w.flush().map_err(io_err(&ip))?;
        }
        if let Some(t) = self.truth_csv.as_mut() {
            let tp = self.dir.join("truth.csv");
            t.flush().map_err(io_err(&tp))?;
        }
        Ok(())
    }
}

/// Render `cfg.frames` frames of the synthetic camera (as fast as possible) into a new recording
/// in `out`, with truth. Returns the number of frames written.
pub fn record_synthetic(cfg: &SyntheticConfig, out: &Path) -> Result<u64, IngestError> {
    if cfg.frames == 0 {
        return Err(crate::config::ConfigError::OutOfRange {
            field: "synthetic.frames".into(),
            value: "0".into(),
            expected: "at least 1 frame to record".into(),
        }
        .into());
    }
    let cfg = SyntheticConfig {
        paced: false,
        ..cfg.clone()
    };
    let mut cam = SyntheticCamera::new(&cfg)?;
    let mut writer = ReplayWriter::create(out, cfg.fps, true)?;
    let (mut frame, mut truth) = (Frame::default(), Truth::default());
    while cam.render_into(&mut frame, &mut truth)? == Next::Frame {
        writer.write_frame(&frame)?;
        writer.write_truth(&truth)?;
    }
    let n = writer.frames_written();
    writer.finish()?;
    Ok(n)
}

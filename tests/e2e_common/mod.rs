//! Helpers of the end-to-end tests: a unique prefix and root per test (cleaned up on drop), a
//! random model file and a reference image for the `mosts` child process, the child itself with
//! its log lines captured, and the test's own sequential reference computation of every map (the
//! same library calls the pipeline's threads make, in order, on the same frames).
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mosts::cloud::{GroundOutput, GroundStage};
use mosts::config::Config;
use mosts::ingest::Frame;
use mosts::nn::checkpoint::write_f32_safetensors;
use mosts::nn::model::expected_tensors;
use mosts::nn::weights::ModelMeta;
use mosts::nn::Engine;
use mosts::pipeline::birdseye::BirdsEye;
use mosts::pipeline::failsafe::{FailSafe, Verdict};
use mosts::pipeline::fusion::{
    fuse_geometry_only, quantize_probabilities, GroundCounts, ProbUpsampler,
};
use mosts::pipeline::stages::cache_reference;
use mosts::pipeline::StartReference;
use mosts::publish::PublishConfig;
use mosts::util::rng::Rng;

/// Bounds waiting only; nothing is timed.
pub const DEADLINE: Duration = Duration::from_secs(120);

/// A test's scratch directory, prefix and root.
pub struct Env {
    pub dir: tempfile::TempDir,
    pub cfg: Config,
    pub config_path: PathBuf,
    pub model: PathBuf,
    pub reference: PathBuf,
}

impl Env {
    /// Config for `mosts run --source shm`: lossless, status with every frame, deep subscriber
    /// queues (a subscriber that keeps up loses nothing), 640x480 frames.
    pub fn new(test: &str) -> Self {
        let pid = std::process::id();
        let dir = tempfile::tempdir().expect("tempdir");
        let mut cfg = Config {
            publish: PublishConfig::with_prefix_and_root(
                &format!("e{pid}-{test}/"),
                &format!("/tmp/mosts-test-{pid}-{test}"),
            ),
            ..Config::default()
        };
        for q in [
            &mut cfg.publish.traversability_image,
            &mut cfg.publish.traversability_grid,
            &mut cfg.publish.obstacle_grid,
            &mut cfg.publish.ground_plane,
            &mut cfg.publish.status,
        ] {
            q.buffer_size = 32;
        }
        cfg.publish.camera.buffer_size = 4;
        cfg.pipeline.lossless = true;
        cfg.pipeline.status_interval_ms = 0;
        cfg.synthetic.width = 640;
        cfg.synthetic.paced = false;
        let model = dir.path().join("model.safetensors");
        write_random_model(&model, 21);
        let reference = dir.path().join("reference.png");
        texture(48, 48, 1).save(&reference).expect("reference png");
        let config_path = dir.path().join("mosts.toml");
        std::fs::write(&config_path, toml::to_string(&cfg).expect("toml")).expect("config");
        Self {
            dir,
            cfg,
            config_path,
            model,
            reference,
        }
    }

    /// Start `mosts run --source shm` and wait until its camera input exists.
    pub fn spawn_run(&self) -> Service {
        let mut child = Command::new(env!("CARGO_BIN_EXE_mosts"))
            .arg("run")
            .arg("--config")
            .arg(&self.config_path)
            .args(["--source", "shm", "--model"])
            .arg(&self.model)
            .arg("--reference")
            .arg(&self.reference)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn mosts run");
        let log = Arc::new(Mutex::new(Vec::<String>::new()));
        let (tx, rx) = mpsc::channel();
        let stderr = child.stderr.take().expect("piped");
        {
            let log = log.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                    if line.contains("msg=\"source shm:") {
                        let _ = tx.send(());
                    }
                    log.lock().expect("log").push(line);
                }
            });
        }
        let s = Service { child, log };
        if rx.recv_timeout(DEADLINE).is_err() {
            panic!("mosts run never opened its camera input:\n{}", s.log());
        }
        s
    }
}

impl Drop for Env {
    fn drop(&mut self) {
        drop(mosts::publish::services::create_node::<
            mosts::publish::services::Ipc,
        >(&self.cfg.publish, "cleanup"));
        let _ = std::fs::remove_dir_all(&self.cfg.publish.root_path);
    }
}

/// A `mosts run` child; SIGKILLed and reaped on drop.
pub struct Service {
    pub child: Child,
    log: Arc<Mutex<Vec<String>>>,
}

impl Service {
    /// Everything it logged so far.
    pub fn log(&self) -> String {
        self.log.lock().map(|l| l.join("\n")).unwrap_or_default()
    }

    /// SIGKILL and reap.
    pub fn sigkill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// SIGTERM, then wait for the exit status.
    pub fn sigterm_and_wait(&mut self) -> std::process::ExitStatus {
        let pid = self.child.id().to_string();
        let ok = Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .expect("kill");
        assert!(ok.success());
        let start = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().expect("wait") {
                return s;
            }
            assert!(
                start.elapsed() < DEADLINE,
                "no exit after SIGTERM:\n{}",
                self.log()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        self.sigkill();
    }
}

/// A seeded random MOSTS model (MobileNetV3-Large at 256) written as safetensors.
pub fn write_random_model(path: &Path, seed: u64) {
    write_model_with(path, seed, |_, _| {});
}

/// A random model whose output is the constant `sigmoid(logit)` at every pixel, whatever the
/// query and reference (the output 1x1 conv's weights zero, its bias `logit`): a network that
/// vetoes everything (`logit` very negative) or accepts everything (very positive).
pub fn write_constant_model(path: &Path, seed: u64, logit: f32) {
    write_model_with(path, seed, |name, data| match name {
        "decode4.3.weight" => data.fill(0.0),
        "decode4.3.bias" => data.fill(logit),
        _ => {}
    });
}

/// A seeded random model, each tensor passed through `edit(name, data)` before it is written.
pub fn write_model_with(path: &Path, seed: u64, mut edit: impl FnMut(&str, &mut [f32])) {
    let meta = ModelMeta::default();
    let mut rng = Rng::new(seed);
    let tensors: Vec<(String, Vec<usize>, Vec<f32>)> = expected_tensors(&meta)
        .into_iter()
        .map(|(name, shape)| {
            let count: usize = shape.iter().product();
            let fan_in: usize = shape.iter().skip(1).product::<usize>().max(1);
            let mut data: Vec<f32> = (0..count)
                .map(|_| {
                    if name.ends_with("running_var") {
                        rng.range_f32(0.5, 2.0)
                    } else if shape.len() == 1 {
                        if name.ends_with("weight") {
                            1.0 + 0.25 * rng.normal()
                        } else {
                            0.1 * rng.normal()
                        }
                    } else {
                        rng.normal() * (1.5 / fan_in as f32).sqrt()
                    }
                })
                .collect();
            edit(&name, &mut data);
            (name, shape, data)
        })
        .collect();
    write_f32_safetensors(
        path,
        tensors
            .iter()
            .map(|(n, s, d)| (n.as_str(), s.as_slice(), d.as_slice())),
        &BTreeMap::new(),
    )
    .expect("write model");
}

/// A small seeded texture.
pub fn texture(w: u32, h: u32, seed: u64) -> image::RgbImage {
    let mut rng = Rng::new(seed);
    image::RgbImage::from_fn(w, h, |x, y| {
        let n = (rng.range_f32(0.0, 40.0)) as u8;
        image::Rgb([
            (x * 5 % 200) as u8 + n,
            (y * 3 % 150) as u8 + n,
            (seed as u8).wrapping_mul(60) + n / 2,
        ])
    })
}

/// The maps one frame produces.
#[derive(Debug, Clone, PartialEq)]
pub struct Maps {
    pub classes: Vec<u8>,
    pub prob: Vec<u8>,
    pub trav_grid: Vec<i8>,
    pub obstacle_grid: Vec<i8>,
}

/// The test's own sequential pipeline: ground stage, network, fusion (with the fail-safe),
/// bird's-eye grid.
pub struct Expected {
    stage: GroundStage,
    out: GroundOutput,
    engine: Engine,
    input: Vec<f32>,
    up: ProbUpsampler,
    fail_safe: FailSafe,
    be: BirdsEye,
    threshold: f32,
    pub reference_id: u64,
    /// The fail-safe's verdict on the last frame (default when the network did not run).
    pub verdict: Verdict,
    /// The counts it was made from.
    pub counts: GroundCounts,
    /// The geometry-only classes of the last frame (what a fallback publishes).
    pub geometry: Vec<u8>,
}

impl Expected {
    pub fn new(env: &Env) -> Self {
        let cfg = &env.cfg;
        let k = cfg.synthetic.intrinsics();
        let mut engine =
            Engine::load_with(&env.model, &cfg.network.engine_options()).expect("engine");
        let r = StartReference {
            id: 0,
            images: vec![image::open(&env.reference).expect("png").to_rgb8()],
        };
        cache_reference(&mut engine, &r).expect("reference");
        let n = engine.input_size();
        let threshold = cfg.network.threshold_for(engine.meta()).0;
        Self {
            stage: GroundStage::new(cfg.ground.clone(), cfg.attitude.clone(), k).expect("stage"),
            out: GroundOutput::new(&cfg.ground, &k),
            input: vec![0.0; n * n * 3],
            up: ProbUpsampler::new(k.width, k.height, n as u32),
            fail_safe: FailSafe::new(&cfg.network.fail_safe, k.width, k.height),
            be: BirdsEye::new(&k, &cfg.ground.grid),
            engine,
            threshold,
            reference_id: 0,
            verdict: Verdict::default(),
            counts: GroundCounts::default(),
            geometry: Vec::new(),
        }
    }

    /// Switch the reference (as the service does when a planner sends one).
    pub fn set_reference(&mut self, id: u64, img: &image::RgbImage) {
        let r = StartReference {
            id,
            images: vec![img.clone()],
        };
        cache_reference(&mut self.engine, &r).expect("reference");
        self.reference_id = id;
    }

    /// The maps of the next frame.
    pub fn process(&mut self, f: &Frame) -> Maps {
        self.stage.process(f, &mut self.out).expect("ground");
        let o = &self.out;
        let n = o.labels.len();
        let mut classes = vec![0u8; n];
        let mut prob = Vec::new();
        self.verdict = Verdict::default();
        self.counts = GroundCounts::default();
        self.geometry.resize(n, 0);
        fuse_geometry_only(&o.labels, &mut self.geometry);
        if o.plane.is_some() {
            let m = &o.masked_net;
            self.engine
                .prepare_rgb8(
                    &m.data,
                    m.width as usize,
                    m.height as usize,
                    &mut self.input,
                )
                .expect("prepare");
            let p = self.engine.forward_query(&self.input).expect("forward");
            (self.verdict, self.counts) =
                self.fail_safe
                    .fuse(&mut self.up, &o.labels, p, self.threshold, &mut classes);
            prob = vec![0u8; p.len()];
            quantize_probabilities(p, &mut prob);
        } else {
            fuse_geometry_only(&o.labels, &mut classes);
        }
        let mut trav_grid = vec![0i8; self.be.cells()];
        self.be.project(
            &classes,
            &f.depth.data,
            f.depth.scale_m,
            o.plane.as_ref(),
            &mut trav_grid,
        );
        Maps {
            classes,
            prob,
            trav_grid,
            obstacle_grid: o.grid.data.clone(),
        }
    }
}

//! Command-line interface: one file per subcommand, each with an `Args` (clap) and a `run`.

pub mod baseline_residual;
pub mod bench;
pub mod c_header;
pub mod collage;
pub mod config_cmd;
pub mod convert;
pub mod demo;
pub mod eval_das;
pub mod eval_real;
pub mod eval_textures;
pub mod fake_publisher;
pub mod ground;
pub mod import;
pub mod logging;
pub mod make_das;
pub mod quantize;
pub mod record;
pub mod reference;
pub mod run;
pub mod segment;
pub mod soup;
pub mod threshold;
pub mod train;

use clap::{Parser, Subcommand};

/// Drivable-area perception for indoor robots: RGB-D ground plane + MOSTS texture segmentation,
/// published to planners over iceoryx2 shared memory.
#[derive(Debug, Parser)]
#[command(name = "mosts", version = mosts::service::VERSION, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the service: source -> ground plane -> network -> iceoryx2, until SIGINT / SIGTERM.
    Run(run::Args),
    /// Run the embedded default pipeline for N frames: summary table and overlay / grid PNGs.
    Demo(demo::Args),
    /// Print the documented default configuration, or check a configuration file.
    Config(config_cmd::Args),
    /// Convert a PyTorch checkpoint (zip or legacy .pth) to safetensors, without Python.
    Convert(convert::Args),
    /// Run the ground-plane stage on one RGB-D frame: plane, ground mask, masked image, grid.
    Ground(Box<ground::Args>),
    /// Record frames (today: the synthetic camera, with ground truth) in the replay format.
    Record(record::Args),
    /// Import a TUM RGB-D sequence or a folder of colour / depth pairs into the replay format.
    Import(import::Args),
    /// Write Perlin, Voronoi or mixed training collages (query, reference, label PNGs) from a texture folder.
    Collage(collage::Args),
    /// Print the generated C header of the shared-memory payloads, or write it to a file.
    CHeader(c_header::Args),
    /// Publish synthetic maps with known content on every service (for planners and tests).
    #[command(hide = true)]
    FakePublisher(fake_publisher::Args),
    /// Segment a query image against a reference texture image with a MOSTS model.
    Segment(segment::Args),
    /// Time the network: Siamese, cached query-only and backbone-only forwards.
    Bench(bench::Args),
    /// Texture mIoU on held-out classes by the authors' DTD protocol (a model or the baseline).
    EvalTextures(Box<eval_textures::Args>),
    /// Texture mIoU on the real held-out photo sets (fabric classes, floor photos) no training sees.
    EvalReal(Box<eval_real::Args>),
    /// Drivable-area mIoU over (masked query, reference, label) triples, ISOD-style.
    EvalDas(eval_das::Args),
    /// Write a drivable-area evaluation folder from the synthetic camera and the ground stage.
    MakeDas(make_das::Args),
    /// Render a reference floor image (the synthetic room's floor, as the embedded default is made).
    Reference(reference::Args),
    /// Train the MOSTS head on a frozen backbone from a texture folder (CPU).
    Train(Box<train::Args>),
    /// Print or set the operating threshold stored in a model file's metadata.
    Threshold(threshold::Args),
    /// Print or set a model's baseline residual: the training-free baseline's similarity map
    /// added to the network's logits with this scale (metadata only).
    BaselineResidual(baseline_residual::Args),
    /// Average several model files of one architecture (a weight average, "model soup").
    Soup(soup::Args),
    /// Calibrate a model for int8 on real photos (input ranges in its metadata; tensors kept).
    Quantize(quantize::Args),
}

/// Parse the command line and run the chosen subcommand.
pub fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Config(a) => config_cmd::run(a),
        Command::Convert(a) => convert::run(a),
        Command::Ground(a) => ground::run(*a),
        Command::Record(a) => record::run(a),
        Command::Import(a) => import::run(a),
        Command::Collage(a) => collage::run(a),
        Command::CHeader(a) => c_header::run(a),
        Command::FakePublisher(a) => fake_publisher::run(a),
        Command::Segment(a) => segment::run(a),
        Command::Bench(a) => bench::run(a),
        Command::EvalTextures(a) => eval_textures::run(*a),
        Command::EvalReal(a) => eval_real::run(*a),
        Command::EvalDas(a) => eval_das::run(a),
        Command::MakeDas(a) => make_das::run(a),
        Command::Run(a) => run::run(a),
        Command::Demo(a) => demo::run(a),
        Command::Reference(a) => reference::run(a),
        Command::Train(a) => train::run(*a),
        Command::Threshold(a) => threshold::run(a),
        Command::BaselineResidual(a) => baseline_residual::run(a),
        Command::Soup(a) => soup::run(a),
        Command::Quantize(a) => quantize::run(a),
    }
}

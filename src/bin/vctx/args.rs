//! The command line's arguments (clap derive): every option has help, enumerated options are
//! `ValueEnum`s (a bad value is clap's usage error, exit status 2, listing the values).

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use vctx::config::{ClusterBorder, Grid, Mode, Precision, Update};
use vctx::Backend;

#[derive(Parser)]
#[command(
    name = "vctx",
    version,
    about = "Visual context classification from camera frames",
    long_about = "Visual context classification from camera frames: band-pass pyramids, \
autocorrelation features and a linear Bayesian classifier that learns on-line. \
`vctx demo` runs the main job on bundled images; `vctx <command> --help` explains each command.",
    after_help = "A path of `-` reads standard input (lists, manifests, one image) or writes standard output."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
    #[command(flatten)]
    pub input: InputFlags,
}

/// The limits of every image read (`[input]`), from the command line: they win over
/// `--config`'s.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct InputFlags {
    /// Most pixels of an image (or bench frame) read, checked before decoding (default:
    /// `[input] max_pixels` of --config, 4096x4096).
    #[arg(long, global = true, value_name = "N")]
    pub max_pixels: Option<u64>,
    /// Largest image file read, in bytes (default: `[input] max_image_bytes`, 64 MiB).
    #[arg(long, global = true, value_name = "BYTES")]
    pub max_image_bytes: Option<u64>,
    /// Decode truncated images (the missing part comes out gray) instead of refusing them.
    #[arg(long, global = true)]
    pub lenient: bool,
}

impl InputFlags {
    /// `input` with these overrides.
    pub fn apply(&self, mut input: vctx::config::InputConfig) -> vctx::config::InputConfig {
        if let Some(n) = self.max_pixels {
            input.max_pixels = n;
        }
        if let Some(n) = self.max_image_bytes {
            input.max_image_bytes = n;
        }
        input.lenient |= self.lenient;
        input
    }
}

/// Options shared by commands that read a configuration.
#[derive(clap::Args, Clone)]
pub struct ConfigArg {
    /// Configuration: a .toml file, a legacy .cfg file, or `-` (TOML on stdin).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

#[derive(Subcommand)]
pub enum Command {
    /// Print the mask table: index, order, displacements (dy,dx).
    Masks {
        /// Displacement window.
        #[arg(long, value_enum, default_value_t = Grid::G3x3)]
        grid: Grid,
    },
    /// Write feature vectors of images as CSV (header path,f0,f1,...).
    Features {
        #[command(flatten)]
        config: ConfigArg,
        /// Feature engine.
        #[arg(long, value_enum, default_value_t = Backend::Cpu)]
        backend: Backend,
        /// The right image of a stereo pair; once per left image, in the same order.
        #[arg(long, value_name = "IMAGE", num_args = 1, action = clap::ArgAction::Append)]
        right: Vec<PathBuf>,
        /// The CPU engine's arithmetic (default: the configuration's `[features] precision`).
        #[arg(long, value_enum)]
        precision: Option<Precision>,
        /// A file with one image path per line, read after IMAGES (`-`: stdin).
        #[arg(long, value_name = "FILE")]
        list: Option<PathBuf>,
        /// Output CSV file, written when complete (default or `-`: stdout).
        #[arg(long, short = 'o', value_name = "FILE")]
        output: Option<PathBuf>,
        /// Worker threads (0: one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Images (left images of stereo pairs); `-` reads one image from stdin.
        images: Vec<PathBuf>,
    },
    /// Train a model on labelled images (creates it, or continues training an existing one).
    Train {
        #[command(flatten)]
        config: ConfigArg,
        /// Labelled images: a manifest CSV (columns path,label) or a folder DIR/<label>/<images>.
        #[arg(long, value_name = "MANIFEST|DIR")]
        labels: PathBuf,
        /// The model file, created if missing (an existing one is trained further).
        #[arg(long, value_name = "FILE")]
        model: PathBuf,
        /// Start a new model even when the model file exists (it is replaced once the new one
        /// is trained).
        #[arg(long)]
        new: bool,
        /// Band-shift training: k extra samples per image from bands shifted by 1..k half-octaves
        /// (default: the configuration's classifier.scale_shifts).
        #[arg(long, value_name = "K")]
        scale_shifts: Option<u32>,
        /// Fail on hidden files and non-images in class folders instead of skipping them.
        #[arg(long)]
        strict: bool,
        /// Worker threads (0: one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// Classify images with a model: CSV path,class,distance,posterior,d_<class>...
    Classify {
        /// The model file.
        #[arg(long, value_name = "FILE")]
        model: PathBuf,
        /// A configuration whose [novelty], [stabilize] and [input] sections replace the
        /// model's for this run (try a calibration without retraining); its [features] and
        /// [classifier] do not apply (the model's training fixed them).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// The distance classes are told apart by (default: the model's classifier.mode).
        /// (Named --distance, not --mode: one letter from --model, clap offered it for a
        /// mistyped --model.)
        #[arg(long = "distance", value_enum, value_name = "MODE")]
        mode: Option<Mode>,
        /// Apply the novelty test: a frame of no known class gets class `unknown`
        /// (adds columns novelty, threshold).
        #[arg(long)]
        reject: bool,
        /// The novelty test's false-alarm rate (default: the model's novelty.false_alarm).
        #[arg(long, value_name = "RATE", requires = "reject")]
        false_alarm: Option<f64>,
        /// Treat the images as a frame stream: add a stable_class column (SPEC §6).
        #[arg(long)]
        stream: bool,
        /// Low-pass gain 0 < beta <= 1 of the stream filter (default: the model's [stabilize]).
        #[arg(long, requires = "stream")]
        beta: Option<f64>,
        /// The CPU engine's arithmetic (default: the precision the model was trained with; the
        /// other one is allowed, its features agree within SPEC §3's tolerance, and said on
        /// stderr).
        #[arg(long, value_enum)]
        precision: Option<Precision>,
        /// A file with one image path per line, read after IMAGES (`-`: stdin).
        #[arg(long, value_name = "FILE")]
        list: Option<PathBuf>,
        /// Output CSV file, written when complete (default or `-`: stdout).
        #[arg(long, short = 'o', value_name = "FILE")]
        output: Option<PathBuf>,
        /// Worker threads (0: one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Images; `-` reads one image from stdin.
        images: Vec<PathBuf>,
    },
    /// On-line unsupervised learning: each image joins a class or (with others) founds one.
    Cluster {
        /// The model file (created when missing; saved at the end).
        #[arg(long, value_name = "FILE")]
        model: PathBuf,
        /// Configuration: [cluster], [novelty], [stabilize], [input] and [files] apply; a new
        /// model takes its [features] and [classifier] too (an existing model's must agree).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// The border that founds classes (default: the configuration's [cluster] border).
        #[arg(long, value_enum)]
        border: Option<ClusterBorder>,
        /// Which classes assigned images train (default: the configuration's [cluster] update).
        #[arg(long, value_enum)]
        update: Option<Update>,
        /// Train the N images after each new class into it.
        #[arg(long, default_value_t = 0, value_name = "N")]
        extra: usize,
        /// With --border novelty: consecutive novel frames that found a class.
        #[arg(long, value_name = "N")]
        persist: Option<u32>,
        /// With --border novelty: the novelty test's false-alarm rate.
        #[arg(long, value_name = "RATE")]
        false_alarm: Option<f64>,
        /// A file with one image path per line, read after IMAGES (`-`: stdin).
        #[arg(long, value_name = "FILE")]
        list: Option<PathBuf>,
        /// Output CSV file, written when complete (default or `-`: stdout).
        #[arg(long, short = 'o', value_name = "FILE")]
        output: Option<PathBuf>,
        /// Worker threads (0: one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Images, in stream order.
        images: Vec<PathBuf>,
    },
    /// The recognition service: JSON-lines requests on stdin (or a socket), one response each.
    Serve {
        /// The model file (default: the configuration's use_classifier). It must exist unless
        /// --create is given.
        #[arg(long, value_name = "FILE")]
        model: Option<PathBuf>,
        /// Start a new, empty model when the model file does not exist (without it, a missing
        /// file is an error: a misspelled path must not leave a robot running on nothing).
        #[arg(long)]
        create: bool,
        #[command(flatten)]
        config: ConfigArg,
        /// Listen on a Unix socket instead of stdin/stdout.
        #[arg(long, value_name = "PATH", conflicts_with = "listen")]
        socket: Option<PathBuf>,
        /// Listen on TCP, e.g. 127.0.0.1:7878.
        #[arg(long, value_name = "ADDR")]
        listen: Option<String>,
        /// Image paths in requests resolve inside this folder (default: [service] root).
        #[arg(long, value_name = "DIR")]
        root: Option<PathBuf>,
        /// Without a root, read any path a client names (as the user running vctx).
        #[arg(long, conflicts_with = "root")]
        allow_any_path: bool,
        /// Extraction workers (0: one per two cores; default: [service] workers).
        #[arg(long, value_name = "N")]
        workers: Option<u32>,
        /// Most connections at once (default: [service] max_connections).
        #[arg(long, value_name = "N")]
        max_connections: Option<u32>,
        /// Seconds of silence before a connection is closed (default: [service] idle_timeout).
        #[arg(long, value_name = "SECONDS", value_parser = parse_seconds)]
        idle_timeout: Option<f64>,
        /// Seconds a request may take to arrive once its first byte has (default: [service]
        /// request_timeout).
        #[arg(long, value_name = "SECONDS", value_parser = parse_seconds)]
        request_timeout: Option<f64>,
    },
    /// A ROS 2 node: subscribes to a camera's sensor_msgs/msg/Image topic and publishes each
    /// frame's context on ~/context (vision_msgs/msg/Classification, the image's header) and
    /// ~/context_json (the service's JSON answer); ~/train, ~/train_new, ~/save and ~/stats
    /// control it. Pure Rust (no ROS install); needs a vctx built with `--features ros2`. The
    /// model is saved on SIGINT/SIGTERM if it changed.
    Ros2 {
        /// The model file (default: the configuration's use_classifier).
        #[arg(long, value_name = "FILE")]
        model: Option<PathBuf>,
        /// Start a new, empty model when the model file does not exist.
        #[arg(long)]
        create: bool,
        /// Configuration: its [ros2] section, and keys over the model's settings as for serve.
        #[command(flatten)]
        config: ConfigArg,
        /// The image topic (default: [ros2] image_topic, /camera/image_raw).
        #[arg(long, value_name = "TOPIC")]
        image_topic: Option<String>,
        /// The node's namespace (default: [ros2] namespace, /).
        #[arg(long, value_name = "NS")]
        namespace: Option<String>,
        /// The node's name (default: [ros2] node_name, vctx).
        #[arg(long, value_name = "NAME")]
        node_name: Option<String>,
        /// Reliable QoS for the images (default: best effort, the sensor-data profile).
        #[arg(long)]
        reliable: bool,
        /// History depth of every topic, keep last (default: [ros2] depth, 5).
        #[arg(long, value_name = "N")]
        depth: Option<u32>,
        /// classify, or cluster (on-line learning of new contexts; default: [ros2] mode).
        #[arg(long, value_parser = ["classify", "cluster"])]
        mode: Option<String>,
        /// classify: the novelty test; a novel frame's class is "unknown".
        #[arg(long)]
        reject: bool,
    },
    /// Send request lines to a running `vctx serve` and print the responses.
    Request {
        /// The service's Unix socket.
        #[arg(
            long,
            value_name = "PATH",
            conflicts_with = "listen",
            required_unless_present = "listen"
        )]
        socket: Option<PathBuf>,
        /// The service's TCP address.
        #[arg(long, value_name = "ADDR")]
        listen: Option<String>,
        /// Request lines (JSON), e.g. '{"id":1,"mode":"stats"}'; none: read them from stdin.
        requests: Vec<String>,
    },
    /// Simulate a behaviour scenario (default: the thesis's door scenario): trace.csv and
    /// activations.png in --output.
    Scenario {
        /// A scenario TOML (behaviours, matrices, timeline, recognition).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Classify real frames with this model instead of the scripted classes.
        #[arg(long, value_name = "FILE")]
        model: Option<PathBuf>,
        /// A folder of frames (sorted by name), one per classification.
        #[arg(long, value_name = "DIR")]
        frames: Option<PathBuf>,
        /// A file with one frame path per line (`-`: stdin).
        #[arg(long, value_name = "FILE")]
        list: Option<PathBuf>,
        /// The target class (the right door); default: the scenario's.
        #[arg(long, value_name = "CLASS")]
        target: Option<String>,
        /// The folder for trace.csv and activations.png.
        #[arg(long, short = 'o', value_name = "DIR")]
        output: PathBuf,
    },
    /// Train on one labelled set, test on another: recognition rates and confusion matrix.
    Eval {
        /// Configuration of the model trained and tested (every section; [novelty] for
        /// --reject).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// The training set: a manifest CSV or a folder DIR/<label>/<images>.
        #[arg(long, value_name = "MANIFEST|DIR")]
        train: PathBuf,
        /// The test set: a manifest CSV or a folder DIR/<label>/<images>.
        #[arg(long, value_name = "MANIFEST|DIR")]
        test: PathBuf,
        /// The three modes side by side.
        #[arg(long)]
        compare: bool,
        /// Also report the novelty test on the test set (acceptance of known labels, rejection
        /// of labels the training set lacks).
        #[arg(long)]
        reject: bool,
        /// End with one JSON line of the figures.
        #[arg(long)]
        json: bool,
        /// Fail on hidden files and non-images in class folders instead of skipping them.
        #[arg(long)]
        strict: bool,
        /// Worker threads (0: one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// Choose the configuration on your own labelled frames: every candidate of a documented
    /// set (feature configurations x classifier settings) scored by cross-validation over
    /// contiguous blocks of each class's frames (in their given, time order); writes the best
    /// as TOML with a table of every candidate.
    Tune {
        /// The labelled frames: a manifest CSV (path,label, in time order) or DIR/<label>/<images>
        /// (files sorted by name).
        #[arg(long, value_name = "MANIFEST|DIR")]
        train: PathBuf,
        /// What candidates are scored on: the held-out frames as they are (same), their views
        /// from 2x the distance (distance), or the mean of the two (both).
        #[arg(long, value_enum, default_value_t = vctx::tune::Objective::Same)]
        objective: vctx::tune::Objective,
        /// Contiguous blocks per class (the folds), 2 to 20.
        #[arg(long, default_value_t = 5)]
        folds: usize,
        /// Stop scoring after about this many seconds (the rest are reported as not scored).
        #[arg(long, value_name = "SECONDS", value_parser = parse_seconds)]
        budget: Option<f64>,
        /// The best configuration, as TOML (default or `-`: stdout).
        #[arg(long, short = 'o', value_name = "FILE")]
        output: Option<PathBuf>,
        /// End with one JSON line of every candidate's scores.
        #[arg(long)]
        json: bool,
        /// Fail on hidden files and non-images in class folders instead of skipping them.
        #[arg(long)]
        strict: bool,
        /// Worker threads (0: one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// Evaluate novelty detection on synthetic robot walks over the bundled photos: classes
    /// founded, purity, detection delay, false foundings, and classify --reject's ROC points.
    Walks {
        #[command(flatten)]
        config: ConfigArg,
        /// Walks (seeds 1..=N).
        #[arg(long, default_value_t = 10)]
        seeds: u64,
        /// Contexts taught (the rest are unseen), of the 8 photos.
        #[arg(long, default_value_t = 4)]
        taught: usize,
        /// Frames taught per taught context, taken evenly along a walk of 192 frames (2-192).
        #[arg(long, default_value_t = 48)]
        teach: usize,
        /// Frames trained into each class founded (the thesis trained 5 views per new class).
        #[arg(long, default_value_t = 5)]
        extra: usize,
        /// How much of a photo the camera sees, MIN-MAX of its width (0 < MIN <= MAX <= 1):
        /// small views drift over new content, large ones see the same scene from nearby.
        #[arg(long, default_value = "0.45-0.75", value_parser = parse_views)]
        views: (f64, f64),
        /// Hard walks: taught on the first --teach frames of each walk and toured over its
        /// end, through a camera whose perspective drifts, whose exposure changes, with motion
        /// blur and noise.
        #[arg(long)]
        hard: bool,
        /// End with one JSON line of the figures.
        #[arg(long)]
        json: bool,
    },
    /// Merge two models trained under the same feature configuration.
    Merge {
        /// The first model.
        a: PathBuf,
        /// The second model (its classes are matched by name).
        b: PathBuf,
        /// The merged model file.
        #[arg(short = 'o', long = "output", value_name = "FILE")]
        output: PathBuf,
        /// Merge even when both are the same model (its samples count twice).
        #[arg(long)]
        allow_duplicate: bool,
    },
    /// Plot labelled samples on the first two discriminant axes, or (--distances) a stream's
    /// distances to each class with the stable class (PNG).
    Plot {
        /// The model file.
        #[arg(long, value_name = "FILE")]
        model: PathBuf,
        /// Labelled samples to plot (filled): a manifest CSV or a folder DIR/<label>/<images>.
        #[arg(
            long,
            value_name = "MANIFEST|DIR",
            required_unless_present = "distances"
        )]
        labels: Option<PathBuf>,
        /// Held-out labelled samples, drawn hollow.
        #[arg(long, value_name = "MANIFEST|DIR")]
        test: Option<PathBuf>,
        /// Plot the distances of the frame stream IMAGES instead.
        #[arg(long, conflicts_with_all = ["labels", "test"])]
        distances: bool,
        /// Low-pass gain of the stream filter with --distances (default: the model's).
        #[arg(long, requires = "distances")]
        beta: Option<f64>,
        /// The figure: a .png file.
        #[arg(long, short = 'o', value_name = "FILE.png")]
        output: PathBuf,
        /// The frames of --distances, in stream order.
        images: Vec<PathBuf>,
    },
    /// The scale-invariance demo on the bundled CC0 textures (recognition table and a plot).
    Demo {
        /// Folder for demo_lda.png.
        #[arg(long, short = 'o', value_name = "DIR", default_value = ".")]
        output: PathBuf,
    },
    /// Measure the feature engine's frames per second on a synthetic frame.
    Bench {
        #[command(flatten)]
        config: ConfigArg,
        /// Frame width.
        #[arg(long, default_value_t = 640)]
        width: usize,
        /// Frame height.
        #[arg(long, default_value_t = 480)]
        height: usize,
        /// Frames to time (after a short warm-up).
        #[arg(long, default_value_t = 200)]
        frames: usize,
        /// Worker threads (0: one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Frames per call: 1 = one frame at a time (latency), more = whole frames per worker.
        #[arg(long, default_value_t = 1)]
        batch: usize,
        /// Feature engine.
        #[arg(long, value_enum, default_value_t = Backend::Cpu)]
        backend: Backend,
        /// GPU: each call streams N batches of distinct frames, SLOTS in flight (0: one
        /// submission per call).
        #[arg(long, default_value_t = 0, value_name = "N")]
        stream: usize,
        /// The frame's pixel type: u8 (a camera's mono8) or f64 (a decoded plane).
        #[arg(long, value_enum, default_value_t = vctx::app::bench::Pixel::F64)]
        pixels: vctx::app::bench::Pixel,
        /// The CPU engine's arithmetic (default: the configuration's `[features] precision`).
        #[arg(long, value_enum)]
        precision: Option<Precision>,
        /// Cycle through N sets of distinct frames (1: the same frames every call; they stay
        /// in cache when small, which a camera's frames do not).
        #[arg(long, default_value_t = 1, value_name = "N", value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=64))]
        distinct: usize,
        /// Also measure this machine's FMA rate (independent FMA chains of the kernels' ISA and
        /// precision on every thread) and print the frame rate as a fraction of the limit it
        /// sets (the frame's multiply-adds counted from the masks and band sizes). CPU only.
        #[arg(long)]
        peak: bool,
        /// Pace the calls like a camera: one every MS milliseconds (33.3 for 30 Hz; the
        /// extractor rests between them as `serve` and `ros2` do), so the per-frame times are
        /// those of frames at that rate. Default: back to back.
        #[arg(long, value_name = "MS", value_parser = parse_interval)]
        interval: Option<f64>,
        /// End with one JSON line of the figures.
        #[arg(long)]
        json: bool,
    },
    /// Check the GPU engine against the CPU reference on this machine's adapter (SPEC §3's
    /// tolerance): synthetic frames and the given images resized to each size, as 8-bit and
    /// f64 pixels. Exits non-zero where any feature disagrees.
    VerifyGpu {
        #[command(flatten)]
        config: ConfigArg,
        /// Frame size WIDTHxHEIGHT (repeatable).
        #[arg(long = "size", value_name = "WxH", default_value = "640x480",
              value_parser = vctx::app::io::parse_size)]
        sizes: Vec<(usize, usize)>,
        /// Print one JSON line per check instead of the table.
        #[arg(long)]
        json: bool,
        /// Images (any size; each is resized to every --size).
        #[arg(value_name = "IMAGE")]
        images: Vec<PathBuf>,
    },
    /// Print a shell completion script.
    Completions {
        /// The shell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// Print a man page on standard output (vctx.1, or one command's), or write them all
    /// into a folder with -o.
    Man {
        /// Write every page (vctx.1 and vctx-<command>.1) into this folder instead.
        #[arg(long, short = 'o', value_name = "DIR", conflicts_with = "command")]
        output: Option<PathBuf>,
        /// The command whose page is printed (default: vctx.1, the overview).
        #[arg(value_name = "COMMAND")]
        command: Option<String>,
    },
}

/// A timeout in seconds, in the range every duration setting accepts.
fn parse_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds"))?;
    vctx::config::check_seconds("seconds", v, vctx::config::MIN_IDLE_SECONDS).map_err(|_| {
        format!(
            "{s} s: accepted {} to {} seconds (30 days)",
            vctx::config::MIN_IDLE_SECONDS,
            vctx::config::MAX_SECONDS
        )
    })?;
    Ok(v)
}

/// `--interval MS`: a frame period, more than 0 and at most 10 s.
fn parse_interval(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v <= 10_000.0 => Ok(v),
        _ => Err(format!(
            "`{s}`: a frame period in milliseconds, more than 0 and at most 10000"
        )),
    }
}

/// `--views MIN-MAX`: fractions of a photo's width, 0 < MIN <= MAX <= 1.
fn parse_views(s: &str) -> Result<(f64, f64), String> {
    let bad = || format!("`{s}`: expected MIN-MAX with 0 < MIN <= MAX <= 1, e.g. 0.45-0.75");
    let (a, b) = s.split_once('-').ok_or_else(bad)?;
    let (a, b): (f64, f64) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if !(a > 0.0 && a <= b && b <= 1.0) {
        return Err(bad());
    }
    Ok((a, b))
}

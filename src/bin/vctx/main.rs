//! The `vctx` command line: argument parsing and calls into the library.

mod cluster;
mod scenario;
mod serve;

use clap::{Parser, Subcommand};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use vctx::app::dataset::{extract_files, load_labels};
use vctx::app::eval::evaluate;
use vctx::app::io;
use vctx::config::{ClusterBorder, Config, Grid, Mode, Stereo, Update};
use vctx::error::{Error, Result};
use vctx::Model;
use vctx::{Backend, Extractor};

#[derive(Parser)]
#[command(
    name = "vctx",
    version,
    about = "Visual context classification from camera frames"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the mask table: index, order, displacements (dy,dx).
    Masks {
        /// Displacement window.
        #[arg(long, default_value = "3x3")]
        grid: String,
    },
    /// Write feature vectors of images as CSV.
    Features {
        /// Configuration: a .toml file or a legacy .cfg file.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Feature engine: cpu | gpu | auto.
        #[arg(long, default_value = "cpu")]
        backend: String,
        /// Right images of stereo pairs, one per left image, in the same order.
        #[arg(long, num_args = 1..)]
        right: Vec<PathBuf>,
        /// A file with one image path per line (added after IMAGES).
        #[arg(long)]
        list: Option<PathBuf>,
        /// Output CSV file (default: stdout).
        #[arg(long)]
        output: Option<PathBuf>,
        /// Worker threads (0: one per core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Images (left images of stereo pairs).
        images: Vec<PathBuf>,
    },
    /// Train a model on labelled images (creates it, or continues training an existing one).
    Train {
        #[arg(long)]
        config: Option<PathBuf>,
        /// A manifest CSV `path,label` or a directory DIR/<label>/<images>.
        #[arg(long)]
        labels: PathBuf,
        #[arg(long)]
        model: PathBuf,
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// Classify images with a model; CSV to stdout or --output.
    Classify {
        #[arg(long)]
        model: PathBuf,
        /// transformed | complete | euclidean (default: the model's configuration).
        #[arg(long)]
        mode: Option<String>,
        #[arg(long)]
        list: Option<PathBuf>,
        #[arg(long)]
        output: Option<PathBuf>,
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Treat the images as a frame stream: add a `stable_class` column (SPEC §6).
        #[arg(long)]
        stream: bool,
        /// Low-pass gain 0 < beta <= 1 of the stream filter (default: the model's
        /// `[stabilize]` setting, 0.2 unless configured). Needs --stream.
        #[arg(long)]
        beta: Option<f64>,
        images: Vec<PathBuf>,
    },
    /// On-line unsupervised learning: assign each image to a class or found a new one.
    Cluster {
        /// The model (created when missing; saved at the end).
        #[arg(long)]
        model: PathBuf,
        #[arg(long)]
        config: Option<PathBuf>,
        /// none | between | within (default: the configuration's `[cluster] border`).
        #[arg(long)]
        border: Option<String>,
        /// all | new (default: the configuration's `[cluster] update`).
        #[arg(long)]
        update: Option<String>,
        /// Train the N images after each new-class event into that class.
        #[arg(long, default_value_t = 0)]
        extra: usize,
        #[arg(long)]
        list: Option<PathBuf>,
        #[arg(long)]
        output: Option<PathBuf>,
        #[arg(long, default_value_t = 0)]
        threads: usize,
        images: Vec<PathBuf>,
    },
    /// The recognition service: JSON-lines requests on stdin (or a socket), responses out.
    Serve {
        /// The model (created when missing; default: the configuration's `use_classifier`).
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long)]
        config: Option<PathBuf>,
        /// Listen on a Unix socket instead of stdin/stdout.
        #[arg(long, conflicts_with = "listen")]
        socket: Option<PathBuf>,
        /// Listen on TCP, e.g. 127.0.0.1:7878.
        #[arg(long)]
        listen: Option<String>,
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// Simulate a behaviour scenario (default: the thesis's door scenario): trace.csv and
    /// activations.png in --output.
    Scenario {
        /// A scenario TOML (behaviours, matrices, timeline, recognition).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Classify real frames with this model instead of the scripted classes.
        #[arg(long)]
        model: Option<PathBuf>,
        /// A folder of frames (sorted by name), one per classification.
        #[arg(long)]
        frames: Option<PathBuf>,
        /// A file with one frame path per line.
        #[arg(long)]
        list: Option<PathBuf>,
        /// The target class (the right door); default: the scenario's.
        #[arg(long)]
        target: Option<String>,
        #[arg(long)]
        output: PathBuf,
    },
    /// Train on one labelled set, test on another: recognition rates and confusion matrix.
    Eval {
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long)]
        train: PathBuf,
        #[arg(long)]
        test: PathBuf,
        /// The three modes side by side.
        #[arg(long)]
        compare: bool,
        #[arg(long)]
        json: bool,
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// Merge two models trained under the same feature configuration.
    Merge {
        a: PathBuf,
        b: PathBuf,
        #[arg(short = 'o', long = "output")]
        output: PathBuf,
    },
    /// Plot labelled samples on the first two discriminant axes (PNG).
    Plot {
        #[arg(long)]
        model: PathBuf,
        #[arg(long)]
        labels: PathBuf,
        /// Held-out samples, drawn hollow.
        #[arg(long)]
        test: Option<PathBuf>,
        #[arg(long)]
        output: PathBuf,
    },
    /// The scale-invariance demo on the bundled CC0 textures (recognition table and a plot).
    Demo {
        /// Folder for the plot (default: the current folder).
        #[arg(long, default_value = ".")]
        output: PathBuf,
    },
    /// Measure the feature engine's frames per second on a synthetic frame.
    Bench {
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long, default_value_t = 640)]
        width: usize,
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
        #[arg(long, default_value = "cpu")]
        backend: String,
        /// End with one JSON line of the figures.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vctx: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn load_config(path: Option<&Path>) -> Result<Config> {
    match path {
        Some(p) => Config::from_file(p),
        None => Ok(Config::default()),
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Masks { grid } => {
            let grid: Grid = Grid::parse("--grid", &grid)?;
            let masks = vctx::masks::mask_table(grid, &[0, 1, 2]);
            let mut out = String::new();
            for (i, m) in masks.iter().enumerate() {
                out.push_str(&vctx::masks::format_mask(i, m));
                out.push('\n');
            }
            print!("{out}");
            Ok(())
        }
        Command::Features {
            config,
            backend,
            right,
            list,
            output,
            threads,
            images,
        } => {
            let cfg = load_config(config.as_deref())?;
            let images = gather_images(images, list.as_deref())?;
            let stereo = cfg.features.stereo;
            if stereo != Stereo::Mono && right.len() != images.len() {
                return Err(Error::invalid(
                    "--right",
                    format!("{} images for {} left images", right.len(), images.len()),
                    format!("one right image per left image with stereo = \"{stereo}\""),
                ));
            }
            if stereo == Stereo::Mono && !right.is_empty() && right.len() != images.len() {
                return Err(Error::invalid(
                    "--right",
                    format!("{} images for {} left images", right.len(), images.len()),
                    "one right image per left image (stereo = \"mono\" uses the left ones only)",
                ));
            }
            let backend: Backend = backend.parse()?;
            let mut ex = Extractor::new(&cfg.features, backend, threads)?;
            features_csv(&mut ex, &images, &right, stereo, output.as_deref())
        }
        Command::Train {
            config,
            labels,
            model,
            threads,
        } => {
            let cfg = load_config(config.as_deref())?;
            let mut m = open_or_create(&model, config.is_some(), &cfg)?;
            let set = load_labels(&labels)?;
            let mut ex = Extractor::new(&m.config.features, Backend::Cpu, threads)?;
            let paths: Vec<PathBuf> = set.iter().map(|(p, _)| p.clone()).collect();
            let feats = extract_files(&mut ex, &paths, "train")?;
            for ((p, label), v) in set.iter().zip(&feats) {
                m.train(label, v, &p.display().to_string())?;
            }
            m.save(&model)?;
            eprintln!(
                "vctx: trained {} samples; {} has {} classes, {} samples",
                feats.len(),
                model.display(),
                m.class_names().len(),
                m.stats().total()
            );
            Ok(())
        }
        Command::Classify {
            model,
            mode,
            list,
            output,
            threads,
            stream,
            beta,
            images,
        } => {
            let mut m = Model::load(&model)?;
            let mut stab = match (stream, beta) {
                (false, Some(b)) => {
                    return Err(Error::invalid(
                        "--beta",
                        b,
                        "--beta together with --stream only",
                    ))
                }
                (false, None) => None,
                (true, Some(b)) => Some(
                    vctx::Stabilizer::new(b)
                        .map_err(|_| Error::invalid("--beta", b, "a number 0 < beta <= 1"))?,
                ),
                (true, None) => Some(m.config.stabilize.stabilizer()?),
            };
            let mode = match mode {
                Some(s) => Mode::parse("--mode", &s)?,
                None => m.config.classifier.mode,
            };
            let images = gather_images(images, list.as_deref())?;
            let mut ex = Extractor::new(&m.config.features, Backend::Cpu, threads)?;
            let feats = extract_files(&mut ex, &images, "classify")?;
            let names = m.class_names();
            let mut out = io::open_output(output.as_deref())?;
            let out_name = output.clone().unwrap_or_else(|| PathBuf::from("<stdout>"));
            let wio = |e: std::io::Error| Error::io(&out_name, e);
            let mut text = String::from("path,class,distance,posterior");
            if stab.is_some() {
                text.push_str(",stable_class");
            }
            for n in &names {
                text.push_str(&format!(",d_{}", io::csv_field(n)));
            }
            text.push('\n');
            for (p, v) in images.iter().zip(&feats) {
                let name = p.display().to_string();
                let d = m.classify(v, mode, &name)?;
                text.push_str(&format!(
                    "{},{},{},{}",
                    io::csv_field(&name),
                    io::csv_field(&names[d.class]),
                    io::fmt_f64(d.distances[d.class]),
                    io::fmt_f64(d.posteriors[d.class])
                ));
                if let Some(st) = stab.as_mut() {
                    let k = st.update(&d.distances).unwrap_or(d.class);
                    text.push(',');
                    text.push_str(&io::csv_field(&names[k]));
                }
                for dist in &d.distances {
                    text.push(',');
                    text.push_str(&io::fmt_f64(*dist));
                }
                text.push('\n');
            }
            out.write_all(text.as_bytes()).map_err(wio)?;
            out.flush().map_err(wio)
        }
        Command::Cluster {
            model,
            config,
            border,
            update,
            extra,
            list,
            output,
            threads,
            images,
        } => {
            let cfg = load_config(config.as_deref())?;
            let m = open_or_create(&model, config.is_some(), &cfg)?;
            let images = gather_images(images, list.as_deref())?;
            // The service settings come from --config when given, else from the model.
            let mut settings = if config.is_some() {
                cfg
            } else {
                m.config.clone()
            };
            if let Some(b) = border {
                settings.cluster.border = ClusterBorder::parse("--border", &b)?;
            }
            if let Some(u) = update {
                settings.cluster.update = Update::parse("--update", &u)?;
            }
            cluster::run(
                m,
                &model,
                &settings,
                extra,
                &images,
                output.as_deref(),
                threads,
            )
        }
        Command::Serve {
            model,
            config,
            socket,
            listen,
            threads,
        } => {
            let cfg = load_config(config.as_deref())?;
            let load = model
                .clone()
                .or_else(|| cfg.files.use_classifier.clone())
                .ok_or_else(|| {
                    Error::invalid(
                        "--model",
                        "missing",
                        "a model path (--model, or use_classifier in the configuration)",
                    )
                })?;
            let m = open_or_create(&load, config.is_some(), &cfg)?;
            let save = cfg.files.save_classifier.clone().unwrap_or(load);
            let settings = if config.is_some() {
                cfg
            } else {
                m.config.clone()
            };
            let logs = vctx::service::logs::Logs::open(&settings.files)?;
            let service = vctx::service::Service::new(
                m,
                save,
                settings.cluster.clone(),
                settings.stabilize.clone(),
                logs,
                threads,
            )?;
            let transport = match (socket, listen) {
                (Some(p), _) => serve::Transport::Socket(p),
                (None, Some(a)) => serve::Transport::Listen(a),
                (None, None) => serve::Transport::Stdio,
            };
            serve::run(service, transport)
        }
        Command::Scenario {
            config,
            model,
            frames,
            list,
            target,
            output,
        } => scenario::run(scenario::Args {
            config,
            model,
            frames,
            list,
            target,
            output,
        }),
        Command::Eval {
            config,
            train,
            test,
            compare,
            json,
            threads,
        } => {
            let cfg = load_config(config.as_deref())?;
            let mut ex = Extractor::new(&cfg.features, Backend::Cpu, threads)?;
            let tr = load_labels(&train)?;
            let te = load_labels(&test)?;
            let trf = extract_files(
                &mut ex,
                &tr.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>(),
                "train",
            )?;
            let tef = extract_files(
                &mut ex,
                &te.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>(),
                "test",
            )?;
            let mut m = Model::new(cfg.clone());
            for ((p, label), v) in tr.iter().zip(&trf) {
                m.train(label, v, &p.display().to_string())?;
            }
            let samples: Vec<(String, Vec<f64>)> = te
                .iter()
                .zip(tef)
                .map(|((p, _), v)| (p.display().to_string(), v))
                .collect();
            let labels: Vec<String> = te.iter().map(|(_, l)| l.clone()).collect();
            let modes: Vec<Mode> = if compare {
                vec![Mode::Transformed, Mode::Complete, Mode::Euclidean]
            } else {
                vec![cfg.classifier.mode]
            };
            let mut reports = Vec::new();
            for mode in modes {
                let r = evaluate(&mut m, &samples, &labels, mode)?;
                print!("{}", r.table());
                reports.push(r);
            }
            if json {
                let line = if compare {
                    let modes: serde_json::Map<String, serde_json::Value> = reports
                        .iter()
                        .map(|r| {
                            (
                                r.mode.to_string(),
                                serde_json::to_value(r).expect("report serialises"),
                            )
                        })
                        .collect();
                    serde_json::json!({ "modes": modes })
                } else {
                    serde_json::to_value(&reports[0]).expect("report serialises")
                };
                println!("{line}");
            }
            Ok(())
        }
        Command::Merge { a, b, output } => {
            let mut ma = Model::load(&a)?;
            let mb = Model::load(&b)?;
            ma.merge(&mb).map_err(|e| Error::Model {
                path: b.clone(),
                message: e.to_string(),
            })?;
            ma.save(&output)
        }
        Command::Plot {
            model,
            labels,
            test,
            output,
        } => {
            let mut m = Model::load(&model)?;
            let mut ex = Extractor::new(&m.config.features, Backend::Cpu, 0)?;
            let names = m.class_names();
            let mut sets = vec![(load_labels(&labels)?, false)];
            if let Some(t) = &test {
                sets.push((load_labels(t)?, true));
            }
            let mut feats = Vec::new();
            for (set, hollow) in &sets {
                let f = extract_files(
                    &mut ex,
                    &set.iter().map(|(p, _)| p.clone()).collect::<Vec<_>>(),
                    "plot",
                )?;
                feats.push((f, *hollow));
            }
            let lda = m.lda()?;
            let mut samples: Vec<(&[f64], usize, bool)> = Vec::new();
            for ((set, _), (f, hollow)) in sets.iter().zip(&feats) {
                for ((_, label), v) in set.iter().zip(f) {
                    let class = names.iter().position(|n| n == label).unwrap_or(names.len());
                    samples.push((&v[..], class, *hollow));
                }
            }
            vctx::app::plot::lda_scatter_png(
                &output,
                &format!(
                    "{}: samples on the first two discriminant axes",
                    model.display()
                ),
                lda,
                &names,
                &samples,
            )
        }
        Command::Demo { output } => {
            print!("{}", vctx::app::demo::run(&output)?);
            Ok(())
        }
        Command::Bench {
            config,
            width,
            height,
            frames,
            threads,
            batch,
            backend,
            json,
        } => {
            let cfg = load_config(config.as_deref())?;
            let backend: Backend = backend.parse()?;
            let mut features = cfg.features.clone();
            // The synthetic frame is mono; a stereo setting would only double the work.
            features.stereo = Stereo::Mono;
            let mut ex = Extractor::new(&features, backend, threads)?;
            let r = vctx::app::bench::run(&mut ex, width, height, frames, batch)?;
            println!(
                "{}x{} {} features, backend {}, {} threads, batch {}: {:.1} frames/s, {:.3} ms/frame ({} frames; per frame min {:.3}, median {:.3}, p90 {:.3} ms)",
                r.width, r.height, r.features, r.backend, r.threads, r.batch, r.fps, r.ms_per_frame, r.frames, r.ms_min, r.ms_median, r.ms_p90
            );
            if json {
                println!("{}", serde_json::to_string(&r).expect("report serialises"));
            }
            Ok(())
        }
    }
}

/// The model at `path`, or a new one under `cfg` when the file does not exist. A `--config`
/// given for an existing model must agree with it on the features.
fn open_or_create(path: &Path, config_given: bool, cfg: &Config) -> Result<Model> {
    if !path.exists() {
        return Ok(Model::new(cfg.clone()));
    }
    let m = Model::load(path)?;
    if config_given && m.config.features != cfg.features {
        return Err(Error::Model {
            path: path.to_path_buf(),
            message: format!(
                "trained under another feature configuration ({}); --config gives ({})",
                m.config.features.summary(),
                cfg.features.summary()
            ),
        });
    }
    Ok(m)
}

/// The IMAGES arguments followed by the paths of `--list`; none at all is an error.
fn gather_images(mut images: Vec<PathBuf>, list: Option<&Path>) -> Result<Vec<PathBuf>> {
    if let Some(l) = list {
        images.extend(io::read_list(l)?);
    }
    if images.is_empty() {
        return Err(Error::invalid(
            "images",
            "none",
            "at least one image path (arguments or --list)",
        ));
    }
    Ok(images)
}

/// Features of every image (or pair) as CSV rows, decoding a chunk of files in parallel while
/// the extractor runs frame by frame.
fn features_csv(
    ex: &mut Extractor,
    images: &[PathBuf],
    right: &[PathBuf],
    stereo: Stereo,
    output: Option<&Path>,
) -> Result<()> {
    let names = vctx::spec::feature_names(ex.config());
    let mut out = io::open_output(output)?;
    let out_name = output.map_or_else(|| PathBuf::from("<stdout>"), Path::to_path_buf);
    let wio = |e: std::io::Error| Error::io(&out_name, e);
    let mut header = String::from("path");
    for n in &names {
        header.push(',');
        header.push_str(n);
    }
    header.push('\n');
    out.write_all(header.as_bytes()).map_err(wio)?;
    let use_right = stereo != Stereo::Mono;
    const CHUNK: usize = 32;
    for (ci, chunk) in images.chunks(CHUNK).enumerate() {
        let lefts: Vec<&Path> = chunk.iter().map(PathBuf::as_path).collect();
        let left_planes = io::load_many(&lefts);
        let right_planes = if use_right {
            let rs: Vec<&Path> = right[ci * CHUNK..ci * CHUNK + chunk.len()]
                .iter()
                .map(PathBuf::as_path)
                .collect();
            io::load_many(&rs)
        } else {
            Vec::new()
        };
        let mut right_planes = right_planes.into_iter();
        for (i, (path, left)) in chunk.iter().zip(left_planes).enumerate() {
            let left = left?;
            let name = path.display().to_string();
            if !use_right {
                let v = ex.extract(&left).map_err(|e| e.for_source(&name))?;
                io::write_row(&mut out, &name, &v).map_err(wio)?;
                continue;
            }
            let rpath = &right[ci * CHUNK + i];
            let rname = rpath.display().to_string();
            let rplane = right_planes.next().ok_or_else(|| Error::Length {
                what: "decoded right images".into(),
                expected: chunk.len(),
                got: i,
            })??;
            let samples = ex.extract_pair(&left, &rplane).map_err(|e| match e {
                Error::Stereo { message, .. } => Error::Stereo {
                    left: name.clone(),
                    right: rname.clone(),
                    message,
                },
                other => other.for_source(&format!("{name} / {rname}")),
            })?;
            if stereo == Stereo::Pair {
                io::write_row(&mut out, &name, &samples[0]).map_err(wio)?;
                io::write_row(&mut out, &rname, &samples[1]).map_err(wio)?;
            } else {
                io::write_row(&mut out, &name, &samples[0]).map_err(wio)?;
            }
        }
    }
    out.flush().map_err(wio)
}

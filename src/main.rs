//! The `vctx` command line: argument parsing and calls into the library.

use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use vctx::config::{Config, Grid, Stereo};
use vctx::error::{Error, Result};
use vctx::{io, Backend, Extractor};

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
            let mut images = images;
            if let Some(l) = &list {
                images.extend(io::read_list(l)?);
            }
            if images.is_empty() {
                return Err(Error::invalid(
                    "images",
                    "none",
                    "at least one image path (arguments or --list)",
                ));
            }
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
            let r = vctx::bench::run(&mut ex, width, height, frames, batch)?;
            println!(
                "{}x{} {} features, backend {}, {} threads, batch {}: {:.1} frames/s, {:.3} ms/frame ({} frames)",
                r.width, r.height, r.features, r.backend, r.threads, r.batch, r.fps, r.ms_per_frame, r.frames
            );
            if json {
                println!("{}", serde_json::to_string(&r).expect("report serialises"));
            }
            Ok(())
        }
    }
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

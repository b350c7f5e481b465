//! The `vctx` command line: argument parsing and calls into the library.

mod args;
mod cluster;
mod plot;
mod ros2;
mod scenario;
mod serve;

use args::{Cli, Command};
use clap::{CommandFactory, Parser};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use vctx::app::dataset::{extract_one_each, load_labels, training_samples, Labelled};
use vctx::app::eval::evaluate;
use vctx::app::io::{self, Output};
use vctx::config::{Config, Mode, Stereo};
use vctx::error::{Error, Result};
use vctx::{Backend, Extractor, Model};

/// Library log records on stderr, as `vctx: <level>: message`; `VCTX_LOG` sets the level
/// (error, warn, info, debug; default warn).
struct Logger;

impl log::Log for Logger {
    fn enabled(&self, m: &log::Metadata) -> bool {
        m.level() <= log::max_level()
    }
    fn log(&self, r: &log::Record) {
        if self.enabled(r.metadata()) && r.target().starts_with("vctx") {
            eprintln!("vctx: {}: {}", r.level().as_str().to_lowercase(), r.args());
        }
    }
    fn flush(&self) {}
}

fn main() -> ExitCode {
    static LOGGER: Logger = Logger;
    let level = match std::env::var("VCTX_LOG").as_deref() {
        Ok("error") => log::LevelFilter::Error,
        Ok("info") => log::LevelFilter::Info,
        Ok("debug") => log::LevelFilter::Debug,
        _ => log::LevelFilter::Warn,
    };
    let _ = log::set_logger(&LOGGER).map(|()| log::set_max_level(level));
    let cli = Cli::parse();
    let input = cli.input.apply(Default::default());
    if let Err(e) = input.validate() {
        eprintln!("vctx: error: {e}");
        return ExitCode::FAILURE;
    }
    let _ = INPUT.set(cli.input.clone());
    io::set_input_limits(input.limits());
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("vctx: error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The command line's `--max-pixels`, `--max-image-bytes` and `--lenient` over the defaults
/// (set once in `main`).
static INPUT: std::sync::OnceLock<args::InputFlags> = std::sync::OnceLock::new();

/// The configuration of `--config` (a file, or TOML on stdin for `-`), or the defaults; its
/// `[input]` limits (under the command line's overrides) become the limits of every image
/// the command reads.
pub fn load_config(path: Option<&Path>) -> Result<Config> {
    let mut cfg = match path {
        Some(p) if io::is_dash(p) => {
            let text =
                std::io::read_to_string(std::io::stdin()).map_err(|e| Error::io("<stdin>", e))?;
            Config::from_toml(&text, "<stdin>")?
        }
        Some(p) => Config::from_file(p)?,
        None => Config::default(),
    };
    if let Some(flags) = INPUT.get() {
        cfg.input = flags.apply(cfg.input);
    }
    cfg.input.validate()?;
    io::set_input_limits(cfg.input.limits());
    Ok(cfg)
}

/// Reports the files a label directory skipped (hidden files, non-images).
fn report_skipped(set: &Labelled, source: &Path) {
    if let Some((first, why)) = set.skipped.first() {
        eprintln!(
            "vctx: skipped {} files in {} that are not class images (first: {}, {why}; --strict to fail instead)",
            set.skipped.len(),
            source.display(),
            first.display()
        );
    }
}

fn labels(source: &Path, strict: bool) -> Result<Labelled> {
    let set = load_labels(source, strict)?;
    report_skipped(&set, source);
    Ok(set)
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Masks { grid } => {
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
            precision,
            list,
            output,
            threads,
            images,
        } => {
            let mut cfg = load_config(config.config.as_deref())?;
            if let Some(p) = precision {
                cfg.features.precision = p;
            }
            let images = gather_images(images, list.as_deref())?;
            let stereo = cfg.features.stereo;
            if (stereo != Stereo::Mono || !right.is_empty()) && right.len() != images.len() {
                return Err(Error::invalid(
                    "--right",
                    format!("{} images for {} left images", right.len(), images.len()),
                    format!("one --right image per left image with stereo = \"{stereo}\""),
                ));
            }
            let mut ex = Extractor::new(&cfg.features, backend, threads)?;
            let n = images.len();
            let written = features_csv(&mut ex, &images, &right, stereo, output.as_deref())?;
            if let Some(p) = written {
                eprintln!("vctx: wrote the features of {n} images to {}", p.display());
            }
            Ok(())
        }
        Command::Train {
            config,
            labels: source,
            model,
            new,
            scale_shifts,
            strict,
            threads,
        } => {
            let cfg = load_config(config.config.as_deref())?;
            let mut m = match new {
                true => Model::new(without_files(cfg.clone())),
                false => open_or_create(&model, config.config.is_some(), &cfg)?,
            };
            let before = m.stats().total();
            if let Some(k) = scale_shifts {
                m.config.classifier.scale_shifts = k;
                m.config.validate()?;
            }
            let set = labels(&source, strict)?;
            if before > 0 {
                eprintln!(
                    "vctx: continuing {}: {before} samples already, adding {} images (--new starts over)",
                    model.display(),
                    set.items.len()
                );
            }
            let mut ex = Extractor::new(&m.config.features, Backend::Cpu, threads)?;
            let shifts = m.config.classifier.scale_shifts as usize;
            let feats = training_samples(&mut ex, &set.items, "train", shifts)?;
            let mut samples = 0;
            for ((p, label), v) in &feats {
                m.train_samples(label, v, &p.display().to_string())?;
                samples += v.len();
            }
            m.save(&model)?;
            eprintln!(
                "vctx: trained {} images ({samples} samples); {} has {} classes, {} samples",
                feats.len(),
                model.display(),
                m.class_names().len(),
                m.stats().total()
            );
            if let Some(line) = threshold_report(&mut m) {
                eprintln!("vctx: {line}");
            }
            Ok(())
        }
        Command::Classify {
            model,
            config,
            mode,
            reject,
            false_alarm,
            stream,
            beta,
            precision,
            list,
            output,
            threads,
            images,
        } => {
            let mut m = Model::load(&model)?;
            // --config's [novelty] and [stabilize] stand in for the model's ([input] is set
            // by load_config); its features and classifier do not apply.
            let run_cfg = match &config {
                Some(p) => {
                    let c = load_config(Some(p))?;
                    if (c.given.features() && c.features != m.config.features)
                        || (c.given.classifier() && c.classifier != m.config.classifier)
                    {
                        eprintln!(
                            "vctx: {}: its [features] and [classifier] differ from {}'s and do not apply (only [novelty], [stabilize] and [input] do)",
                            p.display(),
                            model.display()
                        );
                    }
                    // Its [novelty] and [stabilize] keys over the model's, key by key.
                    c.over(&m.config)?
                }
                None => m.config.clone(),
            };
            let mut stab = match (stream, beta) {
                (false, _) => None,
                (true, Some(b)) => Some(
                    vctx::Stabilizer::new(b)
                        .map_err(|_| Error::invalid("--beta", b, "a number 0 < beta <= 1"))?,
                ),
                (true, None) => Some(run_cfg.stabilize.stabilizer()?),
            };
            let mode = mode.unwrap_or(m.config.classifier.mode);
            let mut novelty = run_cfg.novelty.clone();
            if let Some(fa) = false_alarm {
                novelty.false_alarm = fa;
                novelty
                    .validate()
                    .map_err(|_| Error::invalid("--false-alarm", fa, "a rate 0 < RATE < 1"))?;
            }
            let images = gather_images(images, list.as_deref())?;
            let mut features = m.config.features.clone();
            if let Some(p) = precision.filter(|&p| p != features.precision) {
                eprintln!(
                    "vctx: {} was trained with {} features; classifying with {p} (the two agree within SPEC §3's tolerance, not bit for bit)",
                    model.display(),
                    features.precision
                );
                features.precision = p;
            }
            let mut ex = Extractor::new(&features, Backend::Cpu, threads)?;
            let feats = extract_one_each(&mut ex, &images, "classify")?;
            let names = m.class_names();
            let mut out = Output::new(output.as_deref());
            let mut text = String::from("path,class,distance,posterior");
            if stab.is_some() {
                text.push_str(",stable_class");
            }
            if reject {
                text.push_str(",novelty,threshold");
            }
            for n in &names {
                text.push_str(&format!(",d_{}", io::csv_field(n)));
            }
            text.push('\n');
            out.push(&text)?;
            for (p, v) in images.iter().zip(&feats) {
                let name = p.display().to_string();
                let d = m.classify(v, mode, &name)?;
                let verdict = match reject {
                    true => Some(m.novelty(v, Some(&novelty), &name)?),
                    false => None,
                };
                let class = match verdict {
                    Some(v) if v.novel => "unknown",
                    _ => names[d.class].as_str(),
                };
                let mut line = format!(
                    "{},{},{},{}",
                    io::csv_field(&name),
                    io::csv_field(class),
                    io::fmt_f64(d.distances[d.class]),
                    io::fmt_f64(d.posteriors[d.class])
                );
                if let Some(st) = stab.as_mut() {
                    let k = st.update(&d.distances).unwrap_or(d.class);
                    line.push(',');
                    line.push_str(&io::csv_field(&names[k]));
                }
                if let Some(v) = verdict {
                    line.push_str(&format!(
                        ",{},{}",
                        io::fmt_f64(v.statistic),
                        io::fmt_f64(v.threshold)
                    ));
                }
                for dist in &d.distances {
                    line.push(',');
                    line.push_str(&io::fmt_f64(*dist));
                }
                line.push('\n');
                out.push(&line)?;
            }
            if let Some(p) = out.finish()? {
                eprintln!(
                    "vctx: wrote {} classifications to {}",
                    images.len(),
                    p.display()
                );
            }
            Ok(())
        }
        Command::Cluster {
            model,
            config,
            border,
            update,
            extra,
            persist,
            false_alarm,
            list,
            output,
            threads,
            images,
        } => {
            let cfg = load_config(config.as_deref())?;
            let m = open_or_create(&model, config.is_some(), &cfg)?;
            let images = gather_images(images, list.as_deref())?;
            // The settings: the model's, with the keys --config gives over them (never the
            // model's file keys: those only from --config).
            // (Key by key: a --config's keys over the model's.)
            let mut settings = match config.is_some() {
                true => cfg.over(&without_files(m.config.clone()))?,
                false => without_files(m.config.clone()),
            };
            if let Some(b) = border {
                settings.cluster.border = b;
            }
            if let Some(u) = update {
                settings.cluster.update = u;
            }
            if let Some(p) = persist {
                settings.novelty.persist = p;
            }
            if let Some(fa) = false_alarm {
                settings.novelty.false_alarm = fa;
            }
            settings.novelty.validate()?;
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
            create,
            config,
            socket,
            listen,
            root,
            allow_any_path,
            workers,
            max_connections,
            idle_timeout,
            request_timeout,
        } => {
            let mut cfg = load_config(config.config.as_deref())?;
            if root.is_some() {
                cfg.service.root = root;
            }
            if allow_any_path {
                cfg.service.allow_any_path = true;
            }
            if let Some(w) = workers {
                cfg.service.workers = w;
            }
            if let Some(n) = max_connections {
                cfg.service.max_connections = n;
            }
            if let Some(t) = idle_timeout {
                cfg.service.idle_timeout = t;
            }
            if let Some(t) = request_timeout {
                cfg.service.request_timeout = t;
            }
            cfg.validate()?;
            serve::run(model, create, cfg, config.config.is_some(), socket, listen)
        }
        Command::Ros2 {
            model,
            create,
            config,
            image_topic,
            namespace,
            node_name,
            reliable,
            depth,
            mode,
            reject,
        } => {
            let mut cfg = load_config(config.config.as_deref())?;
            let r = &mut cfg.ros2;
            r.image_topic = image_topic.unwrap_or(r.image_topic.clone());
            r.namespace = namespace.unwrap_or(r.namespace.clone());
            r.node_name = node_name.unwrap_or(r.node_name.clone());
            r.reliable |= reliable;
            r.depth = depth.unwrap_or(r.depth);
            r.mode = mode.unwrap_or(r.mode.clone());
            r.reject |= reject;
            cfg.validate()?;
            ros2::run(model, create, cfg, config.config.is_some())
        }
        Command::Request {
            socket,
            listen,
            requests,
        } => serve::request(socket, listen, requests),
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
            reject,
            json,
            strict,
            threads,
        } => {
            let cfg = load_config(config.as_deref())?;
            let mut ex = Extractor::new(&cfg.features, Backend::Cpu, threads)?;
            let tr = labels(&train, strict)?;
            let te = labels(&test, strict)?;
            let shifts = cfg.classifier.scale_shifts as usize;
            let trf = training_samples(&mut ex, &tr.items, "train", shifts)?;
            let tef = extract_one_each(&mut ex, &te.paths(), "test")?;
            let mut m = Model::new(cfg.clone());
            for ((p, label), v) in &trf {
                m.train_samples(label, v, &p.display().to_string())?;
            }
            let samples: Vec<(String, Vec<f64>)> = te
                .items
                .iter()
                .zip(tef)
                .map(|((p, _), v)| (p.display().to_string(), v))
                .collect();
            let labels: Vec<String> = te.items.iter().map(|(_, l)| l.clone()).collect();
            let modes: Vec<Mode> = match compare {
                true => vec![Mode::Transformed, Mode::Complete, Mode::Euclidean],
                false => vec![cfg.classifier.mode],
            };
            let mut reports = Vec::new();
            for mode in modes {
                let r = evaluate(&mut m, &samples, &labels, mode)?;
                print!("{}", r.table());
                reports.push(r);
            }
            let rejection = match reject {
                true => {
                    let r = vctx::app::eval::rejection(&mut m, &samples, &labels, &cfg.novelty)?;
                    print!("{}", r.table());
                    Some(r)
                }
                false => None,
            };
            if json {
                let mut line = match compare {
                    true => {
                        let modes: serde_json::Map<String, serde_json::Value> = reports
                            .iter()
                            .map(|r| (r.mode.to_string(), serde_json::json!(r)))
                            .collect();
                        serde_json::json!({ "modes": modes })
                    }
                    false => serde_json::json!(reports[0]),
                };
                if let Some(r) = rejection {
                    line["rejection"] = serde_json::json!(r);
                }
                println!("{line}");
            }
            Ok(())
        }
        Command::Tune {
            train,
            objective,
            folds,
            budget,
            output,
            json,
            strict,
            threads,
        } => {
            let set = labels(&train, strict)?;
            let settings = vctx::tune::Settings {
                objective,
                folds,
                budget: budget.map(std::time::Duration::from_secs_f64),
                candidates: None,
                threads,
                limits: io::input_limits(),
            };
            let total = vctx::tune::candidates().len();
            let bar = vctx::app::dataset::progress("tune", total);
            let report = vctx::tune::run(&set.items, &settings, |done, _| {
                bar.set_position(done as u64)
            })?;
            bar.finish_and_clear();
            let toml = report.best_toml()?;
            let mut out = Output::new(output.as_deref());
            out.push(&toml)?;
            if let Some(p) = out.finish()? {
                eprint!("{}", report.table());
                eprintln!(
                    "vctx: scored {} candidates on {} frames of {} classes in {:.1} s; best: {}; wrote {}",
                    report.rows.iter().filter(|r| r.accuracy.is_some()).count(),
                    report.frames,
                    report.classes,
                    report.seconds,
                    report.best().map_or("-", |r| r.candidate.name.as_str()),
                    p.display()
                );
            }
            if json {
                println!("{}", serde_json::json!(report));
            }
            Ok(())
        }
        Command::Walks {
            config,
            seeds,
            taught,
            teach,
            extra,
            views,
            hard,
            json,
        } => {
            let cfg = load_config(config.config.as_deref())?;
            let set = vctx::app::walks::Settings {
                taught,
                teach,
                extra,
                views,
                hard,
            };
            let report = vctx::app::walks::evaluate(&cfg, seeds, &set)?;
            print!("{}", report.table());
            if json {
                println!("{}", serde_json::json!(report));
            }
            Ok(())
        }
        Command::Merge {
            a,
            b,
            output,
            allow_duplicate,
        } => {
            let same_file = match (a.canonicalize(), b.canonicalize()) {
                (Ok(x), Ok(y)) => x == y,
                _ => false,
            };
            let mut ma = Model::load(&a)?;
            let mb = Model::load(&b)?;
            if !allow_duplicate && (same_file || ma.to_bytes() == mb.to_bytes()) {
                return Err(Error::invalid(
                    "merge",
                    format!("{} with {}", a.display(), b.display()),
                    "two different models (merging a model with itself counts every sample twice; --allow-duplicate to do it anyway)",
                ));
            }
            ma.merge(&mb).map_err(|e| Error::Model {
                path: b.clone(),
                message: e.to_string(),
            })?;
            ma.save(&output)?;
            eprintln!(
                "vctx: merged {} and {} into {}: {} classes, {} samples",
                a.display(),
                b.display(),
                output.display(),
                ma.class_names().len(),
                ma.stats().total()
            );
            Ok(())
        }
        Command::Plot {
            model,
            labels: source,
            test,
            distances,
            beta,
            output,
            images,
        } => plot::run(plot::Args {
            model,
            labels: source,
            test,
            distances,
            beta,
            output,
            images,
        }),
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
            stream,
            pixels,
            precision,
            distinct,
            peak,
            interval,
            json,
        } => {
            let cfg = load_config(config.config.as_deref())?;
            let mut features = cfg.features.clone();
            if let Some(p) = precision {
                features.precision = p;
            }
            // The synthetic frame is mono; a stereo setting would only double the work.
            features.stereo = Stereo::Mono;
            check_frame_size(&features, width, height, "--width/--height")?;
            // Every frame of every distinct set is made up front: bound their memory.
            let frames_held = batch.max(1) * stream.max(1) * distinct;
            let px = match pixels {
                vctx::app::bench::Pixel::U8 => 1,
                vctx::app::bench::Pixel::F64 => 8,
            };
            let bytes = (frames_held as u128) * (width * height) as u128 * px;
            if bytes > BENCH_MEMORY as u128 {
                return Err(Error::invalid(
                    "--batch x --stream x --distinct",
                    format!(
                        "{frames_held} frames of {width}x{height} ({:.1} GiB)",
                        bytes as f64 / (1u64 << 30) as f64
                    ),
                    format!("at most {} GiB of frames", BENCH_MEMORY >> 30),
                ));
            }
            let mut ex = Extractor::new(&features, backend, threads)?;
            if stream > 0 && ex.backend_name() != "gpu" {
                return Err(Error::invalid(
                    "--stream",
                    stream,
                    "--stream with --backend gpu only",
                ));
            }
            let work = vctx::app::bench::Workload {
                width,
                height,
                frames,
                batch,
                pixels,
                stream,
                distinct,
                peak,
                interval_ms: interval.unwrap_or(0.0),
            };
            if peak && ex.backend_name() != "cpu" {
                return Err(Error::invalid(
                    "--peak",
                    "with --backend gpu",
                    "--peak with the CPU engine only (it measures the CPU's FMA units)",
                ));
            }
            let r = vctx::app::bench::run(&mut ex, work)?;
            println!("{}", r.summary());
            if json {
                println!(
                    "{}",
                    serde_json::to_string(&r).expect("a report serialises")
                );
            }
            Ok(())
        }
        Command::VerifyGpu {
            config,
            sizes,
            json,
            images,
        } => verify_gpu(config.config.as_deref(), &sizes, json, &images),
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut Cli::command(), "vctx", &mut std::io::stdout());
            Ok(())
        }
        Command::Man { output, command } => {
            let cmd = Cli::command();
            let mut pages = vec![(PathBuf::from("vctx.1"), cmd.clone())];
            for sub in cmd.get_subcommands() {
                let name = format!("vctx-{}", sub.get_name());
                pages.push((PathBuf::from(format!("{name}.1")), sub.clone().name(name)));
            }
            let render = |file: &Path, page: &clap::Command| -> Result<Vec<u8>> {
                let mut buf = Vec::new();
                clap_mangen::Man::new(page.clone())
                    .render(&mut buf)
                    .map_err(|e| Error::io(file, e))?;
                Ok(buf)
            };
            let Some(output) = output else {
                let want = match &command {
                    None => "vctx.1".to_string(),
                    Some(c) => format!("vctx-{c}.1"),
                };
                let Some((file, page)) = pages.iter().find(|(f, _)| f.as_os_str() == want.as_str())
                else {
                    let names: Vec<String> = cmd
                        .get_subcommands()
                        .map(|c| c.get_name().to_string())
                        .collect();
                    return Err(Error::invalid(
                        "COMMAND",
                        command.unwrap_or_default(),
                        format!("one of {}", names.join(", ")),
                    ));
                };
                let buf = render(file, page)?;
                use std::io::Write;
                return std::io::stdout()
                    .write_all(&buf)
                    .map_err(|e| Error::io("<stdout>", e));
            };
            std::fs::create_dir_all(&output).map_err(|e| Error::io(&output, e))?;
            for (file, page) in &pages {
                vctx::write_atomic(&output.join(file), &render(file, page)?)?;
            }
            eprintln!(
                "vctx: wrote {} man pages to {}",
                pages.len(),
                output.display()
            );
            Ok(())
        }
    }
}

/// Most memory `vctx bench` holds its synthetic frames in.
const BENCH_MEMORY: u64 = 4 << 30;

/// A synthetic frame size (bench, verify-gpu) must fit the configuration's smallest image and
/// the pixel limit, as every image read does (`option` names the option in the error).
fn check_frame_size(
    features: &vctx::FeatureConfig,
    width: usize,
    height: usize,
    option: &str,
) -> Result<()> {
    let (mw, mh) = vctx::FeatureSpec::min_input_size(features);
    if width < mw || height < mh {
        return Err(Error::invalid(
            option,
            format!("{width}x{height}"),
            format!(
                "at least {mw}x{mh}, the smallest frame of this configuration ({})",
                features.summary()
            ),
        ));
    }
    io::input_limits().check_pixels("frame", width as u64, height as u64, "--max-pixels")
}

/// A configuration without its file keys (`[files]`), input limits and service settings:
/// what a model file may not decide.
pub fn without_files(mut cfg: Config) -> Config {
    cfg.files = Default::default();
    cfg.input = Default::default();
    cfg.service = Default::default();
    cfg
}

/// The model at `path`, or a new one under `cfg` when the file does not exist. A `--config`
/// given for an existing model must agree with it on the features, where it gives them.
pub fn open_or_create(path: &Path, config_given: bool, cfg: &Config) -> Result<Model> {
    if !path.exists() {
        return Ok(Model::new(without_files(cfg.clone())));
    }
    let m = Model::load(path)?;
    if config_given && cfg.given.features() && m.config.features != cfg.features {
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
pub fn gather_images(mut images: Vec<PathBuf>, list: Option<&Path>) -> Result<Vec<PathBuf>> {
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
/// the extractor runs frame by frame; returns the file written (None for stdout).
fn features_csv(
    ex: &mut Extractor,
    images: &[PathBuf],
    right: &[PathBuf],
    stereo: Stereo,
    output: Option<&Path>,
) -> Result<Option<PathBuf>> {
    let names = vctx::spec::feature_names(ex.config());
    let mut out = Output::new(output);
    let mut header = String::from("path");
    for n in &names {
        header.push(',');
        header.push_str(n);
    }
    header.push('\n');
    out.push(&header)?;
    let use_right = stereo != Stereo::Mono;
    let bar = vctx::app::dataset::progress("features", images.len());
    const CHUNK: usize = 32;
    for (ci, chunk) in images.chunks(CHUNK).enumerate() {
        let lefts: Vec<&Path> = chunk.iter().map(PathBuf::as_path).collect();
        let left_planes = io::load_many(&lefts);
        let right_planes = match use_right {
            true => {
                let rs: Vec<&Path> = right[ci * CHUNK..ci * CHUNK + chunk.len()]
                    .iter()
                    .map(PathBuf::as_path)
                    .collect();
                io::load_many(&rs)
            }
            false => Vec::new(),
        };
        let mut right_planes = right_planes.into_iter();
        for (i, (path, left)) in chunk.iter().zip(left_planes).enumerate() {
            let left = left?;
            let name = path.display().to_string();
            if !use_right {
                let v = ex.extract(&left).map_err(|e| e.for_source(&name))?;
                out.push(&io::row(&name, &v))?;
                continue;
            }
            let rname = right[ci * CHUNK + i].display().to_string();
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
            out.push(&io::row(&name, &samples[0]))?;
            if stereo == Stereo::Pair {
                out.push(&io::row(&rname, &samples[1]))?;
            }
        }
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    out.finish()
}

#[cfg(feature = "gpu")]
fn verify_gpu(
    config: Option<&Path>,
    sizes: &[(usize, usize)],
    json: bool,
    images: &[PathBuf],
) -> Result<()> {
    let cfg = load_config(config)?;
    let mut features = cfg.features.clone();
    features.stereo = Stereo::Mono;
    for &(w, h) in sizes {
        check_frame_size(&features, w, h, "--size")?;
    }
    if !json {
        println!("image\tsize\tgrid\tpixels\tworst |gpu-cpu|/tolerance\tagree");
    }
    let checks = vctx::app::verify::run(&features, sizes, images, |c| {
        if json {
            println!("{}", serde_json::to_string(c).expect("a check serialises"));
        } else {
            println!(
                "{}\t{}x{}\t{}\t{}\t{:.3e} (feature {})\t{}",
                c.image, c.width, c.height, c.grid, c.pixels, c.ratio, c.worst_index, c.agree
            );
        }
    })?;
    let bad = checks.iter().filter(|c| !c.agree).count();
    if bad > 0 {
        return Err(Error::Gpu(format!(
            "{bad} of {} checks disagree with the CPU beyond SPEC §3's tolerance on {}",
            checks.len(),
            checks[0].adapter
        )));
    }
    eprintln!(
        "{} checks agree on {}",
        checks.len(),
        checks.first().map_or("", |c| c.adapter.as_str())
    );
    Ok(())
}

#[cfg(not(feature = "gpu"))]
fn verify_gpu(_: Option<&Path>, _: &[(usize, usize)], _: bool, _: &[PathBuf]) -> Result<()> {
    Err(Error::Unsupported {
        what: "verify-gpu".into(),
        why: "this vctx was built without the `gpu` feature".into(),
    })
}

/// `train`'s line on the novelty threshold the model now has and how it was set; None while
/// the test is undefined (no class with two samples).
fn threshold_report(m: &mut Model) -> Option<String> {
    use vctx::classify::novelty::Calibration;
    let cfg = m.config.novelty.clone();
    let names = m.class_names();
    let t = m.novelty_test(&cfg).ok()?;
    let tau = t.threshold;
    Some(match t.calibration {
        Calibration::Gaussian => format!(
            "novelty threshold {tau:.4}: the Gaussian quantile of false_alarm {}",
            cfg.false_alarm
        ),
        Calibration::GaussianFallback => format!(
            "novelty threshold {tau:.4}: the Gaussian quantile of false_alarm {} (calibrate = \"blocks\" needs a class with 4 kept training vectors)",
            cfg.false_alarm
        ),
        Calibration::Blocks {
            scores,
            classes,
            max,
            by,
            others,
        } => {
            let mut line = format!(
                "novelty threshold {tau:.4}: margin {} x the largest held-out score {max:.4}, of class {} ({scores} held-out frames of {classes} classes",
                cfg.margin, names[by]
            );
            if let Some(o) = others {
                line += &format!("; the other classes' largest is {:.2} of it", o / max);
            }
            line + ")"
        }
    })
}

//! Labelled image sets and batch feature extraction for the train / classify / eval commands.
//!
//! A label source is a manifest CSV with a header naming a `path` and a `label` column (other
//! columns are ignored; fields may be quoted; relative paths resolved from the manifest's
//! folder, or the current folder for `-`, standard input), or a directory
//! `DIR/<label>/<images>` (labels and files sorted by name). In a directory, hidden files and
//! files that are not images (by extension) are skipped and counted; `strict` makes them an
//! error instead.

use crate::config::Stereo;
use crate::engine::Extractor;
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// File extensions read as images.
pub const IMAGE_EXTENSIONS: &[&str] = &[
    "png", "jpg", "jpeg", "pgm", "ppm", "pnm", "pbm", "bmp", "tif", "tiff", "webp",
];

/// Whether a path names an image by its extension.
pub fn is_image(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

/// A labelled set: (image path, label) pairs, and the files skipped in a directory.
#[derive(Clone, Debug, Default)]
pub struct Labelled {
    /// The samples, in order.
    pub items: Vec<(PathBuf, String)>,
    /// Files skipped (hidden or not images), with the reason.
    pub skipped: Vec<(PathBuf, &'static str)>,
}

impl Labelled {
    /// The image paths.
    pub fn paths(&self) -> Vec<PathBuf> {
        self.items.iter().map(|(p, _)| p.clone()).collect()
    }
}

/// Reads a manifest CSV or a label directory (module docs). `-` reads a manifest from stdin.
pub fn load_labels(source: &Path, strict: bool) -> Result<Labelled> {
    if source.as_os_str() == "-" {
        let mut text = Vec::new();
        std::io::Read::read_to_end(&mut std::io::stdin(), &mut text)
            .map_err(|e| Error::io("<stdin>", e))?;
        return manifest(&text, source, Path::new("."));
    }
    if source.is_dir() {
        return directory(source, strict);
    }
    let bytes = std::fs::read(source).map_err(|e| Error::io(source, e))?;
    manifest(&bytes, source, source.parent().unwrap_or(Path::new(".")))
}

fn directory(source: &Path, strict: bool) -> Result<Labelled> {
    let mut set = Labelled::default();
    let hidden = |p: &Path| {
        p.file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with('.'))
    };
    for d in read_dir_sorted(source)? {
        if hidden(&d) {
            continue;
        }
        if !d.is_dir() {
            set.skipped.push((d, "not a class folder"));
            continue;
        }
        let label = d
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        for f in read_dir_sorted(&d)? {
            if hidden(&f) {
                set.skipped.push((f, "hidden"));
            } else if !f.is_file() || !is_image(&f) {
                set.skipped.push((f, "not an image"));
            } else {
                set.items.push((f, label.clone()));
            }
        }
    }
    if strict {
        if let Some((p, why)) = set.skipped.first() {
            return Err(Error::invalid(
                "label directory entry",
                p.display(),
                format!("only class folders of images with --strict ({why})"),
            ));
        }
    }
    if set.items.is_empty() {
        return Err(Error::invalid(
            "label directory",
            source.display(),
            "DIR/<label>/<images> with at least one image",
        ));
    }
    Ok(set)
}

fn manifest(bytes: &[u8], source: &Path, base: &Path) -> Result<Labelled> {
    let file = source.display().to_string();
    let bad = |line: Option<u64>, message: String| Error::Config {
        file: file.clone(),
        line: line.map(|l| l as usize),
        message,
    };
    let not_manifest = || {
        bad(
            None,
            "not a manifest: expected a CSV file with a header naming path and label columns, or a folder of class folders".into(),
        )
    };
    if std::str::from_utf8(bytes).is_err() {
        return Err(not_manifest());
    }
    let mut rdr = csv::ReaderBuilder::new()
        .flexible(false)
        .trim(csv::Trim::All)
        .from_reader(bytes);
    let headers = rdr.headers().map_err(|_| not_manifest())?.clone();
    let col = |name: &str| headers.iter().position(|h| h == name);
    let (Some(pc), Some(lc)) = (col("path"), col("label")) else {
        return Err(bad(
            Some(1),
            format!(
                "header {:?}: expected columns named path and label",
                headers.iter().collect::<Vec<_>>().join(",")
            ),
        ));
    };
    let mut set = Labelled::default();
    for rec in rdr.records() {
        let rec = rec.map_err(|e| {
            let line = e.position().map(|p| p.line());
            bad(line, format!("not a CSV row: {e}"))
        })?;
        let line = rec.position().map(|p| p.line());
        let (p, label) = (rec.get(pc).unwrap_or(""), rec.get(lc).unwrap_or(""));
        if p.is_empty() || label.is_empty() {
            return Err(bad(line, "empty path or label".into()));
        }
        set.items.push((base.join(p), label.to_string()));
    }
    if set.items.is_empty() {
        return Err(bad(Some(2), "no samples after the header".into()));
    }
    Ok(set)
}

fn read_dir_sorted(d: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(d)
        .map_err(|e| Error::io(d, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    v.sort();
    Ok(v)
}

/// A progress bar on stderr with rate and ETA, drawn only when stderr is a terminal.
pub fn progress(what: &str, total: usize) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() || total < 2 {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total as u64);
    let style =
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} {per_sec} ETA {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("#>-");
    bar.set_style(style);
    bar.set_message(what.to_string());
    bar
}

/// Feature vectors of image files, in order: a chunk of files decoded in parallel while the
/// extractor runs, `shifts` band shifts per image (SPEC §9.1; 0: one sample each). Only mono
/// samples (stereo = "mono") are taken here.
pub fn extract_files(
    ex: &mut Extractor,
    paths: &[PathBuf],
    what: &str,
    shifts: usize,
) -> Result<Vec<ImageSamples>> {
    Ok(extract_flagged(ex, paths, what, shifts)?.0)
}

/// The samples of one image: one vector, or one per band shift (SPEC §9.1).
pub type ImageSamples = Vec<Vec<f64>>;

/// A labelled image kept for training, with its samples.
pub type TrainingImage<'a> = (&'a (PathBuf, String), ImageSamples);

/// Training samples of labelled images: [`extract_flagged`], without the degenerate images
/// (constant frames: their features say nothing about a class, and a class trained on one
/// gets a point far from every real frame), which a warning counts. Returns the images kept,
/// with their samples.
pub fn training_samples<'a>(
    ex: &mut Extractor,
    items: &'a [(PathBuf, String)],
    what: &str,
    shifts: usize,
) -> Result<Vec<TrainingImage<'a>>> {
    let paths: Vec<PathBuf> = items.iter().map(|(p, _)| p.clone()).collect();
    let (samples, degenerate) = extract_flagged(ex, &paths, what, shifts)?;
    let skipped = degenerate.iter().filter(|&&d| d).count();
    if skipped > 0 {
        log::warn!("{skipped} degenerate images are not trained");
    }
    Ok(items
        .iter()
        .zip(samples)
        .zip(degenerate)
        .filter(|(_, d)| !d)
        .map(|(pair, _)| pair)
        .collect())
}

/// [`extract_files`], with per image whether it was degenerate (a band without contrast).
pub fn extract_flagged(
    ex: &mut Extractor,
    paths: &[PathBuf],
    what: &str,
    shifts: usize,
) -> Result<(Vec<ImageSamples>, Vec<bool>)> {
    if ex.config().stereo != Stereo::Mono {
        return Err(Error::invalid(
            "features.stereo",
            ex.config().stereo,
            "mono for labelled image sets (stereo pairs are taken by `vctx features --right`)",
        ));
    }
    let mut out = Vec::with_capacity(paths.len());
    let mut flags = Vec::with_capacity(paths.len());
    let mut degenerate: Vec<&Path> = Vec::new();
    let bar = progress(what, paths.len());
    for chunk in paths.chunks(32) {
        let refs: Vec<&Path> = chunk.iter().map(PathBuf::as_path).collect();
        for (p, img) in chunk.iter().zip(super::io::load_many(&refs)) {
            let img = img?;
            let v = ex
                .extract_shifts(&img, shifts)
                .map_err(|e| e.for_source(&p.display().to_string()))?;
            if ex.degenerate() {
                degenerate.push(p);
            }
            flags.push(ex.degenerate());
            out.push(v);
        }
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    if let Some(first) = degenerate.first() {
        log::warn!(
            "{} of {} images are degenerate (a band without contrast, e.g. a constant frame; first: {}): their features are finite but say little",
            degenerate.len(),
            paths.len(),
            first.display()
        );
    }
    Ok((out, flags))
}

/// [`extract_files`] with one sample per image.
pub fn extract_one_each(
    ex: &mut Extractor,
    paths: &[PathBuf],
    what: &str,
) -> Result<Vec<Vec<f64>>> {
    Ok(extract_files(ex, paths, what, 0)?
        .into_iter()
        .map(|mut v| v.remove(0))
        .collect())
}

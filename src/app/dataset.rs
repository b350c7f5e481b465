//! Labelled image sets and batch feature extraction for the train / classify / eval commands.
//!
//! A label source is a manifest CSV with header `path,label` (relative paths resolved from the
//! manifest's folder) or a directory `DIR/<label>/<images>` (labels and files sorted by name).

use crate::app::io::load_many;
use crate::config::Stereo;
use crate::engine::Extractor;
use crate::error::{Error, Result};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// (image path, label) pairs from a manifest CSV or a label directory.
pub fn load_labels(source: &Path) -> Result<Vec<(PathBuf, String)>> {
    if source.is_dir() {
        let mut out = Vec::new();
        let mut dirs: Vec<PathBuf> = read_dir_sorted(source)?
            .into_iter()
            .filter(|p| p.is_dir())
            .collect();
        dirs.sort();
        for d in dirs {
            let label = d
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            for f in read_dir_sorted(&d)? {
                if f.is_file() {
                    out.push((f, label.clone()));
                }
            }
        }
        if out.is_empty() {
            return Err(Error::invalid(
                "label directory",
                source.display(),
                "DIR/<label>/<images> with at least one image",
            ));
        }
        return Ok(out);
    }
    let text = std::fs::read_to_string(source).map_err(|e| Error::io(source, e))?;
    let base = source.parent().unwrap_or(Path::new("."));
    let bad = |line: usize, message: String| Error::Config {
        file: source.display().to_string(),
        line: Some(line),
        message,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    match lines.next() {
        Some((_, h)) if h.trim() == "path,label" => {}
        Some((i, h)) => return Err(bad(i + 1, format!("header {h:?}: expected \"path,label\""))),
        None => {
            return Err(bad(
                1,
                "empty manifest: expected a header \"path,label\"".into(),
            ))
        }
    }
    let mut out = Vec::new();
    for (i, l) in lines {
        let (p, label) = l
            .rsplit_once(',')
            .ok_or_else(|| bad(i + 1, format!("{l:?}: expected path,label")))?;
        let (p, label) = (p.trim().trim_matches('"'), label.trim());
        if p.is_empty() || label.is_empty() {
            return Err(bad(i + 1, format!("{l:?}: empty path or label")));
        }
        out.push((base.join(p), label.to_string()));
    }
    if out.is_empty() {
        return Err(bad(2, "no samples after the header".into()));
    }
    Ok(out)
}

fn read_dir_sorted(d: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(d)
        .map_err(|e| Error::io(d, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    v.sort();
    Ok(v)
}

/// A progress line on stderr, shown only when stderr is a terminal.
pub struct Progress {
    what: &'static str,
    total: usize,
    done: usize,
    show: bool,
}

impl Progress {
    /// A progress display for `total` items of `what`.
    pub fn new(what: &'static str, total: usize) -> Progress {
        Progress {
            what,
            total,
            done: 0,
            show: std::io::stderr().is_terminal() && total > 16,
        }
    }

    /// Counts `n` more items done.
    pub fn step(&mut self, n: usize) {
        self.done += n;
        if self.show {
            let w = 30 * self.done / self.total.max(1);
            eprint!(
                "\r{} [{}{}] {}/{}",
                self.what,
                "#".repeat(w),
                " ".repeat(30 - w),
                self.done,
                self.total
            );
            if self.done >= self.total {
                eprintln!();
            }
        }
    }
}

/// Feature vectors of image files, in order, decoding a chunk of files in parallel while the
/// extractor runs. Only mono samples (stereo = "mono") are taken here.
pub fn extract_files(
    ex: &mut Extractor,
    paths: &[PathBuf],
    what: &'static str,
) -> Result<Vec<Vec<f64>>> {
    if ex.config().stereo != Stereo::Mono {
        return Err(Error::invalid(
            "features.stereo",
            ex.config().stereo,
            "mono for labelled image sets (stereo pairs are taken by `vctx features --right`)",
        ));
    }
    let mut out = Vec::with_capacity(paths.len());
    let mut progress = Progress::new(what, paths.len());
    for chunk in paths.chunks(32) {
        let refs: Vec<&Path> = chunk.iter().map(PathBuf::as_path).collect();
        for (p, img) in chunk.iter().zip(load_many(&refs)) {
            let img = img?;
            let v = ex
                .extract(&img)
                .map_err(|e| e.for_source(&p.display().to_string()))?;
            out.push(v);
        }
        progress.step(chunk.len());
    }
    Ok(out)
}

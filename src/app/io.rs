//! File-level helpers shared by the commands: path lists, CSV output written atomically or to
//! stdout, parallel decoding. A path of `-` is standard input (lists, images) or standard
//! output (outputs).

use crate::error::{Error, Result};
use crate::image::{decode_gray_with, load_gray_with, Limits};
use crate::plane::Plane;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::RwLock;

/// The limits every image file the command line reads is decoded under: the defaults until
/// the command sets its own (`[input]` of `--config`, `--max-pixels`, `--lenient`) with
/// [`set_input_limits`]. One setting for the whole process, as a command reads its images
/// under one policy wherever it reads them.
static INPUT_LIMITS: RwLock<Option<Limits>> = RwLock::new(None);

/// Sets the limits of [`load`] and [`load_many`]: one setting for the whole process.
pub fn set_input_limits(limits: Limits) {
    *INPUT_LIMITS.write().unwrap_or_else(|e| e.into_inner()) = Some(limits);
}

/// The limits images are read under now.
pub fn input_limits() -> Limits {
    INPUT_LIMITS
        .read()
        .unwrap_or_else(|e| e.into_inner())
        .unwrap_or_default()
}

pub use crate::service::logs::{csv_field, fmt_f64};

/// Whether a path is `-` (standard input or output).
pub fn is_dash(p: &Path) -> bool {
    p.as_os_str() == "-"
}

/// Reads a list file (`-`: stdin): one path per line; blank lines and `#` comments skipped;
/// relative paths are taken as written (relative to the current folder, like paths on the
/// command line).
pub fn read_list(path: &Path) -> Result<Vec<PathBuf>> {
    let text = if is_dash(path) {
        std::io::read_to_string(std::io::stdin()).map_err(|e| Error::io("<stdin>", e))?
    } else {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        String::from_utf8(bytes).map_err(|_| {
            Error::invalid(
                "list",
                path.display(),
                "a text file with one image path per line",
            )
        })?
    };
    Ok(text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(PathBuf::from)
        .collect())
}

/// Parses a frame size `WIDTHxHEIGHT` (for clap).
pub fn parse_size(s: &str) -> std::result::Result<(usize, usize), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}` is not WIDTHxHEIGHT"))?;
    let w = w.parse().map_err(|_| format!("`{w}` is not a width"))?;
    let h = h.parse().map_err(|_| format!("`{h}` is not a height"))?;
    Ok((w, h))
}

/// One CSV row: a name then values.
pub fn row(name: &str, values: &[f64]) -> String {
    let mut line = csv_field(name);
    for v in values {
        line.push(',');
        line.push_str(&fmt_f64(*v));
    }
    line.push('\n');
    line
}

/// Decodes an image file (`-`: the bytes of standard input) under [`input_limits`].
pub fn load(path: &Path) -> Result<Plane> {
    let limits = input_limits();
    if is_dash(path) {
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(
            &mut std::io::Read::take(std::io::stdin(), limits.max_bytes.saturating_add(1)),
            &mut bytes,
        )
        .map_err(|e| Error::io("<stdin>", e))?;
        if bytes.len() as u64 > limits.max_bytes {
            return Err(Error::Limit {
                what: "image on standard input".into(),
                value: bytes.len() as u64,
                limit: limits.max_bytes,
                key: "input.max_image_bytes".into(),
            });
        }
        return decode_gray_with(&bytes, &limits).map_err(|e| e.for_source("<stdin>"));
    }
    load_gray_with(path, &limits)
}

/// Decodes images in parallel (decoding is the slow part of a file-based run), keeping order.
pub fn load_many(paths: &[&Path]) -> Vec<Result<Plane>> {
    paths.par_iter().map(|p| load(p)).collect()
}

/// Where a command's text output goes: a file, written atomically once complete (so a failure
/// never leaves a partial file), or standard output (`None` or `-`), written as it comes.
pub struct Output {
    path: Option<PathBuf>,
    text: String,
    written: usize,
}

impl Output {
    /// The output for `--output` (None or `-`: stdout).
    pub fn new(path: Option<&Path>) -> Output {
        Output {
            path: path.filter(|p| !is_dash(p)).map(Path::to_path_buf),
            text: String::new(),
            written: 0,
        }
    }

    /// Appends text (sent on to stdout at once when that is the output).
    pub fn push(&mut self, s: &str) -> Result<()> {
        self.text.push_str(s);
        if self.path.is_none() && self.text.len() > 1 << 16 {
            self.flush_stdout()?;
        }
        Ok(())
    }

    fn flush_stdout(&mut self) -> Result<()> {
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        out.write_all(self.text.as_bytes())
            .and_then(|_| out.flush())
            .map_err(|e| Error::io("<stdout>", e))?;
        self.written += self.text.len();
        self.text.clear();
        Ok(())
    }

    /// Finishes: the file is written atomically (or the rest goes to stdout). Returns the
    /// file's path when there is one, for a confirmation line.
    pub fn finish(mut self) -> Result<Option<PathBuf>> {
        match self.path.take() {
            Some(p) => {
                crate::write_atomic(&p, self.text.as_bytes())?;
                Ok(Some(p))
            }
            None => {
                self.flush_stdout()?;
                Ok(None)
            }
        }
    }
}

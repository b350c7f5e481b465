//! File-level helpers shared by the commands: path lists, CSV output, parallel decoding.

use crate::error::{Error, Result};
use crate::image::load_gray;
use crate::plane::Plane;
use rayon::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Reads a list file: one path per line; blank lines and `#` comments skipped; relative paths
/// are taken as written (relative to the current folder, like paths on the command line).
pub fn read_list(path: &Path) -> Result<Vec<PathBuf>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    Ok(text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(PathBuf::from)
        .collect())
}

pub use crate::service::logs::{csv_field, fmt_f64};

/// Writes one CSV row: a name then values.
pub fn write_row(out: &mut dyn Write, name: &str, values: &[f64]) -> std::io::Result<()> {
    let mut line = csv_field(name);
    for v in values {
        line.push(',');
        line.push_str(&fmt_f64(*v));
    }
    line.push('\n');
    out.write_all(line.as_bytes())
}

/// Decodes images in parallel (decoding is the slow part of a file-based run), keeping order.
pub fn load_many(paths: &[&Path]) -> Vec<Result<Plane>> {
    paths.par_iter().map(|p| load_gray(p)).collect()
}

/// Opens the output: a file (created or truncated) or stdout.
pub fn open_output(path: Option<&Path>) -> Result<Box<dyn Write>> {
    Ok(match path {
        Some(p) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(p).map_err(|e| Error::io(p, e))?,
        )),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    })
}

//! The legacy append-only logs of SPEC §8 (`logfile`, `save_distances`, `save_features`).
//!
//! Formats (CSV lines, no header, since the files are appended to across runs):
//! - `logfile`: `unix_time,mode,source,class,new,distance` — one line per decision.
//! - `save_distances`: `source,name=distance,...` — the distance vector, each entry named by its
//!   class, since the class list can grow between lines.
//! - `save_features`: `source,f0,f1,...` — the feature vector in shortest round-trip form.

use crate::config::FilesConfig;
use crate::error::{Error, Result};
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A CSV field: control characters (newlines included) written as `\u{..}` escapes, so one
/// record is always one line whatever a name holds, then quoted when it holds a comma or quote.
pub fn csv_field(s: &str) -> String {
    let clean: String = if s.chars().any(char::is_control) {
        s.chars()
            .map(|c| match c {
                c if c.is_control() => c.escape_unicode().to_string(),
                c => c.to_string(),
            })
            .collect()
    } else {
        s.to_string()
    };
    if clean.contains([',', '"']) {
        format!("\"{}\"", clean.replace('"', "\"\""))
    } else {
        clean
    }
}

/// Formats a value in Rust's shortest round-trip form (`{:?}`: `0.25`, `1e-7`, `3.0`).
pub fn fmt_f64(v: f64) -> String {
    format!("{v:?}")
}

struct Log {
    path: PathBuf,
    file: File,
}

impl Log {
    fn open(path: &Path) -> Result<Log> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| Error::io(path, e))?;
        Ok(Log {
            path: path.to_path_buf(),
            file,
        })
    }

    /// One whole line per write call, so concurrent appenders never interleave within a line.
    fn line(&mut self, line: String) -> Result<()> {
        self.file
            .write_all(line.as_bytes())
            .map_err(|e| Error::io(&self.path, e))
    }
}

/// The configured logs (each optional).
#[derive(Default)]
pub struct Logs {
    decisions: Option<Log>,
    distances: Option<Log>,
    features: Option<Log>,
}

impl Logs {
    /// Opens (creating, appending) the logs a configuration names.
    pub fn open(files: &FilesConfig) -> Result<Logs> {
        let open = |p: &Option<PathBuf>| p.as_deref().map(Log::open).transpose();
        Ok(Logs {
            decisions: open(&files.logfile)?,
            distances: open(&files.save_distances)?,
            features: open(&files.save_features)?,
        })
    }

    /// Whether any log is configured.
    pub fn any(&self) -> bool {
        self.decisions.is_some() || self.distances.is_some() || self.features.is_some()
    }

    /// Logs a decision: `mode` is classify, cluster, train or train_new.
    pub fn decision(
        &mut self,
        mode: &str,
        source: &str,
        class: &str,
        new: bool,
        distance: f64,
    ) -> Result<()> {
        if let Some(l) = &mut self.decisions {
            let t = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64());
            l.line(format!(
                "{t:.3},{mode},{},{},{new},{}\n",
                csv_field(source),
                csv_field(class),
                fmt_f64(distance)
            ))?;
        }
        Ok(())
    }

    /// Logs a distance vector, each entry named by its class.
    pub fn distances(&mut self, source: &str, names: &[String], d: &[f64]) -> Result<()> {
        if let Some(l) = &mut self.distances {
            let mut line = csv_field(source);
            for (n, v) in names.iter().zip(d) {
                line.push(',');
                line.push_str(&csv_field(&format!("{n}={}", fmt_f64(*v))));
            }
            line.push('\n');
            l.line(line)?;
        }
        Ok(())
    }

    /// Logs a feature vector.
    pub fn features(&mut self, source: &str, x: &[f64]) -> Result<()> {
        if let Some(l) = &mut self.features {
            let mut line = csv_field(source);
            for v in x {
                line.push(',');
                line.push_str(&fmt_f64(*v));
            }
            line.push('\n');
            l.line(line)?;
        }
        Ok(())
    }
}

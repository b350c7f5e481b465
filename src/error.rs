//! The crate's one error type. Every variant names what was wrong (the file, key or value) and,
//! where there is a choice, what is accepted, so the CLI can print it as one clear line.

use std::path::PathBuf;

/// Errors of every vctx stage.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// The file is not an image the `image` crate can decode (corrupt, truncated, unknown format).
    #[error("{path}: cannot decode image: {message}")]
    Decode { path: PathBuf, message: String },

    /// The image is smaller than the configured pyramid needs (SPEC §1).
    #[error(
        "{source_name}: image is {width}x{height} but this configuration ({what}) needs at least \
         {min_width}x{min_height}"
    )]
    ImageTooSmall {
        source_name: String,
        width: usize,
        height: usize,
        min_width: usize,
        min_height: usize,
        what: String,
    },

    /// A configuration file could not be parsed, has an unknown key or a bad value.
    #[error("{file}{}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Config {
        file: String,
        line: Option<usize>,
        message: String,
    },

    /// The GPU engine cannot run: no adapter, a device limit, a device error.
    #[error("GPU: {0}")]
    Gpu(String),

    /// A value given to the library or CLI is out of range.
    #[error("invalid {name} = {value}: accepted {accepted}")]
    InvalidValue {
        name: String,
        value: String,
        accepted: String,
    },

    /// A buffer handed to the library has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        what: String,
        expected: usize,
        got: usize,
    },

    /// A left/right stereo pair whose images differ in size, or a pair where one is missing.
    #[error("stereo pair {left} / {right}: {message}")]
    Stereo {
        left: String,
        right: String,
        message: String,
    },

    /// The classifier cannot do what was asked with what it was trained on.
    #[error("{0}")]
    Classifier(String),

    /// A model file is corrupt, truncated, of another version or does not fit its use.
    #[error("{path}: {message}")]
    Model { path: PathBuf, message: String },

    /// A feature vector or intermediate value is NaN or infinite.
    #[error("{source_name}: {message}")]
    NonFinite {
        source_name: String,
        message: String,
    },
}

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// A value out of range: what it is, what it was, what is accepted.
    pub fn invalid(
        name: impl Into<String>,
        value: impl ToString,
        accepted: impl Into<String>,
    ) -> Self {
        Error::InvalidValue {
            name: name.into(),
            value: value.to_string(),
            accepted: accepted.into(),
        }
    }
}

impl Error {
    /// Names the image an extraction error is about (the library calls it "image").
    pub fn for_source(self, name: &str) -> Self {
        match self {
            Error::ImageTooSmall {
                width,
                height,
                min_width,
                min_height,
                what,
                ..
            } => Error::ImageTooSmall {
                source_name: name.to_string(),
                width,
                height,
                min_width,
                min_height,
                what,
            },
            Error::NonFinite { message, .. } => Error::NonFinite {
                source_name: name.to_string(),
                message,
            },
            other => other,
        }
    }
}

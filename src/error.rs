//! The crate's one error type. Every variant names what was wrong (the file, key or value) and,
//! where there is a choice, what is accepted, so the CLI can print it as one clear line.

use std::path::PathBuf;

/// Errors of every vctx stage. Non-exhaustive: new stages bring new variants.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },

    /// Not an image the `image` crate can decode (corrupt, truncated, unknown format, or
    /// larger than the decoder's limits).
    #[error("{source_name}: cannot decode image: {message}")]
    Decode {
        /// The file or request the bytes came from.
        source_name: String,
        /// What is wrong.
        message: String,
    },

    /// An option or combination that this vctx does not support (yet): said, never ignored.
    #[error("{what} is not supported: {why}")]
    Unsupported {
        /// The option.
        what: String,
        /// Why, and what to use instead.
        why: String,
    },

    /// A size or count above a configured limit (request line, image bytes, decoded pixels,
    /// connections): `key` names the setting that raises it.
    #[error("{what} is {value}, above the limit of {limit} ({key})")]
    Limit {
        /// What was measured.
        what: String,
        /// Its value.
        value: u64,
        /// The limit.
        limit: u64,
        /// The configuration key or option that sets the limit.
        key: String,
    },

    /// A file the service may not read: outside its root, not a regular file, or file access
    /// not enabled.
    #[error("{path}: refused: {reason}")]
    Refused {
        /// The path as requested.
        path: String,
        /// Why.
        reason: String,
    },

    /// A class name that the model does not have.
    #[error("unknown class {name:?}: {hint}")]
    UnknownClass {
        /// The name.
        name: String,
        /// What to do instead.
        hint: String,
    },

    /// The image is smaller than the configured pyramid needs (SPEC §1).
    #[error(
        "{source_name}: image is {width}x{height} but this configuration ({what}) needs at least \
         {min_width}x{min_height}"
    )]
    ImageTooSmall {
        /// The image.
        source_name: String,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// The smallest width accepted.
        min_width: usize,
        /// The smallest height accepted.
        min_height: usize,
        /// The settings that decide the size.
        what: String,
    },

    /// A configuration file could not be parsed, has an unknown key or a bad value.
    #[error("{file}{}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Config {
        /// The file (or a name for text from elsewhere).
        file: String,
        /// The line, where known.
        line: Option<usize>,
        /// What is wrong and what is accepted.
        message: String,
    },

    /// The GPU engine cannot run: no adapter, a device limit, a device error.
    #[error("GPU: {0}")]
    Gpu(String),

    /// The ROS 2 node cannot run: the DDS participant, a topic, a publication.
    #[error("ROS 2: {0}")]
    Ros2(String),

    /// A value given to the library or CLI is out of range.
    #[error("invalid {name} = {value}: accepted {accepted}")]
    InvalidValue {
        /// The setting or argument.
        name: String,
        /// The value given.
        value: String,
        /// What is accepted.
        accepted: String,
    },

    /// A buffer handed to the library has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        /// The buffer.
        what: String,
        /// The length expected.
        expected: usize,
        /// The length given.
        got: usize,
    },

    /// A left/right stereo pair whose images differ in size, or a pair where one is missing.
    #[error("stereo pair {left} / {right}: {message}")]
    Stereo {
        /// The left image.
        left: String,
        /// The right image.
        right: String,
        /// What is wrong.
        message: String,
    },

    /// The classifier cannot do what was asked with what it was trained on.
    #[error("{0}")]
    Classifier(String),

    /// A model file is corrupt, truncated, of another version or does not fit its use.
    #[error("{path}: {message}")]
    Model {
        /// The model file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },

    /// A feature vector or intermediate value is NaN or infinite.
    #[error("{source_name}: {message}")]
    NonFinite {
        /// The image, sample or stage.
        source_name: String,
        /// What is not finite.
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
            Error::Decode { message, .. } => Error::Decode {
                source_name: name.to_string(),
                message,
            },
            other => other,
        }
    }
}

//! The request protocol: one JSON object per line, one JSON response line each.
//!
//! A request names its frame in one of three ways:
//! - `"image": PATH`, an image file (only where the service allows files: see
//!   [`super::input::Files`]);
//! - `"frame": {"width", "height", "encoding", "step", "data"}`, the pixels inline in base64,
//!   with the field names and encodings of ROS's `sensor_msgs/Image` as rosbridge sends it
//!   (`mono8`, `mono16`, `rgb8`, `bgr8`, `rgba8`, `bgra8`; `step`, the bytes per row, optional
//!   when rows are packed; `is_bigendian` for mono16);
//! - the same `"frame"` object with `"bytes": N` instead of `"data"`: the N raw bytes follow
//!   the request's newline on the same stream (no base64: the fast form).
//!
//! `right` (or `right_frame`) takes the same forms for a stereo model's right image.
//! Lines are read with a length limit and need not be UTF-8: a bad line gets an `ok: false`
//! answer and the stream goes on at the next newline.

use crate::error::{Error, Result};
use serde::Deserialize;
use serde_json::Value;
use std::io::BufRead;

/// One request line.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Request {
    /// Echoed in the response.
    #[serde(default)]
    pub id: Value,
    /// classify | cluster | train | train_new | save | stats.
    pub mode: String,
    /// An image file.
    pub image: Option<String>,
    /// The right image file of a stereo pair.
    pub right: Option<String>,
    /// The frame inline (or raw bytes after the line).
    pub frame: Option<FrameSpec>,
    /// The right frame of a stereo pair.
    pub right_frame: Option<FrameSpec>,
    /// The class of `train` (and the name of `train_new`).
    pub class: Option<String>,
    /// classify: apply the novelty test; a novel frame gets class `unknown`.
    #[serde(default)]
    pub reject: bool,
}

/// A frame in a request, as ROS's `sensor_msgs/Image`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameSpec {
    /// Pixels per row.
    pub width: u64,
    /// Rows.
    pub height: u64,
    /// mono8, mono16, rgb8, bgr8, rgba8 or bgra8 (32FC1 and 64FC1 too).
    pub encoding: String,
    /// Bytes per row (default: packed rows).
    pub step: Option<u64>,
    /// mono16 and float values in big-endian byte order.
    #[serde(default)]
    pub is_bigendian: bool,
    /// The pixels in base64.
    pub data: Option<String>,
    /// The number of raw bytes that follow the request line.
    pub bytes: Option<u64>,
}

impl Request {
    /// The raw bytes that follow the line: the frame's, then the right frame's.
    pub fn trailing_bytes(&self) -> u64 {
        let n = |f: &Option<FrameSpec>| f.as_ref().and_then(|f| f.bytes).unwrap_or(0);
        n(&self.frame).saturating_add(n(&self.right_frame))
    }

    /// Checks the request's raw frames before their bytes are read: each frame has either
    /// `data` or `bytes` (not both), a `bytes` count that is exactly its rows of `step` bytes
    /// (ROS's `step` x `height`) and at most `max_bytes`. On an error the caller skips
    /// [`Self::trailing_bytes`], so the stream stays in step.
    pub fn check_raw(&self, max_bytes: u64) -> Result<()> {
        for f in [&self.frame, &self.right_frame].into_iter().flatten() {
            let Some(n) = f.bytes else { continue };
            if f.data.is_some() {
                return Err(Error::invalid(
                    "frame",
                    "both data and bytes",
                    "either \"data\" (base64) or \"bytes\": N (N raw bytes after the line)",
                ));
            }
            if n > max_bytes {
                return Err(Error::Limit {
                    what: format!("raw frame of {n} bytes"),
                    value: n,
                    limit: max_bytes,
                    key: "input.max_image_bytes".into(),
                });
            }
            let want = f.raw_len()?;
            if n != want {
                return Err(Error::invalid(
                    "frame bytes",
                    n,
                    format!(
                        "exactly {want} bytes for the {}x{} {} frame: {} rows of {} bytes",
                        f.width,
                        f.height,
                        f.encoding,
                        f.height,
                        f.step_bytes()?
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl FrameSpec {
    /// Bytes per row: `step`, or packed rows (width x channels x value bytes) without it.
    pub fn step_bytes(&self) -> Result<u64> {
        let enc = crate::frame::Encoding::parse(&self.encoding)?;
        let vb = enc.value_bytes() as u64;
        let row = self
            .width
            .checked_mul(enc.channels() as u64 * vb)
            .ok_or_else(|| Error::invalid("frame width", self.width, "a frame that fits memory"))?;
        let step = self.step.unwrap_or(row);
        if step < row || !step.is_multiple_of(vb) {
            return Err(Error::invalid(
                "frame step",
                step,
                format!("at least {row} bytes per row (width x channels x value bytes), a multiple of {vb}"),
            ));
        }
        Ok(step)
    }

    /// The frame's byte count: `step` x `height` (ROS's `data` length).
    pub fn raw_len(&self) -> Result<u64> {
        self.step_bytes()?
            .checked_mul(self.height)
            .ok_or_else(|| Error::invalid("frame height", self.height, "a frame that fits memory"))
    }
}

/// The modes a request may name.
pub const MODES: &[&str] = &["classify", "cluster", "train", "train_new", "save", "stats"];

/// What reading one line gave.
#[derive(Debug)]
pub enum Line {
    /// A line (without its newline), not yet checked for UTF-8.
    Bytes(Vec<u8>),
    /// A line longer than the limit: skipped up to and including its newline.
    TooLong(u64),
    /// The end of the stream.
    Eof,
}

/// Reads one line of at most `max` bytes into `buf` (reused). A longer line is consumed up to
/// its newline without being stored, so the stream is in step again for the next request.
pub fn read_line(input: &mut impl BufRead, max: u64, buf: &mut Vec<u8>) -> std::io::Result<Line> {
    buf.clear();
    let mut total: u64 = 0;
    let mut over = false;
    loop {
        let chunk = match input.fill_buf() {
            Ok(c) => c,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(e),
        };
        if chunk.is_empty() {
            return Ok(match (total, over) {
                (0, _) => Line::Eof,
                (_, true) => Line::TooLong(total),
                _ => Line::Bytes(std::mem::take(buf)),
            });
        }
        let (part, done) = match chunk.iter().position(|&b| b == b'\n') {
            Some(i) => (&chunk[..i], Some(i + 1)),
            None => (chunk, None),
        };
        total += part.len() as u64;
        if !over && total > max {
            over = true;
            buf.clear();
        }
        if !over {
            buf.extend_from_slice(part);
        }
        let used = done.unwrap_or(chunk.len());
        input.consume(used);
        if done.is_some() {
            return Ok(if over {
                Line::TooLong(total)
            } else {
                Line::Bytes(std::mem::take(buf))
            });
        }
    }
}

/// Parses a request line. An error still carries the request's id when the line is JSON with
/// one, so the answer can echo it.
pub fn parse(line: &[u8]) -> std::result::Result<Request, Box<(Value, Error)>> {
    let text = std::str::from_utf8(line).map_err(|e| {
        Box::new((
            Value::Null,
            Error::invalid("request", "not UTF-8", format!("a UTF-8 JSON line ({e})")),
        ))
    })?;
    serde_json::from_str::<Request>(text).map_err(|e| {
        let id = serde_json::from_str::<Value>(text)
            .ok()
            .and_then(|v| v.get("id").cloned())
            .unwrap_or(Value::Null);
        Box::new((
            id,
            Error::invalid("request", "malformed", format!("a JSON request line ({e})")),
        ))
    })
}

/// Reads and drops `n` bytes (the raw bytes of a refused request), so the stream stays in step.
pub fn skip(input: &mut impl BufRead, mut n: u64) -> std::io::Result<()> {
    while n > 0 {
        let chunk = input.fill_buf()?;
        if chunk.is_empty() {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        let k = (chunk.len() as u64).min(n) as usize;
        input.consume(k);
        n -= k as u64;
    }
    Ok(())
}

/// Reads exactly `n` raw bytes after a request line.
pub fn read_bytes(input: &mut impl BufRead, n: usize) -> std::io::Result<Vec<u8>> {
    let mut v = vec![0u8; n];
    input.read_exact(&mut v)?;
    Ok(v)
}

/// The error of a line over the limit.
pub fn too_long(len: u64, max: u64) -> Error {
    Error::Limit {
        what: "request line".into(),
        value: len,
        limit: max,
        key: "service.max_line_bytes".into(),
    }
}

/// Checks a request's mode (the error lists the modes).
pub fn check_mode(mode: &str) -> Result<()> {
    if MODES.contains(&mode) {
        Ok(())
    } else {
        Err(Error::invalid("mode", mode, MODES.join(" | ")))
    }
}

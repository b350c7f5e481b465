//! Where a request's pixels come from, under the service's limits: image files only inside
//! the configured root (or anywhere, when the operator allows it), never a FIFO, device or
//! folder, never past a byte cap; inline and raw frames checked against the pixel cap before
//! anything is allocated for them.

use super::protocol::FrameSpec;
use crate::config::ServiceConfig;
use crate::error::{Error, Result};
use crate::frame::{Encoding, Frame, Pixels};
use base64::Engine as _;
use std::path::{Path, PathBuf};

/// The service's file access: inside `root` (canonical), or any path with `allow_any`, or none.
#[derive(Clone, Debug)]
pub struct Files {
    root: Option<PathBuf>,
    allow_any: bool,
    max_bytes: u64,
}

impl Files {
    /// The policy of a service configuration (the root must exist and be a folder); files of
    /// more than `max_bytes` are refused.
    pub fn new(cfg: &ServiceConfig, max_bytes: u64) -> Result<Files> {
        let root = match &cfg.root {
            Some(r) => {
                let c = r.canonicalize().map_err(|e| Error::io(r, e))?;
                if !c.is_dir() {
                    return Err(Error::invalid("service.root", r.display(), "a folder"));
                }
                Some(c)
            }
            None => None,
        };
        Ok(Files {
            root,
            allow_any: cfg.allow_any_path,
            max_bytes,
        })
    }

    /// The root, when there is one.
    pub fn root(&self) -> Option<&Path> {
        self.root.as_deref()
    }

    /// Reads the file a request names (the checks, in order: files served at all; inside the
    /// root after resolving `..` and symlinks; a regular file; at most the byte cap).
    ///
    /// Under a root, a relative path is taken from the root and an absolute one as it is;
    /// either is read only when it resolves inside the root. Whatever lies outside, the answer
    /// is the same "refused" whether or not a file exists there; only a path that resolves
    /// inside the root can be answered "not found". With `allow_any_path`, any path is read,
    /// symlinks followed, as the user running the service would.
    pub fn read(&self, requested: &str) -> Result<Vec<u8>> {
        let refused = |reason: &str| Error::Refused {
            path: requested.to_string(),
            reason: reason.to_string(),
        };
        const OUTSIDE: &str = "not inside the service's root";
        let (path, no_follow) = match (&self.root, self.allow_any) {
            (Some(root), _) => {
                let joined = root.join(requested); // an absolute path replaces the root
                match joined.canonicalize() {
                    Ok(c) if c.starts_with(root) => (c, true),
                    Ok(_) => return Err(refused(OUTSIDE)),
                    Err(e) => {
                        // Missing: said so only when the part that exists resolves inside.
                        return match resolved_ancestor(&joined) {
                            Some(a) if a.starts_with(root) => Err(Error::io(requested, e)),
                            _ => Err(refused(OUTSIDE)),
                        };
                    }
                }
            }
            (None, true) => (PathBuf::from(requested), false),
            (None, false) => {
                return Err(refused(
                    "image files are not served: start vctx serve with --root DIR (or --allow-any-path), or send the frame in the request",
                ))
            }
        };
        // Under a root the canonical path has no symlink left: one swapped in since is refused
        // (O_NOFOLLOW), and the file opened is checked to be the one resolved.
        let file = match crate::image::open_nonblocking(&path, no_follow) {
            Ok(f) => f,
            Err(_) if no_follow => return Err(refused(OUTSIDE)),
            Err(e) => return Err(Error::io(requested, e)),
        };
        if let Some(root) = &self.root {
            if let Ok(real) = std::fs::read_link(format!("/proc/self/fd/{}", fd_of(&file))) {
                if !real.starts_with(root) {
                    return Err(refused(OUTSIDE));
                }
            }
        }
        crate::image::read_opened(file, requested, self.max_bytes, "input.max_image_bytes")
    }
}

/// Where the part of `p` that exists resolves, for a path that does not: the canonical form
/// of its deepest entry that exists, or None when that entry is a dangling symlink (whose
/// target, inside or outside, is not looked into) or nothing resolves.
fn resolved_ancestor(p: &Path) -> Option<PathBuf> {
    let deepest = p
        .ancestors()
        .find(|a| std::fs::symlink_metadata(a).is_ok())?;
    deepest.canonicalize().ok()
}

#[cfg(unix)]
fn fd_of(f: &std::fs::File) -> i32 {
    use std::os::unix::io::AsRawFd;
    f.as_raw_fd()
}

#[cfg(not(unix))]
fn fd_of(_: &std::fs::File) -> i32 {
    -1
}

/// A frame's pixels, owned, checked against the limits.
#[derive(Clone, Debug)]
pub struct OwnedFrame {
    width: usize,
    height: usize,
    encoding: Encoding,
    /// Values per row.
    stride: usize,
    data: Data,
}

#[derive(Clone, Debug)]
enum Data {
    U8(Vec<u8>),
    U16(Vec<u16>),
    F32(Vec<f32>),
    F64(Vec<f64>),
}

impl OwnedFrame {
    /// The frame of a request from its spec and bytes (decoded base64, or the raw bytes that
    /// followed the line); `max_pixels` is checked before the bytes are looked at.
    pub fn new(spec: &FrameSpec, bytes: Vec<u8>, max_pixels: u64) -> Result<OwnedFrame> {
        let encoding = Encoding::parse(&spec.encoding)?;
        let pixels = spec.width.saturating_mul(spec.height);
        if spec.width == 0 || spec.height == 0 {
            return Err(Error::invalid(
                "frame size",
                format!("{}x{}", spec.width, spec.height),
                "at least 1x1",
            ));
        }
        if pixels > max_pixels {
            return Err(Error::Limit {
                what: format!("frame {}x{}", spec.width, spec.height),
                value: pixels,
                limit: max_pixels,
                key: "input.max_pixels".into(),
            });
        }
        let (w, h) = (spec.width as usize, spec.height as usize);
        let vb = encoding.value_bytes();
        let row = w * encoding.channels() * vb;
        let step = spec.step.map_or(row, |s| s as usize);
        if step < row || !step.is_multiple_of(vb) {
            return Err(Error::invalid(
                "frame step",
                step,
                format!("at least {row} bytes per row (width x channels x value bytes), a multiple of {vb}"),
            ));
        }
        let need = step * (h - 1) + row;
        if bytes.len() < need {
            return Err(Error::Length {
                what: format!("bytes of the {w}x{h} {encoding} frame (step {step})"),
                expected: step * h,
                got: bytes.len(),
            });
        }
        let big = spec.is_bigendian;
        let data = match vb {
            1 => Data::U8(bytes),
            2 => Data::U16(
                bytes
                    .chunks_exact(2)
                    .map(|b| match big {
                        true => u16::from_be_bytes([b[0], b[1]]),
                        false => u16::from_le_bytes([b[0], b[1]]),
                    })
                    .collect(),
            ),
            4 => Data::F32(
                bytes
                    .chunks_exact(4)
                    .map(|b| {
                        let a = [b[0], b[1], b[2], b[3]];
                        if big {
                            f32::from_be_bytes(a)
                        } else {
                            f32::from_le_bytes(a)
                        }
                    })
                    .collect(),
            ),
            _ => Data::F64(
                bytes
                    .chunks_exact(8)
                    .map(|b| {
                        let a: [u8; 8] = b.try_into().expect("8 bytes");
                        if big {
                            f64::from_be_bytes(a)
                        } else {
                            f64::from_le_bytes(a)
                        }
                    })
                    .collect(),
            ),
        };
        Ok(OwnedFrame {
            width: w,
            height: h,
            encoding,
            stride: step / vb,
            data,
        })
    }

    /// The frame's bytes from a request: base64 `data`, or the raw bytes read after the line.
    pub fn bytes_of(spec: &FrameSpec, raw: Option<Vec<u8>>) -> Result<Vec<u8>> {
        match (&spec.data, raw) {
            (Some(d), None) => base64::engine::general_purpose::STANDARD
                .decode(d)
                .map_err(|e| {
                    Error::invalid("frame data", "not base64", format!("base64 pixels ({e})"))
                }),
            (None, Some(r)) => Ok(r),
            _ => Err(Error::invalid(
                "frame",
                "both or neither of data and bytes",
                "either \"data\" (base64) or \"bytes\": N (N raw bytes after the line)",
            )),
        }
    }

    /// A view of the pixels.
    pub fn frame(&self) -> Result<Frame<'_>> {
        let px = match &self.data {
            Data::U8(v) => Pixels::U8(v),
            Data::U16(v) => Pixels::U16(v),
            Data::F32(v) => Pixels::F32(v),
            Data::F64(v) => Pixels::F64(v),
        };
        Frame::new(self.width, self.height, self.stride, self.encoding, px)
    }
}

//! Image input (SPEC §1): decode any format the `image` crate reads, convert colour to gray with
//! its luma conversion, scale 8-bit values by 1/255 and 16-bit values by 1/65535.
//!
//! Every image is read under [`Limits`] (`[input]`, SPEC §8): only regular files (never a
//! FIFO, device or folder, which could block or never end), at most `max_image_bytes` bytes,
//! at most `max_pixels` pixels (checked from the header, before any pixel buffer exists), and
//! a truncated image is an error unless `lenient`.

use crate::error::{Error, Result};
use crate::plane::Plane;
use image::{DynamicImage, ImageReader};
use std::io::{Cursor, Read};
use std::path::Path;

/// The limits every image is read under (the `[input]` section; the CLI's `--max-pixels`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Most pixels of a decoded image.
    pub max_pixels: u64,
    /// Largest image file (or raw frame) in bytes.
    pub max_bytes: u64,
    /// Decode truncated images (the missing part comes out gray) instead of refusing them.
    pub lenient: bool,
}

/// Default `max_pixels`: 4096 x 4096, eight 1080p frames' worth.
pub const DEFAULT_MAX_PIXELS: u64 = 4096 * 4096;
/// Default `max_image_bytes`: 64 MiB (an uncompressed 4096 x 4096 RGBA image).
pub const DEFAULT_MAX_BYTES: u64 = 64 << 20;

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_pixels: DEFAULT_MAX_PIXELS,
            max_bytes: DEFAULT_MAX_BYTES,
            lenient: false,
        }
    }
}

impl Limits {
    /// Refuses `width` x `height` (`what` names the image) when it has more than
    /// `max_pixels` pixels; `key` names the setting in the error.
    pub fn check_pixels(&self, what: &str, width: u64, height: u64, key: &str) -> Result<()> {
        let pixels = width.saturating_mul(height);
        if pixels > self.max_pixels {
            return Err(Error::Limit {
                what: format!("{what} {width}x{height} ({pixels} pixels)"),
                value: pixels,
                limit: self.max_pixels,
                key: key.into(),
            });
        }
        Ok(())
    }
}

/// Decodes an image file into a gray plane with values in [0, 1], under the default limits.
pub fn load_gray(path: &Path) -> Result<Plane> {
    load_gray_with(path, &Limits::default())
}

/// Decodes an image file into a gray plane under `limits` (module docs).
pub fn load_gray_with(path: &Path, limits: &Limits) -> Result<Plane> {
    let shown = path.display().to_string();
    let bytes = read_file(path, limits.max_bytes, "input.max_image_bytes")?;
    decode_gray_with(&bytes, limits).map_err(|e| e.for_source(&shown))
}

/// The bytes of an image file: a regular file (opened without blocking, so a FIFO is refused,
/// not waited on), of at most `max_bytes` (checked on the open file, then while reading, so a
/// file that grows is cut off); `key` names the limit's setting in the error.
pub fn read_file(path: &Path, max_bytes: u64, key: &str) -> Result<Vec<u8>> {
    let file = open_nonblocking(path, false).map_err(|e| Error::io(path, e))?;
    read_opened(file, &path.display().to_string(), max_bytes, key)
}

/// [`read_file`] on a file already opened (the service opens its own, without following a
/// final symlink under a root); `shown` names it in errors.
pub(crate) fn read_opened(
    mut file: std::fs::File,
    shown: &str,
    max_bytes: u64,
    key: &str,
) -> Result<Vec<u8>> {
    let meta = file.metadata().map_err(|e| Error::io(shown, e))?;
    if !meta.is_file() {
        return Err(Error::Refused {
            path: shown.to_string(),
            reason: "not a regular file (a FIFO, device or folder is never read as an image)"
                .into(),
        });
    }
    let too_big = |n: u64| Error::Limit {
        what: format!("image file {shown} ({n} bytes)"),
        value: n,
        limit: max_bytes,
        key: key.into(),
    };
    if meta.len() > max_bytes {
        return Err(too_big(meta.len()));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    (&mut file)
        .take(max_bytes.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(shown, e))?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_big(bytes.len() as u64));
    }
    Ok(bytes)
}

/// Opens for reading without blocking on a FIFO (and, with `no_follow`, without following a
/// final symlink).
#[cfg(unix)]
pub(crate) fn open_nonblocking(path: &Path, no_follow: bool) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut flags = libc::O_NONBLOCK;
    if no_follow {
        flags |= libc::O_NOFOLLOW;
    }
    std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(flags)
        .open(path)
}

#[cfg(not(unix))]
pub(crate) fn open_nonblocking(path: &Path, _no_follow: bool) -> std::io::Result<std::fs::File> {
    std::fs::File::open(path)
}

/// Decodes image bytes (format guessed from the content) into a gray plane in [0, 1], under
/// the default limits; errors name the source "image" (see [`Error::for_source`]).
pub fn decode_gray(bytes: &[u8]) -> Result<Plane> {
    decode_gray_with(bytes, &Limits::default())
}

/// [`decode_gray`] refusing images of more than `max_pixels` pixels before any pixel buffer is
/// allocated (the header is read first; the decoder's own allocation limit applies too), and
/// truncated images.
pub fn decode_gray_limited(bytes: &[u8], max_pixels: u64) -> Result<Plane> {
    decode_gray_with(
        bytes,
        &Limits {
            max_pixels,
            ..Limits::default()
        },
    )
}

/// [`decode_gray`] under `limits` (module docs).
pub fn decode_gray_with(bytes: &[u8], limits: &Limits) -> Result<Plane> {
    let max_pixels = limits.max_pixels;
    let bad = |message: String| Error::Decode {
        source_name: "image".into(),
        message,
    };
    let reader = || {
        ImageReader::new(Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| bad(e.to_string()))
    };
    let mut reader_for_pixels = reader()?;
    if reader_for_pixels.format().is_none() {
        return Err(bad(
            "unknown image format (accepted: PNG, JPEG, PNM/PGM/PPM, BMP, TIFF, WebP)".into(),
        ));
    }
    let (w, h) = reader()?
        .into_dimensions()
        .map_err(|e| bad(e.to_string()))?;
    limits.check_pixels("image size", w as u64, h as u64, "input.max_pixels")?;
    if !limits.lenient && reader_for_pixels.format() == Some(image::ImageFormat::Jpeg) {
        check_jpeg_complete(bytes).map_err(bad)?;
    }
    // The f64 plane is 8 bytes a pixel: cap the decoder's own buffers at what that allows.
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(max_pixels.saturating_mul(16).max(1 << 20));
    reader_for_pixels.limits(limits);
    let img = reader_for_pixels.decode().map_err(|e| bad(e.to_string()))?;
    Ok(to_gray(&img))
}

/// A JPEG's segments and entropy-coded scans, walked from SOI to EOI: a file that ends
/// before its EOI marker is truncated (the `image` crate's decoder fills the missing part with
/// gray without a word). Inside a scan a 0xFF byte is stuffed (FF 00) or a restart marker
/// (FF D0-D7), so the first other marker ends the scan; thumbnails inside APPn segments are
/// skipped with their segment.
fn check_jpeg_complete(bytes: &[u8]) -> std::result::Result<(), String> {
    let truncated = |at: usize| {
        Err(format!(
            "truncated JPEG: the data ends at byte {at} of {} before the end-of-image marker (`[input] lenient = true` decodes it anyway)",
            bytes.len()
        ))
    };
    let mut i = 2; // after SOI (the format guess checked it)
    loop {
        // Fill bytes (FF FF ...) may precede a marker.
        while bytes.get(i) == Some(&0xFF) && bytes.get(i + 1) == Some(&0xFF) {
            i += 1;
        }
        let (Some(&0xFF), Some(&marker)) = (bytes.get(i), bytes.get(i + 1)) else {
            return match i >= bytes.len() {
                true => truncated(bytes.len()),
                false => Err(format!("corrupt JPEG: no marker at byte {i}")),
            };
        };
        i += 2;
        match marker {
            0xD9 => return Ok(()),
            0x01 | 0xD0..=0xD7 => continue, // no length
            _ => {}
        }
        let Some(len) = bytes
            .get(i..i + 2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]) as usize)
        else {
            return truncated(bytes.len());
        };
        if len < 2 {
            return Err(format!("corrupt JPEG: segment length {len} at byte {i}"));
        }
        i += len;
        if i > bytes.len() {
            return truncated(bytes.len());
        }
        if marker == 0xDA {
            // The scan's entropy-coded data, up to the next marker that is not RSTn.
            loop {
                match (bytes.get(i), bytes.get(i + 1)) {
                    (Some(&0xFF), Some(&(0x00 | 0xD0..=0xD7))) => i += 2,
                    (Some(&0xFF), Some(&0xFF)) => i += 1,
                    (Some(&0xFF), Some(_)) => break,
                    (Some(_), _) => i += 1,
                    (None, _) => return truncated(bytes.len()),
                }
            }
        }
    }
}

/// Converts a decoded image to gray in [0, 1]: 8-bit / 255, 16-bit / 65535, float as is.
pub fn to_gray(img: &DynamicImage) -> Plane {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data: Vec<f64> = match img {
        DynamicImage::ImageLuma16(_)
        | DynamicImage::ImageLumaA16(_)
        | DynamicImage::ImageRgb16(_)
        | DynamicImage::ImageRgba16(_) => img
            .to_luma16()
            .into_raw()
            .into_iter()
            .map(|v| v as f64 / 65535.0)
            .collect(),
        DynamicImage::ImageRgb32F(_) | DynamicImage::ImageRgba32F(_) => img
            .to_luma32f()
            .into_raw()
            .into_iter()
            .map(|v| v as f64)
            .collect(),
        _ => img
            .to_luma8()
            .into_raw()
            .into_iter()
            .map(|v| v as f64 / 255.0)
            .collect(),
    };
    Plane {
        width: w,
        height: h,
        data,
    }
}

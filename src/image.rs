//! Image input (SPEC §1): decode any format the `image` crate reads, convert colour to gray with
//! its luma conversion, scale 8-bit values by 1/255 and 16-bit values by 1/65535.

use crate::error::{Error, Result};
use crate::plane::Plane;
use image::{DynamicImage, ImageReader};
use std::io::Cursor;
use std::path::Path;

/// Decodes an image file into a gray plane with values in [0, 1].
pub fn load_gray(path: &Path) -> Result<Plane> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    decode_gray(&bytes).map_err(|e| e.for_source(&path.display().to_string()))
}

/// Decodes image bytes (format guessed from the content) into a gray plane in [0, 1]; errors
/// name the source "image" (see [`Error::for_source`]).
pub fn decode_gray(bytes: &[u8]) -> Result<Plane> {
    decode_gray_limited(bytes, u64::MAX)
}

/// [`decode_gray`] refusing images of more than `max_pixels` pixels before any pixel buffer is
/// allocated (the header is read first; the decoder's own allocation limit applies too).
pub fn decode_gray_limited(bytes: &[u8], max_pixels: u64) -> Result<Plane> {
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
    let pixels = w as u64 * h as u64;
    if pixels > max_pixels {
        return Err(Error::Limit {
            what: format!("image size {w}x{h} ({pixels} pixels)"),
            value: pixels,
            limit: max_pixels,
            key: "max_pixels".into(),
        });
    }
    // The f64 plane is 8 bytes a pixel: cap the decoder's own buffers at what that allows.
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(max_pixels.saturating_mul(16).max(1 << 20));
    reader_for_pixels.limits(limits);
    let img = reader_for_pixels.decode().map_err(|e| bad(e.to_string()))?;
    Ok(to_gray(&img))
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

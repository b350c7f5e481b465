//! A gray image or pyramid band: row-major f64 values.

use crate::error::{Error, Result};

/// A row-major 2-D array of f64 values, (y, x) = (row, column).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Plane {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major values, `width · height` of them.
    pub data: Vec<f64>,
}

impl Plane {
    /// A zero plane.
    pub fn zeros(width: usize, height: usize) -> Plane {
        Plane {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// Wraps row-major data, checking its length.
    pub fn from_vec(width: usize, height: usize, data: Vec<f64>) -> Result<Plane> {
        if data.len() != width * height {
            return Err(Error::Length {
                what: format!("{width}x{height} plane"),
                expected: width * height,
                got: data.len(),
            });
        }
        Ok(Plane {
            width,
            height,
            data,
        })
    }

    /// A plane from 8-bit gray values, divided by 255 (SPEC §1).
    pub fn from_u8(width: usize, height: usize, pixels: &[u8]) -> Result<Plane> {
        let mut p = Plane::default();
        p.set_from_u8(width, height, pixels)?;
        Ok(p)
    }

    /// Refills this plane from 8-bit gray values without reallocating when the size is unchanged.
    pub fn set_from_u8(&mut self, width: usize, height: usize, pixels: &[u8]) -> Result<()> {
        if pixels.len() != width * height {
            return Err(Error::Length {
                what: format!("{width}x{height} 8-bit frame"),
                expected: width * height,
                got: pixels.len(),
            });
        }
        self.resize(width, height);
        for (d, &s) in self.data.iter_mut().zip(pixels) {
            *d = s as f64 / 255.0;
        }
        Ok(())
    }

    /// Sets the size, reusing the allocation; contents are unspecified afterwards.
    pub fn resize(&mut self, width: usize, height: usize) {
        self.width = width;
        self.height = height;
        self.data.resize(width * height, 0.0);
    }

    /// The plane resampled to `width` x `height` (bilinear: the `image` crate's Triangle
    /// filter, in f32).
    pub fn resampled(&self, width: usize, height: usize) -> Plane {
        let buf = image::ImageBuffer::<image::Luma<f32>, Vec<f32>>::from_raw(
            self.width as u32,
            self.height as u32,
            self.data.iter().map(|&v| v as f32).collect(),
        )
        .expect("a plane holds width · height values");
        let r = image::imageops::resize(
            &buf,
            width as u32,
            height as u32,
            image::imageops::FilterType::Triangle,
        );
        Plane {
            width,
            height,
            data: r.into_raw().into_iter().map(f64::from).collect(),
        }
    }

    /// Value at (y, x).
    #[inline]
    pub fn at(&self, y: usize, x: usize) -> f64 {
        self.data[y * self.width + x]
    }

    /// Row y.
    #[inline]
    pub fn row(&self, y: usize) -> &[f64] {
        &self.data[y * self.width..(y + 1) * self.width]
    }

    /// Row y, mutable.
    #[inline]
    pub fn row_mut(&mut self, y: usize) -> &mut [f64] {
        &mut self.data[y * self.width..(y + 1) * self.width]
    }

    /// Copies the rectangle [top, top+height) x [left, left+width) of `src` into `self`.
    pub fn copy_rect_from(
        &mut self,
        src: &Plane,
        left: usize,
        top: usize,
        width: usize,
        height: usize,
    ) {
        self.resize(width, height);
        for y in 0..height {
            let s = &src.row(top + y)[left..left + width];
            self.data[y * width..(y + 1) * width].copy_from_slice(s);
        }
    }

    /// Whether every value is finite.
    pub fn all_finite(&self) -> bool {
        self.data.chunks(512).all(chunk_finite)
    }

    /// [`Plane::all_finite`] with the rows spread over the current rayon pool (a frame's
    /// check is memory-bound, and it keeps the workers awake for the frame's stripes).
    pub fn all_finite_par(&self) -> bool {
        use rayon::prelude::*;
        self.data
            .par_chunks(1 << 15)
            .all(|c| c.chunks(512).all(chunk_finite))
    }
}

/// Chunks folded with `|` (which vectorises) instead of a short-circuiting `all`.
fn chunk_finite(c: &[f64]) -> bool {
    !c.iter().fold(false, |bad, v| bad | !v.is_finite())
}

//! Camera buffers as the extractors take them: borrowed pixels of one type, rows `stride`
//! elements apart, in one of the encodings of ROS's `sensor_msgs/Image` — so a host hands vctx
//! the buffer its camera driver filled, without a copy or a conversion pass.
//!
//! Conversion to gray follows SPEC §1 exactly as a decoded file would be converted: 8-bit values
//! are divided by 255, 16-bit by 65535, and colour is the `image` crate's luma, to the bit: each
//! channel c/255 in f32, the BT.709 luminance coefficients (as the crate derives them, through
//! `moxcms`) multiplied and summed unfused in f32, rounded to 8 bits, then divided by 255. So a
//! `mono8` frame gives the features of the same pixels saved as an 8-bit PNG, and an `rgb8`
//! frame those of the same pixels saved as an RGB PNG (a test pins both). Alpha is ignored.

use crate::cpu::simd::Real;
use crate::error::{Error, Result};
use crate::plane::Plane;

/// How the pixels of a [`Frame`] are laid out (the names of ROS `sensor_msgs/Image`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Encoding {
    /// One 8-bit gray value per pixel.
    Mono8,
    /// One 16-bit gray value per pixel.
    Mono16,
    /// Red, green, blue, 8 bits each.
    Rgb8,
    /// Blue, green, red, 8 bits each (OpenCV's order).
    Bgr8,
    /// Red, green, blue, alpha, 8 bits each (alpha ignored).
    Rgba8,
    /// Blue, green, red, alpha, 8 bits each (alpha ignored).
    Bgra8,
    /// One f32 gray value per pixel, used as it is (ROS `32FC1`).
    Mono32F,
    /// One f64 gray value per pixel, used as it is (ROS `64FC1`).
    Mono64F,
}

impl Encoding {
    /// Every encoding, in the order of [`Encoding::NAMES`].
    pub const ALL: [Encoding; 8] = [
        Encoding::Mono8,
        Encoding::Mono16,
        Encoding::Rgb8,
        Encoding::Bgr8,
        Encoding::Rgba8,
        Encoding::Bgra8,
        Encoding::Mono32F,
        Encoding::Mono64F,
    ];
    /// The ROS names, as requests and the Python module spell them.
    pub const NAMES: [&'static str; 8] = [
        "mono8", "mono16", "rgb8", "bgr8", "rgba8", "bgra8", "32FC1", "64FC1",
    ];

    /// The ROS name of the encoding.
    pub fn name(self) -> &'static str {
        Self::NAMES[Self::ALL.iter().position(|&e| e == self).unwrap_or(0)]
    }

    /// Parses a ROS name (case-sensitive, as ROS writes them).
    pub fn parse(name: &str) -> Result<Encoding> {
        Self::NAMES
            .iter()
            .position(|&n| n == name)
            .map(|i| Self::ALL[i])
            .ok_or_else(|| Error::invalid("encoding", name, Self::NAMES.join(" | ")))
    }

    /// Values per pixel (channels).
    pub fn channels(self) -> usize {
        match self {
            Encoding::Rgb8 | Encoding::Bgr8 => 3,
            Encoding::Rgba8 | Encoding::Bgra8 => 4,
            _ => 1,
        }
    }

    /// Bytes per value.
    pub fn value_bytes(self) -> usize {
        match self {
            Encoding::Mono16 => 2,
            Encoding::Mono32F => 4,
            Encoding::Mono64F => 8,
            _ => 1,
        }
    }

    /// Whether the values are floating point (and may be NaN or infinite).
    pub fn is_float(self) -> bool {
        matches!(self, Encoding::Mono32F | Encoding::Mono64F)
    }
}

impl std::fmt::Display for Encoding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The borrowed values of a [`Frame`], by type.
#[derive(Clone, Copy, Debug)]
pub enum Pixels<'a> {
    /// 8-bit values (mono8, rgb8, bgr8, rgba8, bgra8).
    U8(&'a [u8]),
    /// 16-bit values (mono16), in the machine's byte order.
    U16(&'a [u16]),
    /// f32 values (32FC1).
    F32(&'a [f32]),
    /// f64 values (64FC1).
    F64(&'a [f64]),
}

impl Pixels<'_> {
    fn len(&self) -> usize {
        match self {
            Pixels::U8(p) => p.len(),
            Pixels::U16(p) => p.len(),
            Pixels::F32(p) => p.len(),
            Pixels::F64(p) => p.len(),
        }
    }
}

/// A camera frame or image, borrowed: `height` rows of `width` pixels, row y starting at value
/// `y · stride` (so a padded row, a crop or a numpy view is taken as it is).
#[derive(Clone, Copy, Debug)]
pub struct Frame<'a> {
    width: usize,
    height: usize,
    stride: usize,
    encoding: Encoding,
    pixels: Pixels<'a>,
}

impl<'a> Frame<'a> {
    /// A frame of `encoding` over `pixels`, rows `stride` values apart (values, not bytes: an
    /// rgb8 row of w pixels is at least 3w values). Checks that the type fits the encoding and
    /// that every row lies inside the buffer.
    pub fn new(
        width: usize,
        height: usize,
        stride: usize,
        encoding: Encoding,
        pixels: Pixels<'a>,
    ) -> Result<Frame<'a>> {
        let fits = matches!(
            (encoding, pixels),
            (Encoding::Mono16, Pixels::U16(_))
                | (Encoding::Mono32F, Pixels::F32(_))
                | (Encoding::Mono64F, Pixels::F64(_))
                | (
                    Encoding::Mono8
                        | Encoding::Rgb8
                        | Encoding::Bgr8
                        | Encoding::Rgba8
                        | Encoding::Bgra8,
                    Pixels::U8(_)
                )
        );
        if !fits {
            return Err(Error::invalid(
                "frame pixels",
                format!("{pixels:?}").split('(').next().unwrap_or("?"),
                format!("the value type of encoding {encoding}"),
            ));
        }
        if width == 0 || height == 0 {
            return Err(Error::invalid(
                "frame size",
                format!("{width}x{height}"),
                "at least 1x1 pixels",
            ));
        }
        let row = width
            .checked_mul(encoding.channels())
            .ok_or_else(|| Error::invalid("frame width", width, "a width that fits in memory"))?;
        if stride < row {
            return Err(Error::invalid(
                "frame stride",
                stride,
                format!(
                    "at least {row} values (width {width} x {} channels)",
                    encoding.channels()
                ),
            ));
        }
        let need = stride
            .checked_mul(height - 1)
            .and_then(|v| v.checked_add(row))
            .ok_or_else(|| {
                Error::invalid(
                    "frame size",
                    format!("{width}x{height}"),
                    "a size that fits in memory",
                )
            })?;
        if pixels.len() < need {
            return Err(Error::Length {
                what: format!("{width}x{height} {encoding} frame (stride {stride})"),
                expected: need,
                got: pixels.len(),
            });
        }
        Ok(Frame {
            width,
            height,
            stride,
            encoding,
            pixels,
        })
    }

    /// An 8-bit gray frame, rows `stride` bytes apart.
    pub fn mono8(width: usize, height: usize, stride: usize, pixels: &'a [u8]) -> Result<Self> {
        Self::new(width, height, stride, Encoding::Mono8, Pixels::U8(pixels))
    }

    /// A 16-bit gray frame, rows `stride` values apart.
    pub fn mono16(width: usize, height: usize, stride: usize, pixels: &'a [u16]) -> Result<Self> {
        Self::new(width, height, stride, Encoding::Mono16, Pixels::U16(pixels))
    }

    /// An 8-bit colour frame (rgb8, bgr8, rgba8 or bgra8), rows `stride` bytes apart.
    pub fn color8(
        width: usize,
        height: usize,
        stride: usize,
        encoding: Encoding,
        pixels: &'a [u8],
    ) -> Result<Self> {
        Self::new(width, height, stride, encoding, Pixels::U8(pixels))
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Values from one row's start to the next's.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// The encoding.
    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    /// The borrowed values.
    pub fn pixels(&self) -> Pixels<'a> {
        self.pixels
    }

    /// Columns `x0 .. x0 + out.len()` of row `y` as gray values in [0, 1] (SPEC §1) into `out`.
    #[inline]
    pub fn gray_row(&self, y: usize, x0: usize, out: &mut [f64]) {
        let n = out.len();
        assert!(
            y < self.height && x0 + n <= self.width,
            "row {y} columns {x0}+{n} of {}x{}",
            self.width,
            self.height
        );
        let ch = self.encoding.channels();
        let start = y * self.stride + x0 * ch;
        match self.pixels {
            Pixels::U8(p) => {
                let row = &p[start..start + n * ch];
                match self.encoding {
                    Encoding::Mono8 => {
                        let lut = &*U8_GRAY;
                        mono8_row(row, out, |v| lut[v as usize])
                    }
                    Encoding::Rgb8 | Encoding::Rgba8 => luma_row::<0, 2>(row, ch, out),
                    _ => luma_row::<2, 0>(row, ch, out),
                }
            }
            Pixels::U16(p) => {
                for (o, &v) in out.iter_mut().zip(&p[start..start + n]) {
                    *o = v as f64 / 65535.0;
                }
            }
            Pixels::F32(p) => {
                for (o, &v) in out.iter_mut().zip(&p[start..start + n]) {
                    *o = v as f64;
                }
            }
            Pixels::F64(p) => out.copy_from_slice(&p[start..start + n]),
        }
    }

    /// [`Self::gray_row`] rounded to f32 (the f32 engine's input): mono8 and f32 pixels
    /// directly, the others through `scratch` (at least `out.len()` values) in f64.
    #[inline]
    pub(crate) fn gray_row_f32(&self, y: usize, x0: usize, out: &mut [f32], scratch: &mut [f64]) {
        let n = out.len();
        assert!(y < self.height && x0 + n <= self.width);
        let start = y * self.stride + x0 * self.encoding.channels();
        match (self.pixels, self.encoding) {
            // In f32 lanes where the CPU fuses multiply-adds, else `u8_to_f32` (both the f64
            // engine's value rounded to f32, for all 256 bytes: tests check).
            (Pixels::U8(p), Encoding::Mono8) => mono8_row(&p[start..start + n], out, u8_to_f32),
            (Pixels::F32(p), _) => out.copy_from_slice(&p[start..start + n]),
            _ => {
                let scratch = &mut scratch[..n];
                self.gray_row(y, x0, scratch);
                for (o, g) in out.iter_mut().zip(scratch.iter()) {
                    *o = *g as f32;
                }
            }
        }
    }

    /// Row `y`, columns `x0 .. x0 + n`, where it lies when the frame holds f64 gray values
    /// (64FC1): the engines then read it in place.
    #[inline]
    pub(crate) fn f64_row(&self, y: usize, x0: usize, n: usize) -> Option<&'a [f64]> {
        match self.pixels {
            Pixels::F64(p) => {
                let s = y * self.stride + x0;
                Some(&p[s..s + n])
            }
            _ => None,
        }
    }

    /// Whether every value of the frame is finite (always, for integer encodings).
    pub fn all_finite(&self) -> bool {
        (0..self.height).all(|y| self.row_finite(y))
    }

    /// [`Frame::all_finite`] with the rows spread over the current rayon pool (the check is
    /// memory-bound, and it keeps a pool's workers awake for the frame's stripes).
    pub(crate) fn all_finite_par(&self) -> bool {
        use rayon::prelude::*;
        if !self.encoding.is_float() {
            return true;
        }
        let rows_per = (1usize << 15).div_ceil(self.width).max(1);
        (0..self.height.div_ceil(rows_per))
            .into_par_iter()
            .all(|c| {
                (c * rows_per..((c + 1) * rows_per).min(self.height)).all(|y| self.row_finite(y))
            })
    }

    fn row_finite(&self, y: usize) -> bool {
        let (s, n) = (y * self.stride, self.width * self.encoding.channels());
        // Folded with `|` (which vectorises) instead of a short-circuiting `all`.
        match self.pixels {
            Pixels::U8(_) | Pixels::U16(_) => true,
            Pixels::F32(p) => !p[s..s + n]
                .iter()
                .fold(false, |bad, v| bad | !v.is_finite()),
            Pixels::F64(p) => !p[s..s + n]
                .iter()
                .fold(false, |bad, v| bad | !v.is_finite()),
        }
    }

    /// Checks that every row lies inside the buffer (a [`Plane`] with fields set by hand may
    /// not hold `width · height` values).
    pub(crate) fn check_len(&self) -> Result<()> {
        let need = self.stride * (self.height.max(1) - 1) + self.width * self.encoding.channels();
        if self.width == 0 || self.height == 0 || self.pixels.len() < need {
            return Err(Error::Length {
                what: format!("{}x{} {} image", self.width, self.height, self.encoding),
                expected: need,
                got: self.pixels.len(),
            });
        }
        Ok(())
    }

    /// The gray values of the rectangle `[x0, x0 + w) x [y0, y0 + h)` into `plane` (resized).
    pub fn gray_rect_into(&self, x0: usize, y0: usize, w: usize, h: usize, plane: &mut Plane) {
        plane.resize(w, h);
        for y in 0..h {
            self.gray_row(y0 + y, x0, &mut plane.data[y * w..(y + 1) * w]);
        }
    }

    /// The whole frame as an f64 gray plane (a copy).
    pub fn to_plane(&self) -> Plane {
        let mut p = Plane::default();
        self.gray_rect_into(0, 0, self.width, self.height, &mut p);
        p
    }
}

/// v / 255 for every 8-bit value (a table lookup: the same bits as the division, several
/// times faster per pixel).
static U8_GRAY: std::sync::LazyLock<[f64; 256]> =
    std::sync::LazyLock::new(|| std::array::from_fn(|v| v as f64 / 255.0));

/// Mono8 bytes as the engine's gray values: v / 255 in f64 ([`U8_GRAY`]'s), and for the f32
/// engine that rounded to f32 ([`u8_to_f32`]'s). Where the CPU fuses multiply-adds, computed in
/// `E`'s own lanes as the product q = v · (1/255) corrected by one residual step,
/// q + (v − 255 q) · (1/255): the residual is exact, and the result equals the reference for all
/// 256 bytes in both precisions (a test checks; the products alone differ in 24 f64 and 126
/// f32 values), in a loop that vectorises where the table's lookups do not (they were ~4% of a
/// 640x480 3x3 f64 frame; f32 had four lanes a vector through f64). Elsewhere
/// (`VCTX_ISA=baseline`, where `mul_add` would be a library call) `plain` per byte.
fn mono8_row<E: Real>(row: &[u8], out: &mut [E], plain: impl Fn(u8) -> E) {
    #[inline(always)]
    fn corrected<E: Real>(row: &[u8], out: &mut [E]) {
        let (r, k) = (E::of(1.0 / 255.0), E::of(255.0));
        for (o, &v) in out.iter_mut().zip(row) {
            let x = E::of(v as f64);
            let q = x * r;
            *o = (E::ZERO - q).mul_add(k, x).mul_add(r, q);
        }
    }
    #[cfg(target_arch = "x86_64")]
    {
        // Compiled per ISA as the kernels are (cpu::lanes's with_simd): AVX-512 in its own
        // vector width.
        #[target_feature(enable = "avx512f,avx2,fma")]
        unsafe fn avx512<E: Real>(row: &[u8], out: &mut [E]) {
            corrected(row, out)
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn avx2<E: Real>(row: &[u8], out: &mut [E]) {
            corrected(row, out)
        }
        use crate::cpu::isa::{isa, Isa};
        match isa() {
            // SAFETY: isa() only reports features detected on this CPU.
            Isa::Avx512 => return unsafe { avx512(row, out) },
            Isa::Avx2 => return unsafe { avx2(row, out) },
            _ => {}
        }
    }
    #[cfg(target_arch = "aarch64")]
    if crate::cpu::isa::isa() == crate::cpu::isa::Isa::Neon {
        // aarch64's FMADD is part of the base instruction set.
        return corrected(row, out);
    }
    for (o, &v) in out.iter_mut().zip(row) {
        *o = plain(v);
    }
}

/// A byte as the f32 engine takes it: (v / 255 in f64) as f32, computed as a product (v ·
/// (1/255) in f64 differs from v / 255 in 24 bytes, never across an f32 rounding boundary: a
/// test checks all 256).
#[inline(always)]
fn u8_to_f32(v: u8) -> f32 {
    (v as f64 * (1.0 / 255.0)) as f32
}

/// Per channel (red, green, blue), the f32 product (c / 255) · k_c the image crate forms for
/// every 8-bit value c, with its BT.709 coefficients k (the Y row of the primaries' RGB → XYZ
/// matrix for D65).
static LUMA_TERMS: std::sync::LazyLock<[[f32; 256]; 3]> = std::sync::LazyLock::new(|| {
    let k = moxcms::ColorPrimaries::BT_709
        .transform_to_xyz(moxcms::Chromaticity::D65)
        .v[1];
    let unit = 1.0 / u8::MAX as f32;
    std::array::from_fn(|c| std::array::from_fn(|v| (v as f32 * unit) * k[c]))
});

/// The image crate's luma of 8-bit colour pixels (module docs), divided by 255. `R` and `B` are
/// the channel offsets of red and blue.
#[inline(always)]
fn luma_row<const R: usize, const B: usize>(row: &[u8], ch: usize, out: &mut [f64]) {
    let (lut, t) = (&*U8_GRAY, &*LUMA_TERMS);
    for (o, px) in out.iter_mut().zip(row.chunks_exact(ch)) {
        // 0 + r·k_r + g·k_g + b·k_b in f32, in this order, unfused, as the crate sums them.
        let l = ((0.0f32 + t[0][px[R] as usize]) + t[1][px[1] as usize]) + t[2][px[B] as usize];
        *o = lut[(l * u8::MAX as f32).round() as u8 as usize];
    }
}

impl<'a> From<&'a Plane> for Frame<'a> {
    fn from(p: &'a Plane) -> Frame<'a> {
        Frame {
            width: p.width,
            height: p.height,
            stride: p.width,
            encoding: Encoding::Mono64F,
            pixels: Pixels::F64(&p.data),
        }
    }
}

/// Anything an extractor takes as an image: an f64 [`Plane`] or a borrowed [`Frame`].
pub trait AsFrame {
    /// The image as a frame view.
    fn as_frame(&self) -> Frame<'_>;
    /// The image as an f64 plane, when it is one (engines that need a plane then skip a copy).
    fn as_plane(&self) -> Option<&Plane> {
        None
    }
}

impl AsFrame for Plane {
    fn as_frame(&self) -> Frame<'_> {
        Frame::from(self)
    }
    fn as_plane(&self) -> Option<&Plane> {
        Some(self)
    }
}

impl AsFrame for Frame<'_> {
    fn as_frame(&self) -> Frame<'_> {
        *self
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn bytes_become_the_f32_of_their_f64_gray_value() {
        for v in 0..=255u8 {
            let want = (v as f64 / 255.0) as f32;
            assert_eq!(super::u8_to_f32(v).to_bits(), want.to_bits(), "{v}");
            assert_eq!(super::U8_GRAY[v as usize] as f32, want, "{v}");
        }
    }

    #[test]
    fn mono8_rows_are_the_bytes_over_255_exactly_in_f64_and_f32() {
        // Every byte, at every position of a vector (lengths not a multiple of the lanes).
        let row: Vec<u8> = (0..=255u8).chain(0..=255u8).chain(7..=9).collect();
        for start in 0..9 {
            let r = &row[start..];
            let mut out = vec![f64::NAN; r.len()];
            super::mono8_row(r, &mut out, |v| super::U8_GRAY[v as usize]);
            for (&v, &o) in r.iter().zip(&out) {
                assert_eq!(o.to_bits(), (v as f64 / 255.0).to_bits(), "{v}");
            }
            let mut out = vec![f32::NAN; r.len()];
            super::mono8_row(r, &mut out, super::u8_to_f32);
            for (&v, &o) in r.iter().zip(&out) {
                assert_eq!(o.to_bits(), ((v as f64 / 255.0) as f32).to_bits(), "{v}");
            }
        }
    }
}

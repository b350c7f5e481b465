//! Scatter plots of samples on the first two discriminant axes (the thesis's figures 5.1-5.7),
//! drawn directly into a PNG: filled dots for training samples, hollow rings for held-out
//! samples, crosses for the class prototypes, one colour per class.

use crate::error::{Error, Result};
use image::{Rgb, RgbImage};
use std::path::Path;

/// Class colours (repeating after ten).
pub const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// A point to draw.
#[derive(Clone, Copy, Debug)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub class: usize,
    pub hollow: bool,
}

/// Projects labelled samples onto the first two discriminant axes of `lda` and writes the
/// scatter plot: each sample is (features, class index into the model's names, hollow); the
/// prototypes are drawn as crosses. A one-axis transform plots on y = 0.
pub fn lda_scatter_png(
    path: &Path,
    lda: &crate::classify::Lda,
    samples: &[(&[f64], usize, bool)],
) -> Result<()> {
    let mut points = Vec::with_capacity(samples.len());
    for &(v, class, hollow) in samples {
        let z = lda.transform(v)?;
        points.push(Point {
            x: z[0],
            y: z.get(1).copied().unwrap_or(0.0),
            class,
            hollow,
        });
    }
    let protos: Vec<(f64, f64, usize)> = lda
        .prototypes()
        .iter()
        .zip(lda.classes())
        .map(|(p, &k)| (p[0], p.get(1).copied().unwrap_or(0.0), k))
        .collect();
    scatter_png(path, &points, &protos)
}

/// Writes the scatter plot of `points` with `prototypes` ((x, y, class)) as a PNG.
pub fn scatter_png(path: &Path, points: &[Point], prototypes: &[(f64, f64, usize)]) -> Result<()> {
    let (w, h, margin) = (800u32, 600u32, 30.0);
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let xs = points
        .iter()
        .map(|p| p.x)
        .chain(prototypes.iter().map(|p| p.0));
    let ys = points
        .iter()
        .map(|p| p.y)
        .chain(prototypes.iter().map(|p| p.1));
    let (x0, x1) = bounds(xs);
    let (y0, y1) = bounds(ys);
    let sx = |x: f64| margin + (x - x0) / (x1 - x0) * (w as f64 - 2.0 * margin);
    let sy = |y: f64| h as f64 - margin - (y - y0) / (y1 - y0) * (h as f64 - 2.0 * margin);
    // Axes through the origin when it is in view, else the frame.
    let grey = Rgb([200, 200, 200]);
    let ox = if (x0..=x1).contains(&0.0) {
        sx(0.0)
    } else {
        margin
    };
    let oy = if (y0..=y1).contains(&0.0) {
        sy(0.0)
    } else {
        h as f64 - margin
    };
    for x in margin as u32..w - margin as u32 {
        img.put_pixel(x, oy as u32, grey);
    }
    for y in margin as u32..h - margin as u32 {
        img.put_pixel(ox as u32, y, grey);
    }
    for p in points {
        let c = Rgb(PALETTE[p.class % PALETTE.len()]);
        disc(
            &mut img,
            sx(p.x),
            sy(p.y),
            4.0,
            if p.hollow { 2.6 } else { 0.0 },
            c,
        );
    }
    for &(x, y, k) in prototypes {
        let c = Rgb(PALETTE[k % PALETTE.len()]);
        let (cx, cy) = (sx(x), sy(y));
        for d in -9..=9 {
            for t in -1..=1 {
                set(&mut img, cx + d as f64, cy + (d + t) as f64, Rgb([0, 0, 0]));
                set(&mut img, cx + d as f64, cy - (d + t) as f64, Rgb([0, 0, 0]));
            }
        }
        disc(&mut img, cx, cy, 3.0, 0.0, c);
    }
    img.save(path).map_err(|e| Error::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    })
}

fn bounds(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite()) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

fn set(img: &mut RgbImage, x: f64, y: f64, c: Rgb<u8>) {
    if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn disc(img: &mut RgbImage, cx: f64, cy: f64, r: f64, inner: f64, c: Rgb<u8>) {
    let ri = r.ceil() as i32;
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            let d = ((dx * dx + dy * dy) as f64).sqrt();
            if d <= r && d >= inner {
                set(img, cx + dx as f64, cy + dy as f64, c);
            }
        }
    }
}

/// One strip of a strip chart: a series in [0, 1] drawn solid, a second one drawn light.
#[derive(Clone, Debug)]
pub struct Strip {
    pub label: String,
    pub main: Vec<f64>,
    pub light: Vec<f64>,
}

/// Draws text with the public-domain 8x8 bitmap font (font8x8), top-left at (x, y).
pub fn text(img: &mut RgbImage, x: i64, y: i64, s: &str, c: Rgb<u8>) {
    for (k, ch) in s.chars().enumerate() {
        let code = ch as usize;
        let glyph = if code < 128 {
            font8x8::legacy::BASIC_LEGACY[code]
        } else {
            font8x8::legacy::BASIC_LEGACY['?' as usize]
        };
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    set(
                        img,
                        (x + 8 * k as i64 + col) as f64,
                        (y + row as i64) as f64,
                        c,
                    );
                }
            }
        }
    }
}

/// A strip chart over time [0, t_end]: one labelled strip per series, activities solid in the
/// palette colour, contexts as a light band (the thesis's figure 6.3), time ticks in seconds.
pub fn strips_png(path: &Path, strips: &[Strip], t_end: f64) -> Result<()> {
    let (left, right, top, strip_h, bottom) = (170i64, 20i64, 20i64, 56i64, 40i64);
    let w = 1100i64;
    let h = top + strip_h * strips.len() as i64 + bottom;
    let mut img = RgbImage::from_pixel(w as u32, h as u32, Rgb([255, 255, 255]));
    let plot_w = (w - left - right) as f64;
    let x_of = |i: usize, n: usize| left as f64 + plot_w * i as f64 / (n.max(2) - 1) as f64;
    let black = Rgb([0, 0, 0]);
    let grey = Rgb([215, 215, 215]);
    for (s, strip) in strips.iter().enumerate() {
        let y0 = top + strip_h * (s as i64 + 1) - 6; // value 0
        let scale = (strip_h - 14) as f64; // value 1 is `scale` pixels above
        let colour = Rgb(PALETTE[s % PALETTE.len()]);
        let faint = Rgb(colour.0.map(|v| ((v as u16 + 3 * 255) / 4) as u8));
        // Context: a light band from 0 to C.
        let n = strip.light.len();
        for (i, &c) in strip.light.iter().enumerate() {
            let x = x_of(i, n);
            let top_y = y0 as f64 - c.clamp(0.0, 1.0) * scale;
            let mut y = y0 as f64;
            while y > top_y {
                set(&mut img, x, y, faint);
                y -= 1.0;
            }
        }
        // Baseline and the level 1 guide.
        for x in left..w - right {
            set(&mut img, x as f64, y0 as f64, grey);
            if x % 4 == 0 {
                set(&mut img, x as f64, y0 as f64 - scale, grey);
            }
        }
        // Activity: a 2-pixel polyline.
        let n = strip.main.len();
        let pts: Vec<(f64, f64)> = strip
            .main
            .iter()
            .enumerate()
            .map(|(i, v)| (x_of(i, n), y0 as f64 - v.clamp(0.0, 1.2) * scale))
            .collect();
        for p in pts.windows(2) {
            line(&mut img, p[0], p[1], colour);
            line(
                &mut img,
                (p[0].0, p[0].1 - 1.0),
                (p[1].0, p[1].1 - 1.0),
                colour,
            );
        }
        text(&mut img, 8, y0 - scale as i64 / 2 - 4, &strip.label, black);
    }
    // Time axis.
    let axis_y = top + strip_h * strips.len() as i64 + 4;
    for x in left..w - right {
        set(&mut img, x as f64, axis_y as f64, black);
    }
    let step = if t_end > 60.0 {
        10.0
    } else if t_end > 12.0 {
        5.0
    } else {
        1.0
    };
    let mut t = 0.0;
    while t <= t_end + 1e-9 {
        let x = left as f64 + plot_w * t / t_end.max(1e-9);
        for d in 0..5 {
            set(&mut img, x, (axis_y + d) as f64, black);
        }
        let label = format!("{t:.0}");
        text(
            &mut img,
            x as i64 - 4 * label.len() as i64,
            axis_y + 8,
            &label,
            black,
        );
        t += step;
    }
    text(&mut img, w - right - 64, axis_y + 22, "time (s)", black);
    text(&mut img, 8, axis_y + 8, "activity |n|,", black);
    text(&mut img, 8, axis_y + 20, "context C light", black);
    img.save(path).map_err(|e| Error::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e.to_string()),
    })
}

fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: Rgb<u8>) {
    let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for s in 0..=steps {
        let f = s as f64 / steps as f64;
        set(img, a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1), c);
    }
}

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

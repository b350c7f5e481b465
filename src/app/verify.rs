//! `vctx verify-gpu`: the GPU engine against the CPU reference on this machine's adapter, within
//! SPEC §3's tolerance, at chosen sizes on synthetic frames and on images resized to each size.
//! Each frame goes through both engines twice: as 8-bit camera pixels (the GPU's packed upload)
//! and as an f64 plane (the f32 upload).

use crate::config::FeatureConfig;
use crate::error::{Error, Result};
use crate::gpu::tolerance::{tolerance, worst};
use crate::gpu::{GpuContext, GpuExtractor};
use crate::plane::Plane;
use crate::{CpuExtractor, Frame};
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

/// One frame's agreement.
#[derive(Clone, Debug, Serialize)]
pub struct Check {
    /// The image (`synthetic` for the generated frame).
    pub image: String,
    /// Frame size.
    pub width: usize,
    /// Frame size.
    pub height: usize,
    /// The mask grid ("3x3" or "5x5").
    pub grid: String,
    /// "u8" or "f64".
    pub pixels: &'static str,
    /// Feature vector length.
    pub features: usize,
    /// The worst feature: index, |gpu − cpu|, tolerance and their ratio (≤ 1 agrees).
    pub worst_index: usize,
    /// |gpu − cpu| of the worst feature.
    pub difference: f64,
    /// Its tolerance.
    pub tolerance: f64,
    /// difference / tolerance.
    pub ratio: f64,
    /// Whether every feature is within its tolerance.
    pub agree: bool,
    /// The adapter.
    pub adapter: String,
}

/// Every (size, image) pair, synthetic first, in both pixel forms; `progress` gets each check
/// as it is made.
pub fn run(
    cfg: &FeatureConfig,
    sizes: &[(usize, usize)],
    images: &[PathBuf],
    mut progress: impl FnMut(&Check),
) -> Result<Vec<Check>> {
    let ctx = Arc::new(GpuContext::new()?);
    let mut gpu = GpuExtractor::with_context(Arc::clone(&ctx), cfg)?;
    // The reference is the f64 engine, whatever the configuration's CPU precision.
    let mut cpu = CpuExtractor::new(&FeatureConfig {
        precision: crate::config::Precision::F64,
        ..cfg.clone()
    })?;
    let sources: Vec<(String, Option<Plane>)> = std::iter::once(Ok(("synthetic".into(), None)))
        .chain(
            images
                .iter()
                .map(|p| crate::app::io::load(p).map(|img| (p.display().to_string(), Some(img)))),
        )
        .collect::<Result<_>>()?;
    let mut checks = Vec::new();
    for &(w, h) in sizes {
        for (name, img) in &sources {
            let plane = match img {
                None => crate::app::bench::synthetic_frame(w, h, 7),
                Some(img) => img.resampled(w, h),
            };
            // The camera form: the plane quantised to 8 bits, and the plane of those values.
            let bytes: Vec<u8> = plane
                .data
                .iter()
                .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
                .collect();
            let camera = Plane {
                width: w,
                height: h,
                data: bytes.iter().map(|&b| f64::from(b) / 255.0).collect(),
            };
            let frame = Frame::mono8(w, h, w, &bytes)?;
            let start = Instant::now();
            let forms: [(&'static str, &Plane, Vec<f64>); 2] = [
                ("u8", &camera, gpu.extract(&frame)?),
                ("f64", &plane, gpu.extract(&plane)?),
            ];
            log::debug!("{name} {w}x{h} on the GPU: {:?}", start.elapsed());
            for (pixels, reference, g) in forms {
                let c = cpu.extract(reference)?;
                let tol = tolerance(cfg, reference)?;
                let wst = worst(&g, &c, &tol).ok_or_else(|| {
                    Error::Gpu("the configuration gives no features to compare".into())
                })?;
                let check = Check {
                    image: name.clone(),
                    width: w,
                    height: h,
                    grid: cfg.grid.to_string(),
                    pixels,
                    features: g.len(),
                    worst_index: wst.index,
                    difference: wst.difference,
                    tolerance: wst.tolerance,
                    ratio: wst.ratio(),
                    agree: g
                        .iter()
                        .zip(&c)
                        .zip(&tol)
                        .all(|((g, c), t)| (g - c).abs() <= *t),
                    adapter: ctx.adapter.clone(),
                };
                progress(&check);
                checks.push(check);
            }
        }
    }
    Ok(checks)
}

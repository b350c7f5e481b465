//! `vctx bench`: throughput of the feature engine on a deterministic synthetic frame.

use crate::engine::Extractor;
use crate::error::Result;
use crate::plane::Plane;
use std::time::Instant;

/// A deterministic textured frame: a few gratings at different scales plus hashed noise, so
/// every band of the pyramid carries energy.
pub fn synthetic_frame(width: usize, height: usize, seed: u64) -> Plane {
    let mut data = Vec::with_capacity(width * height);
    for y in 0..height {
        for x in 0..width {
            let (fx, fy) = (x as f64, y as f64);
            let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
                ^ seed.wrapping_mul(0x1656_67B1_9E37_79F9);
            h ^= h >> 29;
            h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
            h ^= h >> 32;
            let noise = (h >> 11) as f64 / (1u64 << 53) as f64;
            let v = 0.5
                + 0.15 * (fx * 0.9 + fy * 0.3).sin()
                + 0.1 * (fx * 0.11 - fy * 0.23).cos()
                + 0.1 * (fy * 0.05).sin() * (fx * 0.04).cos()
                + 0.1 * (noise - 0.5);
            data.push(v);
        }
    }
    Plane {
        width,
        height,
        data,
    }
}

/// What a benchmark run measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchReport {
    /// Frames per second over the timed calls.
    pub fps: f64,
    /// Mean milliseconds per frame.
    pub ms_per_frame: f64,
    /// Frame width.
    pub width: usize,
    /// Frame height.
    pub height: usize,
    /// Length of a feature vector.
    pub features: usize,
    /// `"cpu"` or `"gpu"`.
    pub backend: String,
    /// The GPU adapter (null on the CPU).
    pub adapter: Option<String>,
    /// Worker threads (CPU).
    pub threads: usize,
    /// Frames per call.
    pub batch: usize,
    /// Frames timed.
    pub frames: usize,
    /// Per-frame times of the timed calls (a call's time over its batch): fastest, median and
    /// 90th percentile, in ms. On a shared machine the mean (`ms_per_frame`) moves with the
    /// neighbours' load; the fastest calls show what the code itself can do.
    pub ms_min: f64,
    /// Median per-frame time of the timed calls (ms).
    pub ms_median: f64,
    /// 90th percentile per-frame time of the timed calls (ms).
    pub ms_p90: f64,
}

/// Runs `frames` frames (in batches of `batch`) after a short warm-up and reports the rate.
pub fn run(
    extractor: &mut Extractor,
    width: usize,
    height: usize,
    frames: usize,
    batch: usize,
) -> Result<BenchReport> {
    let batch = batch.max(1);
    if let Extractor::Gpu(g) = extractor {
        // One submission per call: the whole batch.
        g.set_max_batch(batch);
    }
    let images: Vec<Plane> = (0..batch)
        .map(|i| synthetic_frame(width, height, i as u64))
        .collect();
    let d = extractor.descriptor_len();
    let mut out = vec![0.0; batch * d];
    let mut step = |ex: &mut Extractor| -> Result<()> {
        if batch == 1 {
            ex.extract_into(&images[0], &mut out)
        } else {
            ex.extract_batch(&images, &mut out)
        }
    };
    for _ in 0..2 {
        step(extractor)?;
    }
    let rounds = frames.div_ceil(batch).max(1);
    let mut calls = Vec::with_capacity(rounds);
    let t0 = Instant::now();
    for _ in 0..rounds {
        let t = Instant::now();
        step(extractor)?;
        calls.push(t.elapsed().as_secs_f64() * 1e3 / batch as f64);
    }
    let secs = t0.elapsed().as_secs_f64();
    let done = rounds * batch;
    calls.sort_by(f64::total_cmp);
    // Nearest-rank percentile of the sorted per-frame times.
    let rank = |q: f64| calls[((q * rounds as f64).ceil() as usize).clamp(1, rounds) - 1];
    Ok(BenchReport {
        fps: done as f64 / secs,
        ms_per_frame: secs * 1e3 / done as f64,
        width,
        height,
        features: d,
        backend: extractor.backend_name().to_string(),
        adapter: extractor.adapter().map(str::to_string),
        threads: extractor.threads(),
        batch,
        frames: done,
        ms_min: calls[0],
        ms_median: rank(0.5),
        ms_p90: rank(0.9),
    })
}

//! `vctx bench`: throughput of the feature engine on a deterministic synthetic frame.

use crate::engine::Extractor;
use crate::error::Result;
use crate::plane::Plane;
use std::time::{Duration, Instant};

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

/// The pixel type of the benchmark's frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Pixel {
    /// 8-bit gray, as a camera gives it (mono8).
    U8,
    /// An f64 plane (a decoded image).
    F64,
}

/// The synthetic frame quantised to 8 bits (what a camera would give).
pub fn synthetic_u8(width: usize, height: usize, seed: u64) -> Vec<u8> {
    synthetic_frame(width, height, seed)
        .data
        .iter()
        .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect()
}

/// What a benchmark runs: the frames' size and pixel type, how many are timed, how they are
/// handed to the engine.
#[derive(Debug, Clone, Copy)]
pub struct Workload {
    /// Frame width.
    pub width: usize,
    /// Frame height.
    pub height: usize,
    /// Frames to time (after a short warm-up).
    pub frames: usize,
    /// Frames per call.
    pub batch: usize,
    /// The frames' pixel type.
    pub pixels: Pixel,
    /// GPU: batches per streamed call (0: one submission per call).
    pub stream: usize,
    /// Sets of distinct frames the calls cycle through (1: the same frames every call, which
    /// stay in cache when they are small; more: each call's frames come from memory, as a
    /// camera's do).
    pub distinct: usize,
    /// Also measure this machine's FMA rate and the frame rate as a fraction of its limit
    /// (`--peak`, CPU only).
    pub peak: bool,
    /// Milliseconds from one call's start to the next (a camera's frame period; 0: back to
    /// back). Between paced calls the extractor rests as a service's does between requests
    /// ([`Extractor::rest`]), so the per-frame times are what a frame at that rate costs.
    pub interval_ms: f64,
}

/// The frame rate against this machine's multiply-add limit (`vctx bench --peak`).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Peak {
    /// Vector-lane multiply-adds per second per thread of the dispatched ISA, in the
    /// engine's precision, with every worker thread running them at once
    /// ([`crate::fma_rate`]).
    pub fma_per_thread: f64,
    /// Frames per second the threads could reach if the sums ran at that rate:
    /// threads x `fma_per_thread` / `multiply_adds`.
    pub limit_fps: f64,
    /// `fps` / `limit_fps`.
    pub fraction: f64,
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
    /// Frames per submission asked for (`--batch`).
    pub batch: usize,
    /// Frames per timed call: `batch`, times `stream` when streamed.
    pub frames_per_call: usize,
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
    /// The frames' pixel type.
    pub pixels: Pixel,
    /// The CPU kernels in use (avx512, avx2, neon, baseline; null on the GPU).
    pub kernels: Option<String>,
    /// What sums the masks on the CPU: ISA, registers, kernel and its passes (null on the GPU).
    pub kernel_set: Option<crate::KernelSet>,
    /// Vector-lane operations one frame's autocorrelation sums need at the least
    /// ([`crate::FeatureSpec::multiply_adds`]).
    pub multiply_adds: u64,
    /// `--peak`: the rate against this machine's FMA limit.
    pub peak: Option<Peak>,
    /// The engine's arithmetic: `"f64"` or `"f32"` (`[features] precision`; the GPU's is f32).
    pub precision: String,
    /// GPU: batches per call in flight (0: one submission per call).
    pub stream: usize,
    /// Sets of distinct frames the calls cycled through.
    pub distinct: usize,
    /// The calls' pacing in ms (0: back to back; see [`Workload::interval_ms`]).
    pub interval_ms: f64,
    /// GPU: dispatches per batch.
    pub dispatches: Option<usize>,
    /// GPU: frames per submission (the batch, lowered where the device's buffer limits need it).
    pub submitted: Option<usize>,
    /// GPU: each pass's device time in ms for the last batch (where the adapter has timestamp
    /// queries).
    pub passes: Option<Vec<(String, f64)>>,
    /// GPU: host time per frame in ms by phase (prepare, upload, wait, finish).
    pub host_ms: Option<std::collections::BTreeMap<String, f64>>,
    /// GPU: the kernels' shapes (`"gpu"` or `"cpu"`, the CPU adapter's; see `vctx::gpu::Tuning`).
    pub tuning: Option<String>,
    /// GPU: whether the sums use subgroup operations.
    pub subgroups: Option<bool>,
}

impl BenchReport {
    /// Adds the GPU's figures (dispatches, pass times, host phases per frame).
    #[cfg_attr(not(feature = "gpu"), allow(unused_mut))]
    fn with_gpu(mut self, extractor: &mut Extractor) -> BenchReport {
        #[cfg(feature = "gpu")]
        if let Extractor::Gpu(g) = extractor {
            self.dispatches = Some(g.dispatches());
            self.tuning = Some(g.context().tuning().name().to_string());
            self.subgroups = Some(g.context().subgroups());
            self.submitted = Some(g.submission_batch());
            let passes = g.pass_times();
            self.passes = (!passes.is_empty()).then_some(passes);
            let t = g.take_host_times();
            let per = |v: f64| v * 1e3 / t.frames.max(1) as f64;
            self.host_ms = Some(
                [
                    ("prepare", per(t.prepare)),
                    ("upload", per(t.upload)),
                    ("wait", per(t.wait)),
                    ("finish", per(t.finish)),
                ]
                .into_iter()
                .map(|(k, v)| (k.to_string(), v))
                .collect(),
            );
        }
        let _ = extractor;
        self
    }

    /// One line of the figures, as `vctx bench` prints it.
    pub fn summary(&self) -> String {
        format!(
            "{}x{} {} features, backend {}{}, {} threads, batch {}{}, {:?} pixels{}: {:.1} frames/s, {:.3} ms/frame ({} frames; per frame min {:.3}, median {:.3}, p90 {:.3} ms)",
            self.width,
            self.height,
            self.features,
            self.backend,
            match &self.kernel_set {
                Some(k) => format!(" ({k}, {})", self.precision),
                None => format!(" ({})", self.precision),
            },
            self.threads,
            self.batch,
            match self.stream {
                0 => String::new(),
                n => format!(
                    " streamed ({n} submissions of {} frames per call, up to {} in flight)",
                    self.submitted.unwrap_or(self.batch),
                    SLOTS_IN_FLIGHT
                ),
            },
            self.pixels,
            match self.interval_ms {
                i if i > 0.0 => format!(", one every {i} ms"),
                _ => String::new(),
            },
            self.fps,
            self.ms_per_frame,
            self.frames,
            self.ms_min,
            self.ms_median,
            self.ms_p90
        ) + &match &self.peak {
            Some(p) => format!(
                "\npeak: {:.2} G multiply-adds/s per thread ({} per frame): limit {:.0} frames/s, this run {:.1}% of it",
                p.fma_per_thread / 1e9,
                self.multiply_adds,
                p.limit_fps,
                100.0 * p.fraction
            ),
            None => String::new(),
        }
    }
}

/// Submissions a streamed GPU call keeps in flight.
#[cfg(feature = "gpu")]
const SLOTS_IN_FLIGHT: usize = crate::gpu::SLOTS;
#[cfg(not(feature = "gpu"))]
const SLOTS_IN_FLIGHT: usize = 3;

/// Runs the workload's frames (in batches) after a short warm-up and reports the rate.
pub fn run(extractor: &mut Extractor, work: Workload) -> Result<BenchReport> {
    let Workload {
        width,
        height,
        frames,
        batch,
        pixels,
        stream,
        distinct,
        peak,
        interval_ms,
    } = work;
    let (batch, sets) = (batch.max(1), distinct.max(1));
    #[cfg(feature = "gpu")]
    if let Extractor::Gpu(g) = extractor {
        // One submission per call: the whole batch.
        g.set_max_batch(batch);
    }
    // A streamed call covers `stream` batches of distinct frames.
    let per_call = batch * stream.max(1);
    // Set k is frames k·per_call .. (k + 1)·per_call (only the f64 planes or the bytes).
    let all = per_call * sets;
    let images: Vec<Plane> = match pixels {
        Pixel::F64 => (0..all)
            .map(|i| synthetic_frame(width, height, i as u64))
            .collect(),
        Pixel::U8 => Vec::new(),
    };
    let bytes: Vec<Vec<u8>> = match pixels {
        Pixel::U8 => (0..all)
            .map(|i| synthetic_u8(width, height, i as u64))
            .collect(),
        Pixel::F64 => Vec::new(),
    };
    let cams: Vec<crate::Frame> = bytes
        .iter()
        .map(|b| crate::Frame::mono8(width, height, width, b))
        .collect::<Result<_>>()?;
    let d = extractor.descriptor_len();
    let mut out = vec![0.0; per_call * d];
    let mut step = |ex: &mut Extractor, call: usize| -> Result<()> {
        let set = (call % sets) * per_call..(call % sets + 1) * per_call;
        let (images, cams) = match pixels {
            Pixel::F64 => (&images[set], &cams[..0]),
            Pixel::U8 => (&images[..0], &cams[set]),
        };
        #[cfg(feature = "gpu")]
        if let (Extractor::Gpu(g), true) = (&mut *ex, stream > 0) {
            return match pixels {
                Pixel::F64 => g.extract_stream(images, batch, &mut out),
                Pixel::U8 => g.extract_stream(cams, batch, &mut out),
            };
        }
        match (pixels, per_call) {
            (Pixel::F64, 1) => ex.extract_into(&images[0], &mut out),
            (Pixel::F64, _) => ex.extract_batch(images, &mut out),
            (Pixel::U8, 1) => ex.extract_into(&cams[0], &mut out),
            (Pixel::U8, _) => ex.extract_batch(cams, &mut out),
        }
    };
    for call in 0..2 {
        step(extractor, call)?;
    }
    #[cfg(feature = "gpu")]
    if let Extractor::Gpu(g) = extractor {
        g.take_host_times();
    }
    let asked = batch;
    let batch = per_call;
    let rounds = frames.div_ceil(batch).max(1);
    let mut calls = Vec::with_capacity(rounds);
    let period = Duration::from_secs_f64(interval_ms / 1e3);
    let t0 = Instant::now();
    for call in 0..rounds {
        // Paced: each call starts at its tick (late ticks are not made up).
        let tick = t0 + period * call as u32;
        if let Some(wait) = tick.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let t = Instant::now();
        step(extractor, call)?;
        calls.push(t.elapsed().as_secs_f64() * 1e3 / batch as f64);
        if interval_ms > 0.0 {
            extractor.rest();
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    let done = rounds * batch;
    let multiply_adds = crate::FeatureSpec::new(extractor.config(), width, height)?.multiply_adds();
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
        batch: asked,
        frames_per_call: per_call,
        frames: done,
        ms_min: calls[0],
        ms_median: rank(0.5),
        ms_p90: rank(0.9),
        pixels,
        kernels: match extractor {
            Extractor::Cpu(c) => Some(c.kernels().to_string()),
            #[cfg(feature = "gpu")]
            _ => None,
        },
        kernel_set: match extractor {
            Extractor::Cpu(c) => Some(c.kernel_set()),
            #[cfg(feature = "gpu")]
            _ => None,
        },
        multiply_adds,
        peak: match (peak, &*extractor) {
            (true, Extractor::Cpu(c)) => {
                let per = crate::fma_rate(c.config().precision, c.threads(), 0.2);
                let limit = c.threads() as f64 * per / multiply_adds.max(1) as f64;
                Some(Peak {
                    fma_per_thread: per,
                    limit_fps: limit,
                    fraction: done as f64 / secs / limit,
                })
            }
            _ => None,
        },
        precision: match extractor {
            Extractor::Cpu(c) => c.config().precision.to_string(),
            #[cfg(feature = "gpu")]
            _ => "f32".to_string(),
        },
        stream,
        distinct: sets,
        interval_ms,
        dispatches: None,
        submitted: None,
        passes: None,
        host_ms: None,
        tuning: None,
        subgroups: None,
    }
    .with_gpu(extractor))
}

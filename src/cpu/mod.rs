//! The CPU feature engine: crop → subsample → pyramid → per-band autocorrelation sums →
//! normalisation → combination (SPEC §1-§3), in f64 (or, `precision = "f32"`, the pyramid and
//! products in f32), with all scratch owned by a per-size plan.
//!
//! Two engines compute the pyramid and sums: the streamed one ([`crate::cpu::stream`], both
//! scale spacings), which stores only each octave's quarter-size input, and the planar one
//! (pyramid planes, then sums over fixed row blocks), for octave spacing with a level too
//! narrow for the streamed pyrUp (a half row under 3 columns).
//!
//! Parallelism: one frame's stripes (streamed) or row blocks (planar), both fixed by the size
//! alone, run on the thread pool and are added in order, so the result does not depend on the
//! thread count; a batch gives each worker whole frames instead.

pub(crate) mod autocorr;
pub(crate) mod isa;
pub(crate) mod lanes;
mod peak;
mod planar;
pub mod pyramid;
pub(crate) mod simd;
pub(crate) mod stream;
pub(crate) mod team;

use crate::config::Precision;
use crate::config::{FeatureConfig, Stereo};
use crate::error::{Error, Result};
use crate::frame::{AsFrame, Frame};
use crate::plane::Plane;
use crate::spec::FeatureSpec;
pub use autocorr::KernelSet;
use autocorr::MaskPlan;
pub use peak::fma_rate;
use planar::Planar;
use pyramid::pyr_down;
use rayon::prelude::*;
use stream::{Image, Streamed};
use team::Team;

/// Everything one frame of one input size needs; allocated once per size.
#[derive(Debug, Clone)]
struct FramePlan {
    spec: FeatureSpec,
    cropped: Plane,
    sub: [Plane; 2],
    tmp: Plane,
    engine: Engine,
    /// Per band: raw sums, then Σ b².
    band_sums: Vec<f64>,
}

/// The two engines, one result: the streamed one for the configurations it covers
/// ([`stream::supports`]), in f64 or (`precision = "f32"`) f32, the planar one (f64) for the
/// rest.
#[derive(Debug, Clone)]
enum Engine {
    Streamed(Streamed<f64>),
    Streamed32(Streamed<f32>),
    /// Boxed: its buffers and plans are several times the streamed engine's handle.
    Planar(Box<Planar>),
}

impl FramePlan {
    fn new(spec: FeatureSpec, masks: &MaskPlan) -> FramePlan {
        let cfg = &spec.config;
        let (w, h) = spec.base;
        let engine = if stream::supports(cfg, w) {
            match cfg.precision {
                Precision::F64 => Engine::Streamed(Streamed::new(cfg, w, h, masks)),
                Precision::F32 => Engine::Streamed32(Streamed::new(cfg, w, h, masks)),
            }
        } else {
            Engine::Planar(Box::new(Planar::new(&spec)))
        };
        FramePlan {
            band_sums: vec![0.0; spec.bands.len() * (spec.masks_len() + 1)],
            cropped: Plane::default(),
            sub: [Plane::default(), Plane::default()],
            tmp: Plane::default(),
            engine,
            spec,
        }
    }

    /// Features of one image into `out` (length `spec.image_len()`); `plane` is the image
    /// itself when it is an f64 plane (the planar engine then reads it without a copy).
    /// Returns whether a band had no contrast ([`FeatureSpec::finish`]).
    fn run(
        &mut self,
        image: &Frame,
        plane: Option<&Plane>,
        masks: &MaskPlan,
        workers: Option<&Workers>,
        out: &mut [f64],
    ) -> bool {
        self.sums(image, plane, masks, workers);
        // Normalise and combine (SPEC §3.2-§3.3).
        self.spec.finish(&self.band_sums, masks.orders(), out) > 0
    }

    /// The raw per-band sums of one image into `self.band_sums`: crop, then subsample (SPEC
    /// §1), then the engine.
    fn sums(
        &mut self,
        image: &Frame,
        plane: Option<&Plane>,
        masks: &MaskPlan,
        workers: Option<&Workers>,
    ) {
        let cfg = &self.spec.config;
        let [cl, cr, ct, cb] = cfg.crop.map(|v| v as usize);
        let (w, h) = (image.width() - cl - cr, image.height() - ct - cb);
        let halvings = cfg.subsample as usize;
        let team = workers.map(|w| &w.team);
        let sums = &mut self.band_sums;
        if halvings == 0 {
            // The crop is an offset: the engine reads (or converts) the rows where they are.
            let at = Image {
                frame: *image,
                x0: cl,
                y0: ct,
            };
            match &mut self.engine {
                Engine::Streamed(streamed) => return streamed.run(at, masks, sums, team),
                Engine::Streamed32(streamed) => return streamed.run(at, masks, sums, team),
                Engine::Planar(_) => {}
            }
        }
        let mut base: &Plane = match plane {
            Some(p) if cfg.crop == [0; 4] => p,
            _ => {
                image.gray_rect_into(cl, ct, w, h, &mut self.cropped);
                &self.cropped
            }
        };
        for i in 0..halvings {
            // Ping-pong between the two scratch planes: step i writes sub[i % 2].
            let [s0, s1] = &mut self.sub;
            let (src, dst): (&Plane, &mut Plane) = match i {
                0 => (base, s0),
                _ if i % 2 == 1 => (&*s0, s1),
                _ => (&*s1, s0),
            };
            pyr_down(src, dst, &mut self.tmp);
        }
        if halvings > 0 {
            base = &self.sub[(halvings - 1) % 2];
        }
        let at = Image {
            frame: Frame::from(base),
            x0: 0,
            y0: 0,
        };
        match &mut self.engine {
            Engine::Streamed(streamed) => streamed.run(at, masks, sums, team),
            Engine::Streamed32(streamed) => streamed.run(at, masks, sums, team),
            Engine::Planar(planar) => planar.run(cfg, base, masks, workers.map(|w| &w.pool), sums),
        }
    }
}

/// The threads of an extractor with more than one: the team runs the streamed engine's stripes
/// (a frame's sections start without a hand-off, see [`crate::cpu::team`]), the rayon pool the planar
/// engine (whose pyramid and sums use rayon), a batch's frames and the finite check.
struct Workers {
    pool: rayon::ThreadPool,
    team: Team,
}

/// Most worker threads per core an extractor starts.
pub const MAX_THREADS_PER_CORE: usize = 4;

/// Builds feature vectors from images on the CPU. Build it once from a configuration, then call
/// it per frame: plans are kept per input size and reused, so the steady state allocates nothing.
pub struct CpuExtractor {
    config: FeatureConfig,
    masks: MaskPlan,
    workers: Option<Box<Workers>>,
    threads: usize,
    /// Plans for the current input size: one per batch worker (the first also serves `extract`).
    plans: Vec<FramePlan>,
    /// The plan of band-shift training (more bands), made on first use.
    shifted: Option<Box<FramePlan>>,
    /// Whether the last call's frame (any frame of a batch) had a band without contrast.
    degenerate: bool,
}

impl CpuExtractor {
    /// An extractor using every core.
    pub fn new(config: &FeatureConfig) -> Result<CpuExtractor> {
        Self::with_threads(config, 0)
    }

    /// An extractor on `threads` worker threads (0: one per core; 1: the calling thread only;
    /// more than 4 per core (`MAX_THREADS_PER_CORE`) are capped there, with a warning: a frame is
    /// cut into at most 16 stripes, and thousands of threads only cost start-up time).
    pub fn with_threads(config: &FeatureConfig, threads: usize) -> Result<CpuExtractor> {
        config.validate()?;
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let cap = cores * MAX_THREADS_PER_CORE;
        let threads = match threads {
            0 => cores,
            t if t > cap => {
                log::warn!("{t} threads asked for on {cores} cores: using {cap}");
                cap
            }
            t => t,
        };
        let workers = if threads > 1 {
            let failed = |e: &dyn std::fmt::Display| {
                Error::invalid(
                    "threads",
                    threads,
                    format!("a thread count the OS can start ({e})"),
                )
            };
            Some(Box::new(Workers {
                pool: rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .thread_name(|i| format!("vctx-cpu-{i}"))
                    .build()
                    .map_err(|e| failed(&e))?,
                team: Team::new(threads).map_err(|e| failed(&e))?,
            }))
        } else {
            None
        };
        let grid = config.grid;
        let masks = crate::masks::mask_table(grid, &config.orders);
        Ok(CpuExtractor {
            config: config.clone(),
            masks: MaskPlan::new(&masks, grid.radius()),
            workers,
            threads,
            plans: Vec::new(),
            shifted: None,
            degenerate: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &FeatureConfig {
        &self.config
    }

    /// Worker threads.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// No frame follows soon (e.g. a service waiting for its next request): the worker
    /// threads stop spinning for the next section and park until it comes, leaving the cores
    /// to other threads. Extraction is unchanged; the next frame only starts with a wake-up.
    pub fn rest(&self) {
        if let Some(w) = &self.workers {
            w.team.rest();
        }
    }

    /// The kernel variant in use: `"avx512"`, `"avx2"` or `"baseline"` (the best the CPU
    /// has, capped by `VCTX_ISA`).
    pub fn kernels(&self) -> &'static str {
        isa::isa().name()
    }

    /// What sums the configuration's masks here: the ISA, its registers and the kernel's
    /// passes (`vctx bench` prints it).
    pub fn kernel_set(&self) -> KernelSet {
        match self.config.precision {
            Precision::F64 => self.masks.kernel_set::<f64>(),
            Precision::F32 => self.masks.kernel_set::<f32>(),
        }
    }

    /// Length of one sample's feature vector.
    pub fn descriptor_len(&self) -> usize {
        crate::spec::descriptor_len(&self.config)
    }

    /// Whether the frame of the last successful call (any frame of a batch, either image of a
    /// pair) had a band without contrast: a constant frame, such as a black camera frame at
    /// night. Its features are finite (SPEC §3.2: such a band contributes zeros under
    /// `intensity = "rms"`); callers report it (the service's `"degenerate": true`).
    pub fn degenerate(&self) -> bool {
        self.degenerate
    }

    /// Makes sure `count` plans exist for `width` x `height`.
    fn ensure_plans(&mut self, width: usize, height: usize, count: usize) -> Result<()> {
        if self
            .plans
            .first()
            .is_some_and(|p| p.spec.input != (width, height))
        {
            self.plans.clear();
        }
        if self.plans.len() < count {
            let spec = FeatureSpec::new(&self.config, width, height)?;
            while self.plans.len() < count {
                self.plans.push(FramePlan::new(spec.clone(), &self.masks));
            }
        }
        Ok(())
    }

    /// [`crate::spec::check_frames`] on the extractor's rayon pool when it has one (the finite
    /// check is memory-bound).
    fn check_images<F: AsFrame + Sync>(&self, images: &[F]) -> Result<()> {
        let frames = images.iter().map(AsFrame::as_frame);
        match &self.workers {
            Some(w) => w.pool.install(|| crate::spec::check_frames(frames, true)),
            None => crate::spec::check_frames(frames, false),
        }
    }

    /// Whether a non-finite pixel is found from the features instead of before them: without
    /// a crop every pixel reaches every band's order-0 sum and rms (a product with ±∞ or NaN is
    /// never finite, and B's weights are positive), so a frame whose features are all finite
    /// has finite pixels, and the pixels are only read again (for the error) when a feature is
    /// not. That saves a pass over the frame (~5% of a 640x480 one). With a crop, pixels outside
    /// it reach nothing, so they are checked first, as an unused NaN is still an error.
    /// Integer pixels (camera frames) cannot be NaN and are never checked.
    fn checks_after(&self) -> bool {
        self.config.crop == [0; 4]
    }

    /// `extract` (the features of `images` into `out`) with the finite-pixel check before it,
    /// or after it under [`Self::checks_after`]: then a failure or a non-finite feature is the
    /// pixels' error when they have one, the error the check before would have given.
    fn checked<F: AsFrame + Sync>(
        &mut self,
        images: &[F],
        out: &mut [f64],
        extract: impl FnOnce(&mut Self, &mut [f64]) -> Result<()>,
    ) -> Result<()> {
        for im in images {
            im.as_frame().check_len()?;
        }
        if !self.checks_after() {
            self.check_images(images)?;
            return extract(self, out);
        }
        let result = extract(self, out);
        if result.is_err() || out.iter().any(|v| !v.is_finite()) {
            self.check_images(images)?;
        }
        result
    }

    /// Features of one image (ignoring the stereo setting) into `out` (`image_len` values).
    fn image_into<F: AsFrame + Sync>(&mut self, image: &F, out: &mut [f64]) -> Result<()> {
        self.checked(std::slice::from_ref(image), out, |ex, out| {
            let frame = image.as_frame();
            ex.ensure_plans(frame.width(), frame.height(), 1)?;
            let workers = ex.workers.as_deref();
            ex.degenerate |= ex.plans[0].run(&frame, image.as_plane(), &ex.masks, workers, out);
            Ok(())
        })
    }

    /// The feature vector of one mono image (`descriptor_len` values, `stereo` must be
    /// `mono`): an f64 [`Plane`] or a borrowed camera [`Frame`].
    pub fn extract_into<F: AsFrame + Sync>(&mut self, image: &F, out: &mut [f64]) -> Result<()> {
        crate::spec::check_mono_output(&self.config, "a single image", 1, out.len())?;
        self.degenerate = false;
        self.image_into(image, out)
    }

    /// The feature vector of one mono image.
    pub fn extract<F: AsFrame + Sync>(&mut self, image: &F) -> Result<Vec<f64>> {
        let mut out = vec![0.0; self.descriptor_len()];
        self.extract_into(image, &mut out)?;
        Ok(out)
    }

    /// The feature vector of one camera frame (the same as [`Self::extract`]).
    pub fn extract_frame(&mut self, frame: &Frame) -> Result<Vec<f64>> {
        self.extract(frame)
    }

    /// Band-shift training samples of one mono image (SPEC §9.1): the image's bands 0 ..
    /// S − 1 + `shifts`, and for each shift s = 0 ..= `shifts` the vector of bands s .. s + S − 1
    /// (added or concatenated as configured). The first is [`Self::extract`]'s vector. An image
    /// too small for S + `shifts` bands is an error that says so.
    pub fn extract_shifts<F: AsFrame + Sync>(
        &mut self,
        image: &F,
        shifts: usize,
    ) -> Result<Vec<Vec<f64>>> {
        if shifts == 0 {
            return Ok(vec![self.extract(image)?]);
        }
        crate::spec::check_mono_output(
            &self.config,
            "band-shift training",
            1,
            self.descriptor_len(),
        )?;
        let wide = self.config.with_extra_bands(shifts as u32)?;
        let frame = image.as_frame();
        frame.check_len()?;
        if !frame.all_finite() {
            return Err(Error::NonFinite {
                source_name: "image".into(),
                message: "pixel values must be finite".into(),
            });
        }
        let (w, h) = (frame.width(), frame.height());
        let fits = self
            .shifted
            .as_ref()
            .is_some_and(|p| p.spec.input == (w, h) && p.spec.bands.len() == wide.scales as usize);
        if !fits {
            let spec = FeatureSpec::new(&wide, w, h).map_err(|e| match e {
                Error::ImageTooSmall {
                    source_name,
                    width,
                    height,
                    min_width,
                    min_height,
                    what,
                } => Error::ImageTooSmall {
                    source_name,
                    width,
                    height,
                    min_width,
                    min_height,
                    what: format!(
                        "{what}: {} scales + scale_shifts = {shifts}",
                        self.config.scales
                    ),
                },
                other => other,
            })?;
            let masks = MaskPlan::new(&spec.masks, wide.grid.radius());
            self.shifted = Some(Box::new(FramePlan::new(spec, &masks)));
        }
        let plan = self.shifted.as_mut().expect("made above");
        plan.sums(
            &frame,
            image.as_plane(),
            &self.masks,
            self.workers.as_deref(),
        );
        let scales = self.config.scales as usize;
        let n = crate::spec::image_len(&self.config);
        let mut degenerate = 0;
        let samples = (0..=shifts)
            .map(|s| {
                let mut v = vec![0.0; n];
                let bands = s..s + scales;
                degenerate +=
                    plan.spec
                        .finish_bands(&plan.band_sums, self.masks.orders(), bands, &mut v);
                v
            })
            .collect();
        self.degenerate = degenerate > 0;
        Ok(samples)
    }

    /// The samples of a stereo pair under the configured `stereo` mode: one vector for `mono`
    /// (left only), `add` and `concat`; two (left, right) for `pair`.
    pub fn extract_pair<F: AsFrame + Sync>(
        &mut self,
        left: &F,
        right: &F,
    ) -> Result<Vec<Vec<f64>>> {
        crate::spec::check_pair(&left.as_frame(), &right.as_frame())?;
        self.degenerate = false;
        let n = crate::spec::image_len(&self.config);
        let mut l = vec![0.0; n];
        self.image_into(left, &mut l)?;
        if self.config.stereo == Stereo::Mono {
            return Ok(vec![l]);
        }
        let mut r = vec![0.0; n];
        self.image_into(right, &mut r)?;
        Ok(crate::spec::combine_pair(self.config.stereo, l, r))
    }

    /// Feature vectors of a batch of equally sized mono images into `out`
    /// (`images.len() * descriptor_len` values), whole frames spread over the workers.
    pub fn extract_batch<F: AsFrame + Sync>(
        &mut self,
        images: &[F],
        out: &mut [f64],
    ) -> Result<()> {
        crate::spec::check_mono_output(&self.config, "extract_batch", images.len(), out.len())?;
        if images.is_empty() {
            return Ok(());
        }
        self.checked(images, out, |ex, out| ex.batch_into(images, out))
    }

    /// [`Self::extract_batch`] after its checks.
    fn batch_into<F: AsFrame + Sync>(&mut self, images: &[F], out: &mut [f64]) -> Result<()> {
        let d = self.descriptor_len();
        let first = images[0].as_frame();
        // check_frames's size rule, which it no longer meets first when the pixels are checked
        // after (see `checks_after`).
        crate::spec::check_frame_sizes(images.iter().map(AsFrame::as_frame))?;
        let workers = self.threads.min(images.len()).max(1);
        self.ensure_plans(first.width(), first.height(), workers)?;
        let per = images.len().div_ceil(workers);
        let masks = &self.masks;
        let plans = &mut self.plans[..workers];
        // Whether any of a worker's frames was degenerate.
        let job = |(plan, (ims, outs)): (&mut FramePlan, (&[F], &mut [f64]))| -> bool {
            let mut any = false;
            for (im, o) in ims.iter().zip(outs.chunks_mut(d)) {
                any |= plan.run(&im.as_frame(), im.as_plane(), masks, None, o);
            }
            any
        };
        // Whole frames per worker: rayon's hand-offs are paid once per batch, not per frame.
        self.degenerate = match &self.workers {
            Some(w) if workers > 1 => w.pool.install(|| {
                plans
                    .par_iter_mut()
                    .zip(images.par_chunks(per).zip(out.par_chunks_mut(per * d)))
                    .map(job)
                    .reduce(|| false, |a, b| a | b)
            }),
            _ => plans
                .iter_mut()
                .zip(images.chunks(per).zip(out.chunks_mut(per * d)))
                .map(job)
                .fold(false, |a, b| a | b),
        };
        Ok(())
    }
}

#[cfg(test)]
mod tests;

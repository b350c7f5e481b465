//! The CPU feature engine: crop → subsample → pyramid → per-band autocorrelation sums →
//! normalisation → combination (SPEC §1-§3), in f64, with all scratch owned by a per-size plan.
//!
//! Two engines compute the pyramid and sums: the streamed one ([`crate::stream`], half-octave
//! spacing, the default), which stores only each octave's quarter-size input, and the planar
//! one (pyramid planes, then sums over fixed row blocks) for octave spacing.
//!
//! Parallelism: one frame's stripes (streamed) or row blocks (planar), both fixed by the size
//! alone, run on the thread pool and are added in order, so the result does not depend on the
//! thread count; a batch gives each worker whole frames instead.

use crate::autocorr::{block_sum_squares, block_sums, row_blocks, MaskPlan, RowBlock};
use crate::config::{Border, FeatureConfig, FeatureKind, Intensity, Stereo};
use crate::error::{Error, Result};
use crate::plane::Plane;
use crate::pyramid::{pyr_down, Pyramid};
use crate::spec::FeatureSpec;
use crate::stream::Streamed;
use crate::team::Team;
use rayon::prelude::*;

/// Pixels per row block: large enough to amortise a task, small enough to balance two cores.
const BLOCK_PIXELS: usize = 8192;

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
/// ([`Streamed::supports`]), the planar one for the rest.
#[derive(Debug, Clone)]
enum Engine {
    Streamed(Streamed),
    /// Boxed: its buffers and plans are several times the streamed engine's handle.
    Planar(Box<Planar>),
}

/// Pyramid planes, then the sums over fixed row blocks of each band.
#[derive(Debug, Clone)]
struct Planar {
    pyramid: Pyramid,
    /// The planes the sums read: the band itself, centred (acv) and/or zero-padded.
    work: Vec<Plane>,
    /// (band, block) of every task, in the fixed summation order.
    tasks: Vec<(usize, RowBlock)>,
    /// Per task: the mask sums then Σ b².
    partial: Vec<f64>,
    /// Per row of the tallest band: its sum (for acv's means).
    row_sums: Vec<f64>,
}

impl FramePlan {
    fn new(spec: FeatureSpec, masks: &MaskPlan) -> FramePlan {
        let cfg = &spec.config;
        let engine = if Streamed::supports(cfg) {
            let streamed = Streamed::new(cfg, spec.base.0, spec.base.1, masks);
            debug_assert_eq!(streamed.band_sizes(), spec.bands);
            Engine::Streamed(streamed)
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

    /// Features of one image into `out` (length `spec.image_len()`).
    fn run(
        &mut self,
        image: &Plane,
        masks: &MaskPlan,
        workers: Option<&Workers>,
        out: &mut [f64],
    ) -> Result<()> {
        let cfg = &self.spec.config;
        // Crop, then subsample (SPEC §1).
        let [cl, cr, ct, cb] = cfg.crop.map(|v| v as usize);
        let mut base: &Plane = image;
        if cfg.crop != [0; 4] {
            self.cropped.copy_rect_from(
                image,
                cl,
                ct,
                image.width - cl - cr,
                image.height - ct - cb,
            );
            base = &self.cropped;
        }
        let halvings = cfg.subsample as usize;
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
        let sums = &mut self.band_sums;
        match &mut self.engine {
            Engine::Streamed(streamed) => streamed.run(base, masks, sums, workers.map(|w| &w.team)),
            Engine::Planar(planar) => planar.run(cfg, base, masks, workers.map(|w| &w.pool), sums),
        }
        // Normalise and combine (SPEC §3.2-§3.3).
        self.spec.finish(&self.band_sums, masks.orders(), out)
    }
}

impl Planar {
    fn new(spec: &FeatureSpec) -> Planar {
        let cfg = &spec.config;
        let r = cfg.grid.radius();
        let pyramid = Pyramid::new(
            cfg.scale_dist,
            cfg.filter,
            cfg.scales as usize,
            spec.base.0,
            spec.base.1,
        );
        let mut tasks = Vec::new();
        let mut work = Vec::new();
        for (b, &(w, h)) in spec.bands.iter().enumerate() {
            let blocks = match cfg.border {
                Border::Valid => {
                    let direct = cfg.features == FeatureKind::Acf;
                    work.push(if direct {
                        Plane::default()
                    } else {
                        Plane::zeros(w, h)
                    });
                    row_blocks(r, h - r, r, w - 2 * r, BLOCK_PIXELS)
                }
                Border::Zero => {
                    work.push(Plane::zeros(w + 2 * r, h + 2 * r));
                    row_blocks(r, h + r, r, w, BLOCK_PIXELS)
                }
            };
            tasks.extend(blocks.into_iter().map(|blk| (b, blk)));
        }
        Planar {
            partial: vec![0.0; tasks.len() * (spec.masks_len() + 1)],
            row_sums: vec![0.0; spec.bands.iter().map(|b| b.1).max().unwrap_or(0)],
            pyramid,
            work,
            tasks,
        }
    }

    /// The raw sums (then Σ b²) of every band of `base` into `band_sums`.
    fn run(
        &mut self,
        cfg: &FeatureConfig,
        base: &Plane,
        masks: &MaskPlan,
        pool: Option<&rayon::ThreadPool>,
        band_sums: &mut [f64],
    ) {
        // One hand-off into the pool per frame: each `install` from outside it parks this
        // thread and wakes a worker (~30 µs here), and a frame has a parallel section per blur,
        // per band copy and for the sums.
        match pool {
            Some(p) => p.install(|| self.sections(cfg, base, masks, true, band_sums)),
            None => self.sections(cfg, base, masks, false, band_sums),
        }
    }

    /// [`Self::run`]'s work, its sections in parallel on the current pool when `parallel`.
    fn sections(
        &mut self,
        cfg: &FeatureConfig,
        base: &Plane,
        masks: &MaskPlan,
        parallel: bool,
        band_sums: &mut [f64],
    ) {
        let r = cfg.grid.radius();
        let stride = masks.len() + 1;
        let pyramid = &mut self.pyramid;
        pyramid.parallel = parallel;
        pyramid.build(base);

        // The planes the sums read: the bands themselves for acf with the valid border, else
        // centred and/or zero-padded copies. Both passes run over rows on the pool: serial,
        // they were a fifth of an acv frame on two threads, with the other core idle.
        let direct = cfg.features == FeatureKind::Acf && cfg.border == Border::Valid;
        for (band, work) in pyramid.bands.iter().zip(self.work.iter_mut()) {
            if direct {
                break;
            }
            let mean = match cfg.features {
                FeatureKind::Acf => 0.0,
                FeatureKind::Acv => {
                    let rows = &mut self.row_sums[..band.height];
                    let sum_rows = |(s, row): (&mut f64, &[f64])| *s = row.iter().sum::<f64>();
                    match parallel {
                        true => rows
                            .par_iter_mut()
                            .zip(band.data.par_chunks(band.width))
                            .for_each(sum_rows),
                        false => rows
                            .iter_mut()
                            .zip(band.data.chunks(band.width))
                            .for_each(sum_rows),
                    }
                    // Rows added in order: the bits do not depend on the thread count.
                    rows.iter().sum::<f64>() / band.data.len() as f64
                }
            };
            // Work row y + pad (from column pad) = band row y − mean.
            let pad = match cfg.border {
                Border::Valid => 0,
                Border::Zero => r,
            };
            let ww = work.width;
            let rows = &mut work.data[pad * ww..(pad + band.height) * ww];
            let centre = |(dst, src): (&mut [f64], &[f64])| {
                for (w, b) in dst[pad..pad + src.len()].iter_mut().zip(src) {
                    *w = b - mean;
                }
            };
            match parallel {
                true => rows
                    .par_chunks_mut(ww)
                    .zip(band.data.par_chunks(band.width))
                    .for_each(centre),
                false => rows
                    .chunks_mut(ww)
                    .zip(band.data.chunks(band.width))
                    .for_each(centre),
            }
        }

        // Sums over fixed row blocks, in parallel, then added in block order.
        let rms = cfg.intensity == Intensity::Rms;
        let planes = if direct { &pyramid.bands } else { &self.work };
        let job = |(&(b, blk), part): (&(usize, RowBlock), &mut [f64])| {
            part.fill(0.0);
            let plane = &planes[b];
            block_sums(
                masks,
                &plane.data,
                plane.width,
                blk,
                &mut part[..stride - 1],
            );
            if rms {
                part[stride - 1] = block_sum_squares(&plane.data, plane.width, blk);
            }
        };
        match parallel && self.tasks.len() > 1 {
            true => self
                .tasks
                .par_iter()
                .zip(self.partial.par_chunks_mut(stride))
                .for_each(job),
            false => self
                .tasks
                .iter()
                .zip(self.partial.chunks_mut(stride))
                .for_each(job),
        }
        band_sums.fill(0.0);
        for (&(b, _), part) in self.tasks.iter().zip(self.partial.chunks(stride)) {
            for (acc, v) in band_sums[b * stride..(b + 1) * stride].iter_mut().zip(part) {
                *acc += v;
            }
        }
    }
}

/// The threads of an extractor with more than one: the team runs the streamed engine's stripes
/// (a frame's sections start without a hand-off, see [`crate::team`]), the rayon pool the planar
/// engine (whose pyramid and sums use rayon), a batch's frames and the finite check.
struct Workers {
    pool: rayon::ThreadPool,
    team: Team,
}

/// Builds feature vectors from images on the CPU. Build it once from a configuration, then call
/// it per frame: plans are kept per input size and reused, so the steady state allocates nothing.
pub struct CpuExtractor {
    config: FeatureConfig,
    masks: MaskPlan,
    workers: Option<Box<Workers>>,
    threads: usize,
    /// Plans for the current input size: one per batch worker (the first also serves `extract`).
    plans: Vec<FramePlan>,
}

impl CpuExtractor {
    /// An extractor using every core.
    pub fn new(config: &FeatureConfig) -> Result<CpuExtractor> {
        Self::with_threads(config, 0)
    }

    /// An extractor on `threads` worker threads (0: one per core; 1: the calling thread only).
    pub fn with_threads(config: &FeatureConfig, threads: usize) -> Result<CpuExtractor> {
        config.validate()?;
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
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

    /// Length of one sample's feature vector.
    pub fn descriptor_len(&self) -> usize {
        crate::spec::descriptor_len(&self.config)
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

    /// [`crate::spec::check_batch`] on the extractor's rayon pool when it has one (the finite
    /// check is memory-bound).
    fn check_images(&self, images: &[Plane]) -> Result<()> {
        match &self.workers {
            Some(w) => w
                .pool
                .install(|| crate::spec::check_batch(images.iter(), true)),
            None => crate::spec::check_batch(images.iter(), false),
        }
    }

    /// Whether a non-finite pixel is found from the features instead of before them: without
    /// a crop every pixel reaches every band's order-0 sum and rms (a product with ±∞ or NaN is
    /// never finite, and B's weights are positive), so a frame whose features are all finite
    /// has finite pixels, and the pixels are only read again (for the error) when a feature is
    /// not. That saves a pass over the frame (~5% of a 640x480 one). With a crop, pixels outside
    /// it reach nothing, so they are checked first, as an unused NaN is still an error.
    fn checks_after(&self) -> bool {
        self.config.crop == [0; 4]
    }

    /// `extract` (the features of `images` into `out`) with the finite-pixel check before it,
    /// or after it under [`Self::checks_after`]: then a failure or a non-finite feature is the
    /// pixels' error when they have one, the error the check before would have given.
    fn checked(
        &mut self,
        images: &[Plane],
        out: &mut [f64],
        extract: impl FnOnce(&mut Self, &mut [f64]) -> Result<()>,
    ) -> Result<()> {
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
    fn image_into(&mut self, image: &Plane, out: &mut [f64]) -> Result<()> {
        self.checked(std::slice::from_ref(image), out, |ex, out| {
            ex.ensure_plans(image.width, image.height, 1)?;
            let workers = ex.workers.as_deref();
            ex.plans[0].run(image, &ex.masks, workers, out)
        })
    }

    /// The feature vector of one mono image (`descriptor_len` values, `stereo` must be `mono`).
    pub fn extract_into(&mut self, image: &Plane, out: &mut [f64]) -> Result<()> {
        crate::spec::check_mono_output(&self.config, "a single image", 1, out.len())?;
        self.image_into(image, out)
    }

    /// The feature vector of one mono image.
    pub fn extract(&mut self, image: &Plane) -> Result<Vec<f64>> {
        let mut out = vec![0.0; self.descriptor_len()];
        self.extract_into(image, &mut out)?;
        Ok(out)
    }

    /// The samples of a stereo pair under the configured `stereo` mode: one vector for `mono`
    /// (left only), `add` and `concat`; two (left, right) for `pair`.
    pub fn extract_pair(&mut self, left: &Plane, right: &Plane) -> Result<Vec<Vec<f64>>> {
        crate::spec::check_pair(left, right)?;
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
    pub fn extract_batch(&mut self, images: &[Plane], out: &mut [f64]) -> Result<()> {
        crate::spec::check_mono_output(&self.config, "extract_batch", images.len(), out.len())?;
        if images.is_empty() {
            return Ok(());
        }
        self.checked(images, out, |ex, out| ex.batch_into(images, out))
    }

    /// [`Self::extract_batch`] after its checks.
    fn batch_into(&mut self, images: &[Plane], out: &mut [f64]) -> Result<()> {
        let d = self.descriptor_len();
        let first = &images[0];
        // check_batch's size rule, which it no longer meets first when the pixels are checked
        // after (see `checks_after`).
        crate::spec::check_batch_sizes(images)?;
        let workers = self.threads.min(images.len()).max(1);
        self.ensure_plans(first.width, first.height, workers)?;
        let per = images.len().div_ceil(workers);
        let masks = &self.masks;
        let plans = &mut self.plans[..workers];
        let job = |(plan, (ims, outs)): (&mut FramePlan, (&[Plane], &mut [f64]))| -> Result<()> {
            for (im, o) in ims.iter().zip(outs.chunks_mut(d)) {
                plan.run(im, masks, None, o)?;
            }
            Ok(())
        };
        // Whole frames per worker: rayon's hand-offs are paid once per batch, not per frame.
        match &self.workers {
            Some(w) if workers > 1 => w.pool.install(|| {
                plans
                    .par_iter_mut()
                    .zip(images.par_chunks(per).zip(out.par_chunks_mut(per * d)))
                    .try_for_each(job)
            }),
            _ => plans
                .iter_mut()
                .zip(images.chunks(per).zip(out.chunks_mut(per * d)))
                .try_for_each(job),
        }?;
        Ok(())
    }
}

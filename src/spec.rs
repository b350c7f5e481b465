//! A validated feature configuration for one input size: it knows the base size after crop and
//! subsampling, every band's size, the mask table and the descriptor length (SPEC §1-§3).

use crate::config::{BandNorm, Border, Combine, FeatureConfig, Intensity, Normalize, Stereo};
use crate::cpu::pyramid::{band_sizes, halvings_to_last_band, min_size_for};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::masks::{mask_table, Mask};

/// A [`FeatureConfig`] checked against an input size.
#[derive(Clone, Debug)]
pub struct FeatureSpec {
    /// The configuration.
    pub config: FeatureConfig,
    /// Input image size (width, height), before crop and subsampling.
    pub input: (usize, usize),
    /// Base image size after crop and subsampling: the pyramid's level 0.
    pub base: (usize, usize),
    /// Band sizes (width, height), finest first.
    pub bands: Vec<(usize, usize)>,
    /// The mask table.
    pub masks: Vec<Mask>,
}

impl FeatureSpec {
    /// Validates `config` for `width` x `height` input images. An image too small for the
    /// pyramid is an error naming its size and the smallest accepted size.
    pub fn new(config: &FeatureConfig, width: usize, height: usize) -> Result<FeatureSpec> {
        config.validate()?;
        let [l, r, t, b] = config.crop.map(|v| v as usize);
        let (min_w, min_h) = Self::min_input_size(config);
        if width < min_w || height < min_h {
            return Err(Error::ImageTooSmall {
                source_name: "image".into(),
                width,
                height,
                min_width: min_w,
                min_height: min_h,
                what: config.summary(),
            });
        }
        let mut base = (width - l - r, height - t - b);
        for _ in 0..config.subsample {
            base = (base.0.div_ceil(2), base.1.div_ceil(2));
        }
        let bands = band_sizes(config.scale_dist, config.scales as usize, base.0, base.1);
        Ok(FeatureSpec {
            config: config.clone(),
            input: (width, height),
            base,
            bands,
            masks: mask_table(config.grid, &config.orders),
        })
    }

    /// The smallest input (width, height) the configuration accepts: every band at least
    /// (2r+1) x (2r+1), after crop and subsampling.
    pub fn min_input_size(config: &FeatureConfig) -> (usize, usize) {
        let side = 2 * config.grid.radius() + 1;
        let halvings = halvings_to_last_band(config.scale_dist, config.scales.max(1) as usize)
            + config.subsample;
        let m = min_size_for(side, halvings);
        let [l, r, t, b] = config.crop.map(|v| v as usize);
        (m + l + r, m + t + b)
    }

    /// Vector-lane operations the autocorrelation sums of one image need at the least
    /// (`vctx bench --peak` measures against it): per reference point of every band, one
    /// multiply-add per mask (an add for order 0) and one multiplication per distinct first
    /// displacement a_1 of the order-2 masks (the product u·v their group shares). Reference
    /// points: the valid interior (w − 2r)(h − 2r), or every pixel for `border = "zero"`.
    /// The pyramid's blurs are not counted (a few percent of it).
    pub fn multiply_adds(&self) -> u64 {
        let r = self.config.grid.radius();
        let mut firsts: Vec<_> = self
            .masks
            .iter()
            .filter(|m| m.order() == 2)
            .map(|m| m.disps[0])
            .collect();
        firsts.sort_unstable();
        firsts.dedup();
        let per_point = (self.masks.len() + firsts.len()) as u64;
        let points: usize = self
            .bands
            .iter()
            .map(|&(w, h)| match self.config.border {
                Border::Zero => w * h,
                Border::Valid => w.saturating_sub(2 * r) * h.saturating_sub(2 * r),
            })
            .sum();
        per_point * points as u64
    }

    /// Features per band (the mask count).
    pub fn masks_len(&self) -> usize {
        self.masks.len()
    }

    /// The index of the mask {0, 0} (Σ b², order 1 without displacement), when the
    /// configuration's orders include 1.
    pub fn square_mask(&self) -> Option<usize> {
        self.masks
            .iter()
            .position(|m| m.disps.as_slice() == [(0, 0)])
    }

    /// Length of one image's feature vector: masks, times scales with `combine = "concat"`.
    pub fn image_len(&self) -> usize {
        let per_band = self.masks.len();
        match self.config.combine {
            Combine::Add => per_band,
            Combine::Concat => per_band * self.bands.len(),
        }
    }

    /// Length of one sample's feature vector: twice [`Self::image_len`] for `stereo = "concat"`.
    pub fn descriptor_len(&self) -> usize {
        descriptor_len(&self.config)
    }

    /// Normalises per-band sums into one image's feature vector (SPEC §3.2-§3.3), the step the
    /// CPU and GPU engines share. `band_sums` holds, per band, the raw sums of the masks then
    /// Σ b² over the reference points (used by `intensity = "rms"`); `orders` gives each mask's
    /// order; `out` has [`Self::image_len`] values. Returns the number of *degenerate* bands:
    /// bands without contrast (Σ b² = 0, e.g. every band of a constant frame). Under
    /// `intensity = "rms"` such a band's normalised features are 0/0: it contributes zeros
    /// (docs/ARCHITECTURE.md), never NaN, and callers report the frame as degenerate.
    pub fn finish(&self, band_sums: &[f64], orders: &[usize], out: &mut [f64]) -> usize {
        self.finish_bands(band_sums, orders, 0..self.bands.len(), out)
    }

    /// [`Self::finish`] over the bands `bands` only: the sample of band-shift training
    /// (SPEC §9.1) whose first band is `bands.start`. `out` has the masks' count (add) or that
    /// times `bands.len()` (concat) values.
    pub fn finish_bands(
        &self,
        band_sums: &[f64],
        orders: &[usize],
        bands: std::ops::Range<usize>,
        out: &mut [f64],
    ) -> usize {
        let cfg = &self.config;
        let r = cfg.grid.radius();
        let nm = orders.len();
        let stride = nm + 1;
        let rms = cfg.intensity == Intensity::Rms;
        let l2 = cfg.band_norm == BandNorm::L2;
        let base_pixels = (self.base.0 * self.base.1) as f64;
        out.fill(0.0);
        let mut degenerate = 0;
        let first = bands.start;
        for (b, &(w, h)) in self.bands.iter().enumerate().take(bands.end).skip(first) {
            let n = match cfg.border {
                Border::Valid => ((w - 2 * r) * (h - 2 * r)) as f64,
                Border::Zero => (w * h) as f64,
            };
            let sums = &band_sums[b * stride..(b + 1) * stride];
            let denom = match cfg.normalize {
                Normalize::Mean => n,
                Normalize::Sum => base_pixels,
            };
            let rms_value = (sums[nm] / n).sqrt();
            // Σ b²: the rms's sums (computed with intensity = "rms"), else the order-1 mask
            // {0, 0} when the table has it (else a band's contrast is not known: not flagged).
            // Exactly zero: a NaN (from non-finite pixels) is not degenerate and stays NaN, so
            // the engines' finite checks still name the pixels.
            let energy = match rms {
                true => Some(sums[nm]),
                false => self.square_mask().map(|i| sums[i]),
            };
            if energy == Some(0.0) {
                degenerate += 1;
                if rms {
                    continue;
                }
            }
            // The band's vector (at most 219 values: on the stack, no allocation per frame).
            let mut band = [0.0f64; crate::masks::MAX_MASKS];
            let band = &mut band[..nm];
            for (i, (v, &s)) in band.iter_mut().zip(&sums[..nm]).enumerate() {
                *v = s / denom;
                if rms {
                    *v /= rms_value.powi(orders[i] as i32 + 1);
                }
            }
            if l2 {
                // SPEC §9.2: the band's shape only. A zero band stays zeros (and is flagged);
                // NaN stays NaN.
                let norm = band.iter().map(|v| v * v).sum::<f64>().sqrt();
                if norm == 0.0 {
                    if energy != Some(0.0) {
                        degenerate += 1;
                    }
                    continue;
                }
                band.iter_mut().for_each(|v| *v /= norm);
            }
            let dst = match cfg.combine {
                Combine::Add => &mut out[..nm],
                Combine::Concat => &mut out[(b - first) * nm..(b - first + 1) * nm],
            };
            for (d, v) in dst.iter_mut().zip(band.iter()) {
                *d += v;
            }
        }
        degenerate
    }

    /// Column names of a feature vector: `f{i}`, `s{band}_f{i}` (combine concat), with `l_`/`r_`
    /// prefixes for stereo concat.
    pub fn feature_names(&self) -> Vec<String> {
        feature_names(&self.config)
    }
}

/// Length of one image's vector under a configuration (masks, times scales with concat).
pub fn image_len(config: &FeatureConfig) -> usize {
    let per_band = crate::masks::mask_count(config.grid, &config.orders);
    match config.combine {
        Combine::Add => per_band,
        Combine::Concat => per_band * config.scales as usize,
    }
}

/// Descriptor length of a configuration (independent of the image size).
pub fn descriptor_len(config: &FeatureConfig) -> usize {
    let image = image_len(config);
    match config.stereo {
        Stereo::Concat => 2 * image,
        _ => image,
    }
}

/// The checks before a single image or a batch of mono images: `stereo` must be `mono`
/// (`call` names the call, e.g. "extract_batch") and `out` must hold `images` descriptors.
pub(crate) fn check_mono_output(
    config: &FeatureConfig,
    call: &str,
    images: usize,
    out: usize,
) -> Result<()> {
    if config.stereo != Stereo::Mono {
        return Err(Error::invalid(
            "features.stereo",
            config.stereo,
            format!("mono for {call}; use extract_pair for stereo"),
        ));
    }
    let expected = images * descriptor_len(config);
    if out != expected {
        return Err(Error::Length {
            what: if images == 1 {
                "feature output".into()
            } else {
                "batch feature output".into()
            },
            expected,
            got: out,
        });
    }
    Ok(())
}

/// Column names of a configuration's feature vector (see [`FeatureSpec::feature_names`]).
pub fn feature_names(config: &FeatureConfig) -> Vec<String> {
    let per_band = mask_table(config.grid, &config.orders).len();
    let image: Vec<String> = match config.combine {
        Combine::Add => (0..per_band).map(|i| format!("f{i}")).collect(),
        Combine::Concat => (0..config.scales as usize)
            .flat_map(|s| (0..per_band).map(move |i| format!("s{s}_f{i}")))
            .collect(),
    };
    match config.stereo {
        Stereo::Concat => image
            .iter()
            .map(|n| format!("l_{n}"))
            .chain(image.iter().map(|n| format!("r_{n}")))
            .collect(),
        _ => image,
    }
}

/// The samples of a stereo pair from its two image vectors (SPEC §1): `add` sums them, `concat`
/// joins them (left first), `pair` keeps both, `mono` keeps the left.
pub(crate) fn combine_pair(stereo: Stereo, left: Vec<f64>, right: Vec<f64>) -> Vec<Vec<f64>> {
    match stereo {
        Stereo::Mono => vec![left],
        Stereo::Add => vec![left.iter().zip(&right).map(|(a, b)| a + b).collect()],
        Stereo::Concat => vec![left.into_iter().chain(right).collect()],
        Stereo::Pair => vec![left, right],
    }
}

/// A stereo pair must have equal sizes.
pub(crate) fn check_pair(left: &Frame, right: &Frame) -> Result<()> {
    if (left.width(), left.height()) != (right.width(), right.height()) {
        return Err(Error::Stereo {
            left: "left".into(),
            right: "right".into(),
            message: format!(
                "sizes differ: {}x{} and {}x{}",
                left.width(),
                left.height(),
                right.width(),
                right.height()
            ),
        });
    }
    Ok(())
}

/// A batch must have one size and finite pixels; errors name the image by its index (a batch
/// of one: "image"). With `parallel`, each image's check is spread over the current rayon pool.
pub(crate) fn check_frames<'a>(
    images: impl ExactSizeIterator<Item = Frame<'a>> + Clone,
    parallel: bool,
) -> Result<()> {
    let single = images.len() == 1;
    check_frame_sizes(images.clone())?;
    for (i, im) in images.enumerate() {
        let finite = match parallel {
            true => im.all_finite_par(),
            false => im.all_finite(),
        };
        if !finite {
            return Err(Error::NonFinite {
                source_name: if single {
                    "image".into()
                } else {
                    format!("batch image {i}")
                },
                message: "pixel values must be finite".into(),
            });
        }
    }
    Ok(())
}

/// [`check_frames`]'s size rule alone.
pub(crate) fn check_frame_sizes<'a>(mut images: impl Iterator<Item = Frame<'a>>) -> Result<()> {
    let Some(first) = images.next() else {
        return Ok(());
    };
    for (i, im) in images.enumerate() {
        if (im.width(), im.height()) != (first.width(), first.height()) {
            return Err(Error::invalid(
                format!("batch image {} size", i + 1),
                format!("{}x{}", im.width(), im.height()),
                format!(
                    "{}x{} like the batch's first image",
                    first.width(),
                    first.height()
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::FeatureSpec;
    use crate::config::{Border, FeatureConfig, Grid};

    /// The multiply-add count by hand: the full 3x3 table is 1 + 5 + 29 masks, whose order-2
    /// masks start at 7 distinct first displacements ((−1, −1), (−1, 0), (−1, 1), (0, −1),
    /// (0, 0), (0, 1), (1, −1)): 42 operations per reference point. One band of 10x8: 8 x 6
    /// valid points, or all 80 with `border = "zero"`.
    #[test]
    fn multiply_adds_count_masks_and_shared_products_per_reference_point() {
        let one = FeatureConfig {
            scales: 1,
            ..FeatureConfig::thesis()
        };
        let spec = FeatureSpec::new(&one, 10, 8).unwrap();
        assert_eq!(spec.bands, [(10, 8)]);
        assert_eq!(spec.multiply_adds(), 42 * 8 * 6);
        let zero = FeatureConfig {
            border: Border::Zero,
            ..one.clone()
        };
        assert_eq!(
            FeatureSpec::new(&zero, 10, 8).unwrap().multiply_adds(),
            42 * 80
        );
        // Orders 0 and 1 only: 6 masks, no shared products.
        let low = FeatureConfig {
            orders: vec![0, 1],
            ..one.clone()
        };
        assert_eq!(
            FeatureSpec::new(&low, 10, 8).unwrap().multiply_adds(),
            6 * 48
        );
        // 5x5: 219 masks whose order-2 masks start at 21 distinct first displacements (every
        // window point but (1, 0), (2, 0), (2, 1), (2, 2): `scripts/gen_window5.py`'s table,
        // rebuilt from SPEC §3.1, lists them): 240 per point, 6 x 4 valid points.
        let five = FeatureConfig {
            grid: Grid::G5x5,
            ..one
        };
        let spec = FeatureSpec::new(&five, 10, 8).unwrap();
        assert_eq!(spec.multiply_adds(), 240 * 6 * 4);
    }
}

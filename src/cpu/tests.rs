//! Tests of the CPU engine's internals: the streamed engine against the planar pyramid and
//! block sums, and the register-window kernels' mask mapping. (The public behaviour is tested
//! in `tests/`.)

use super::autocorr::{block_sum_squares, block_sums, MaskPlan, RowBlock};
use super::isa;
use super::pyramid::Pyramid;
use super::stream::{column_strips, stripe_count, Image, Streamed, STRIP};
use crate::config::{Border, FeatureConfig, FeatureKind, Filter, Grid, Intensity, ScaleDist};
use crate::masks::mask_table;
use crate::{Frame, Plane};

/// A seeded pseudo-random plane in [0, 1) (splitmix64).
fn random_plane(width: usize, height: usize, seed: u64) -> Plane {
    let mut s = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let data = (0..width * height)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect();
    Plane {
        width,
        height,
        data,
    }
}

/// Largest |a − b| / (|b| + floor), with its index.
fn max_rel_err(a: &[f64], b: &[f64], floor: f64) -> (f64, usize) {
    assert_eq!(a.len(), b.len(), "lengths differ");
    a.iter()
        .zip(b)
        .enumerate()
        .map(|(i, (x, y))| ((x - y).abs() / (y.abs() + floor), i))
        .fold((0.0, 0), |m, v| if v.0 > m.0 { v } else { m })
}

/// The streamed engine (half-octave) against the planar pyramid + block sums it replaces: acf
/// and acv (centred by each band's mean, taken in a first pass), both borders, both filters, 1 to 7 scales, Σ b² on, both grids, the smallest accepted size,
/// odd sizes and frames tall enough to be cut into 2 and 4 stripes (whose halos and shares of
/// each band's reference rows, and with the zero border the zero rows above and below, must
/// add up to exactly the whole band), and frames wide enough (or strips narrow enough) to be
/// cut into column strips (whose halos and shares of the reference columns must too).
#[test]
fn streamed_engine_equals_planar_pyramid_and_block_sums() {
    let mut seed = 500;
    let mut stripes_seen = std::collections::BTreeSet::new();
    let (mut copied, mut striped_deep) = (false, false);
    for grid in [Grid::G3x3, Grid::G5x5] {
        let r = grid.radius();
        let plan = MaskPlan::new(&mask_table(grid, &[0, 1, 2]), r);
        for filter in [Filter::Laplace, Filter::Gauss] {
            for scales in [1u32, 2, 3, 4, 5, 7] {
                let cfg = FeatureConfig {
                    grid,
                    filter,
                    scales,
                    ..FeatureConfig::thesis()
                };
                let (mw, mh) = crate::FeatureSpec::min_input_size(&cfg);
                // 64 and 160 wide: rows that fill their lanes exactly at every octave (8m = w),
                // 65 and 161: one column past them (the reflected columns in the margins).
                let sizes = [
                    (mw, mh),
                    (mw + 5, mh + 3),
                    (mw.max(37), 493),
                    (mw, 977),
                    (mw.max(64), mh.max(40)),
                    (mw.max(65), mh.max(41)),
                    (mw.max(160), mh.max(120)),
                    (mw.max(161), mh.max(121)),
                    // Three column strips at octave 0, one (copied from row-major) at 1.
                    (mw.max(1283), mh.max(29)),
                ];
                let kinds = [FeatureKind::Acf, FeatureKind::Acv];
                let borders = [Border::Valid, Border::Zero];
                // Column strips of the default width, and of 24 columns (halos wider than
                // the strips' lanes, strips at every octave of a small frame).
                let strips = [STRIP, 24];
                let runs = sizes.into_iter().flat_map(|s| {
                    kinds.into_iter().flat_map(move |k| {
                        borders.into_iter().flat_map(move |b| {
                            strips
                                .into_iter()
                                .filter(move |&c| c == STRIP || column_strips(s.0, c) > 1)
                                .map(move |c| (s, k, b, c))
                        })
                    })
                });
                for ((w, h), features, border, strip) in runs {
                    seed += 1;
                    let img = random_plane(w, h, seed);
                    let cfg = FeatureConfig {
                        features,
                        border,
                        intensity: Intensity::Rms,
                        ..cfg.clone()
                    };
                    let mut st = Streamed::with_strips(&cfg, w, h, &plan, strip);
                    assert_eq!(st.stripes(), stripe_count(h));
                    stripes_seen.insert(st.stripes());
                    let columns = st.columns();
                    let mut w_o = w;
                    for &c in &columns {
                        assert_eq!(c, column_strips(w_o, strip));
                        w_o = w_o.div_ceil(2);
                    }
                    // A striped octave followed by one streamed whole (E_o copied into lanes).
                    copied |= columns.windows(2).any(|p| p[0] > 1 && p[1] == 1);
                    striped_deep |= columns.len() > 2 && columns[2] > 1;
                    check_against_planar(&cfg, &plan, &mut st, &img);
                }
            }
        }
    }
    assert_eq!(stripes_seen.into_iter().collect::<Vec<_>>(), vec![1, 2, 4]);
    assert!(copied && striped_deep);
}

/// Runs `st` on `img` and checks every band's sums against the planar pyramid and block sums
/// for `cfg` (acf to 1e-13; acv to 1e-12 of the products its sums cancel from).
fn check_against_planar(cfg: &FeatureConfig, plan: &MaskPlan, st: &mut Streamed<f64>, img: &Plane) {
    let (grid, filter, features, border, scales) =
        (cfg.grid, cfg.filter, cfg.features, cfg.border, cfg.scales);
    let (w, h, r) = (img.width, img.height, grid.radius());
    let stride = plan.len() + 1;
    let mut got = vec![0.0; scales as usize * stride];
    st.run(
        Image {
            frame: Frame::from(img),
            x0: 0,
            y0: 0,
        },
        plan,
        &mut got,
        None,
    );
    let mut pyr = Pyramid::new(cfg.scale_dist, filter, scales as usize, w, h);
    pyr.build(img);
    assert_eq!(pyr.bands.len(), st.band_sizes().len());
    for (b, band) in pyr.bands.iter().enumerate() {
        assert_eq!(st.band_sizes()[b], (band.width, band.height));
        let (bw, bh) = (band.width, band.height);
        // The planar engine's planes: the band (centred for acv), or a
        // zero-padded copy whose every band pixel is a reference point.
        let mut band = band.clone();
        // The uncentred band's largest value: acv's sums are compared against
        // (reference points) x max³, the size of the products they cancel from.
        let top = band.data.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if features == FeatureKind::Acv {
            let mean = band.data.iter().sum::<f64>() / band.data.len() as f64;
            band.data.iter_mut().for_each(|v| *v -= mean);
        }
        let (plane, blk) = match border {
            Border::Valid => (
                band.clone(),
                RowBlock {
                    y0: r,
                    y1: bh - r,
                    x0: r,
                    nx: bw - 2 * r,
                },
            ),
            Border::Zero => {
                let mut p = Plane::zeros(bw + 2 * r, bh + 2 * r);
                for y in 0..bh {
                    p.data[(y + r) * (bw + 2 * r) + r..][..bw].copy_from_slice(band.row(y));
                }
                (
                    p,
                    RowBlock {
                        y0: r,
                        y1: bh + r,
                        x0: r,
                        nx: bw,
                    },
                )
            }
        };
        let mut want = vec![0.0; stride];
        block_sums(plan, &plane.data, plane.width, blk, &mut want[..stride - 1]);
        want[stride - 1] = block_sum_squares(&plane.data, plane.width, blk);
        // Floor: the sums' scale, so cancelling sums are compared absolutely.
        let mut scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        // acv: the two means are summed in different orders and a centred band's
        // sums cancel, so the means' last bits show in them; against the
        // products' size they are ~1e-15 (a missing or extra row: ~1e-3).
        let tol = match features {
            FeatureKind::Acf => 1e-13,
            FeatureKind::Acv => {
                let points = (blk.y1 - blk.y0) * blk.nx;
                scale = scale.max(points as f64 * top.powi(3));
                1e-12
            }
        };
        let (e, i) = max_rel_err(&got[b * stride..(b + 1) * stride], &want, scale);
        assert!(
            e < tol,
            "{grid} {filter:?} {features:?} {border:?} {scales} scales {w}x{h} band {b}: sum {i} got {} want {}",
            got[b * stride + i],
            want[i]
        );
    }
}

/// Seeded random cases for the sweeps below (an LCG).
struct Cases(u64);

impl Cases {
    fn next(&mut self, n: usize) -> usize {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 33) % n as u64) as usize
    }

    /// A configuration (grid, filter, features, border, 1–7 scales, either spacing; intensity
    /// rms), a size from its smallest to 360 columns and 240 rows beyond (1 or 2 stripes at the
    /// first level), and a strip width of 8 to 127 columns.
    fn case(&mut self) -> (FeatureConfig, usize, usize, usize) {
        let cfg = FeatureConfig {
            grid: [Grid::G3x3, Grid::G5x5][self.next(2)],
            filter: [Filter::Laplace, Filter::Gauss][self.next(2)],
            features: [FeatureKind::Acf, FeatureKind::Acv][self.next(2)],
            border: [Border::Valid, Border::Zero][self.next(2)],
            intensity: Intensity::Rms,
            scales: 1 + self.next(7) as u32,
            scale_dist: [ScaleDist::HalfOctave, ScaleDist::Octave][self.next(2)],
            ..FeatureConfig::thesis()
        };
        let (mw, mh) = crate::FeatureSpec::min_input_size(&cfg);
        let (w, h) = (mw + self.next(360), mh + self.next(240));
        (cfg, w, h, 8 + self.next(120))
    }
}

/// Random sizes, strip widths (8 to 127 columns) and options, both scale spacings (seeded): the
/// streamed engine equals the planar one wherever the cuts fall (halos wider than a strip, odd
/// sizes, stripes of octave spacing's longer chain).
#[test]
fn streamed_engine_equals_planar_at_random_sizes_and_strips() {
    let mut cases = Cases(0x5EED);
    let (mut striped, mut octave, mut octave_stripes, mut octave_strips) = (0, 0, 0, 0);
    for case in 0..200 {
        let (cfg, w, h, strip) = cases.case();
        let grid = cfg.grid;
        let plan = MaskPlan::new(&mask_table(grid, &[0, 1, 2]), grid.radius());
        if !super::stream::supports(&cfg, w) {
            continue;
        }
        let img = random_plane(w, h, 7000 + case);
        let mut st = Streamed::with_strips(&cfg, w, h, &plan, strip);
        if cfg.scale_dist == ScaleDist::Octave {
            octave += 1;
            octave_stripes += (st.stripes() > 1) as usize;
            octave_strips += (st.columns()[0] > 1) as usize;
        }
        striped += (st.columns()[0] > 1) as usize;
        check_against_planar(&cfg, &plan, &mut st, &img);
    }
    assert!(striped >= 60, "{striped} of 200 cases striped");
    assert!(octave >= 60, "{octave} of 200 cases with octave spacing");
    assert!(
        octave_stripes >= 15,
        "{octave_stripes} octave-spacing cases cut into stripes"
    );
    assert!(
        octave_strips >= 30,
        "{octave_strips} octave-spacing cases cut into strips"
    );
}

/// The f32 streamed engine (`precision = "f32"`) against the f64 one with the same column
/// strips (8 to 127 columns: halos wider than a strip, strips at every octave), random sizes and
/// options, both spacings (seeded): every feature within SPEC §3's tolerance.
#[test]
fn f32_streamed_engine_agrees_with_f64_at_random_sizes_and_strips() {
    let mut cases = Cases(0xF32);
    let (mut striped, mut worst) = (0, 0.0f64);
    for case in 0..80 {
        let (cfg, w, h, strip) = cases.case();
        let cfg = FeatureConfig {
            intensity: [Intensity::Rms, Intensity::None][cases.next(2)],
            ..cfg
        };
        if !super::stream::supports(&cfg, w) {
            continue;
        }
        let (ratio, was_striped) = check_f32_against_f64(&cfg, w, h, strip, 9000 + case);
        striped += was_striped as usize;
        worst = worst.max(ratio);
    }
    assert!(striped >= 20, "{striped} cases striped");
    assert!(worst > 0.0);
}

/// The register-window kernels (the full 3x3 and 5x5 tables on AVX-512, AVX2 and NEON; the
/// baseline sums them by mask groups) find each mask wherever the table lists it: a reversed table gives the reversed sums, bit for bit (to 1e-13
/// where the mask groups sum it). A table one mask short is summed by the mask groups instead,
/// and agrees with the window kernel to 1e-13.
#[test]
fn the_window_kernels_map_masks_by_their_displacements() {
    let windows = isa::isa() != isa::Isa::Baseline;
    for (grid, r) in [(Grid::G3x3, 1), (Grid::G5x5, 2)] {
        let uses = |p: &MaskPlan| match grid {
            Grid::G3x3 => p.uses_window3(),
            Grid::G5x5 => p.uses_window5(),
        };
        let table = mask_table(grid, &[0, 1, 2]);
        let plan = MaskPlan::new(&table, r);
        assert_eq!(uses(&plan), windows, "{grid}");
        assert!(!plan.uses_window3() || !plan.uses_window5());
        let reversed: Vec<_> = table.iter().rev().cloned().collect();
        let rplan = MaskPlan::new(&reversed, r);
        assert_eq!(uses(&rplan), windows);
        let short = MaskPlan::new(&table[..table.len() - 1], r);
        assert!(!uses(&short));
        // 63 + 2r columns: 63 reference columns, so the last lanes hold positions past the row.
        let (w, h) = (63 + 2 * r, 9);
        let band = random_plane(w, h, 77);
        let blk = RowBlock {
            y0: r,
            y1: h - r,
            x0: r,
            nx: w - 2 * r,
        };
        let mut a = vec![0.0; table.len()];
        block_sums(&plan, &band.data, w, blk, &mut a);
        let mut b = vec![0.0; table.len()];
        block_sums(&rplan, &band.data, w, blk, &mut b);
        b.reverse();
        let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if windows {
            assert_eq!(a, b, "{grid}");
        } else {
            // The groups follow the table's order, so their summation order changes with it.
            let (e, i) = max_rel_err(&a, &b, scale);
            assert!(e < 1e-13, "{grid} mask {i}: {} reversed {}", a[i], b[i]);
        }
        let mut c = vec![0.0; table.len() - 1];
        block_sums(&short, &band.data, w, blk, &mut c);
        let (e, i) = max_rel_err(&a[..c.len()], &c, scale);
        assert!(
            e < 1e-13,
            "{grid} mask {i}: window {} groups {}",
            a[i],
            c[i]
        );
    }
}

/// The f32 streamed engine against the f64 one on one case: every feature within SPEC §3's
/// tolerance and not equal to it (so f32 really ran); returns the worst ratio to the
/// tolerance and whether the frame was cut into column strips.
fn check_f32_against_f64(
    cfg: &FeatureConfig,
    w: usize,
    h: usize,
    strip: usize,
    seed: u64,
) -> (f64, bool) {
    let grid = cfg.grid;
    let plan = MaskPlan::new(&mask_table(grid, &[0, 1, 2]), grid.radius());
    let spec = crate::FeatureSpec::new(cfg, w, h).unwrap();
    let img = random_plane(w, h, seed);
    let at = Image {
        frame: Frame::from(&img),
        x0: 0,
        y0: 0,
    };
    let n = cfg.scales as usize * (plan.len() + 1);
    let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
    Streamed::<f64>::with_strips(cfg, w, h, &plan, strip).run(at, &plan, &mut a, None);
    let mut st = Streamed::<f32>::with_strips(cfg, w, h, &plan, strip);
    let striped = st.columns()[0] > 1;
    st.run(at, &plan, &mut b, None);
    let (mut fa, mut fb) = (vec![0.0; spec.image_len()], vec![0.0; spec.image_len()]);
    spec.finish(&a, plan.orders(), &mut fa);
    spec.finish(&b, plan.orders(), &mut fb);
    let tol = crate::tolerance::tolerance(cfg, &img).unwrap();
    let w5 = crate::tolerance::worst(&fb, &fa, &tol).unwrap();
    assert!(
        w5.ratio() <= 1.0 && fa != fb,
        "seed {seed} {}x{} strips of {strip} ({}): feature {} f32 {} f64 {} (tolerance {})",
        w,
        h,
        cfg.summary(),
        w5.index,
        fb[w5.index],
        fa[w5.index],
        w5.tolerance
    );
    (w5.ratio(), striped)
}

/// The kernels this machine dispatches to (`VCTX_ISA` caps them; CI runs every x86 variant, and
/// NEON under qemu) on a few cases of each: 3x3 and 5x5, acf and acv, both spacings, with and
/// without column strips; f64 against the planar pyramid and block sums, f32 against f64 within
/// SPEC §3. Small enough for an emulator; `VCTX_EXPECT_ISA` names the variant that must run.
#[test]
fn this_machines_kernels_on_a_few_sizes() {
    if let Ok(want) = std::env::var("VCTX_EXPECT_ISA") {
        assert_eq!(isa::isa().name(), want, "the kernel variant in use");
    }
    let mut seed = 31_000;
    for grid in [Grid::G3x3, Grid::G5x5] {
        let plan = MaskPlan::new(&mask_table(grid, &[0, 1, 2]), grid.radius());
        for (w, h, strip, features, scale_dist) in [
            (61, 47, 128, FeatureKind::Acf, ScaleDist::HalfOctave),
            (150, 90, 24, FeatureKind::Acv, ScaleDist::HalfOctave),
            (97, 130, 40, FeatureKind::Acf, ScaleDist::Octave),
        ] {
            let cfg = FeatureConfig {
                grid,
                features,
                scale_dist,
                scales: 3,
                intensity: Intensity::Rms,
                ..FeatureConfig::thesis()
            };
            if !super::stream::supports(&cfg, w) {
                continue;
            }
            seed += 1;
            let img = random_plane(w, h, seed);
            let mut st = Streamed::with_strips(&cfg, w, h, &plan, strip);
            check_against_planar(&cfg, &plan, &mut st, &img);
            let (ratio, _) = check_f32_against_f64(&cfg, w, h, strip, seed);
            assert!(
                ratio <= 1.0,
                "{grid:?} {w}x{h}: f32 at {ratio} of the tolerance"
            );
        }
    }
}

/// The kernel set a plan names: the window kernel of this machine's ISA for the full tables
/// (the 16-register cut on AVX2, run on its two halves; the 32-register one on AVX-512 and, per
/// quarter, NEON), the mask groups elsewhere; every kernel's passes sum each mask once.
#[test]
fn the_kernel_set_names_what_sums_each_table() {
    let isa = isa::isa();
    for (grid, r, n) in [(Grid::G3x3, 1, 35), (Grid::G5x5, 2, 219)] {
        let full = MaskPlan::new(&mask_table(grid, &[0, 1, 2]), r);
        let k = full.kernel_set::<f64>();
        assert_eq!(k.isa, isa.name());
        let (kernel, parts) = match isa {
            isa::Isa::Avx2 => (format!("window{}_16", 2 * r + 1), 2),
            isa::Isa::Avx512 => (format!("window{}", 2 * r + 1), 1),
            isa::Isa::Neon => (format!("window{}", 2 * r + 1), 4),
            isa::Isa::Baseline => ("groups".to_string(), 1),
        };
        assert_eq!((k.kernel, k.parts), (kernel.as_str(), parts), "{grid}");
        assert_eq!(k.passes.iter().sum::<usize>(), n, "{grid}: {k}");
        if k.kernel != "groups" {
            // The parts cover the vector's 8 f64 lanes.
            assert_eq!(k.parts * k.register_lanes, 8);
        }
        assert_eq!(full.kernel_set::<f32>().lanes, 16);
        // A table the window kernels do not cover goes to the groups, each mask once.
        let part = MaskPlan::new(&mask_table(grid, &[1, 2]), r);
        let g = part.kernel_set::<f64>();
        assert_eq!((g.kernel, g.parts), ("groups", 1));
        assert_eq!(g.passes.iter().sum::<usize>(), n - 1);
    }
}

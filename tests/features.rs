//! Features against an independent numpy implementation (golden), hand-computed tiny cases, a
//! direct re-implementation of the definition, and the invariants of SPEC §3.

mod common;
use vctx::config::*;
use vctx::masks::mask_table;
use vctx::{CpuExtractor, FeatureConfig, Plane};

fn config_from_json(c: &serde_json::Value) -> FeatureConfig {
    let s = |k: &str| c[k].as_str().unwrap().to_string();
    let crop: Vec<u32> = c["crop"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as u32)
        .collect();
    FeatureConfig {
        features: FeatureKind::parse("features", &s("features")).unwrap(),
        grid: Grid::parse("grid", &s("grid")).unwrap(),
        scales: c["scales"].as_u64().unwrap() as u32,
        scale_dist: ScaleDist::parse("scale_dist", &s("scale_dist")).unwrap(),
        filter: Filter::parse("filter", &s("filter")).unwrap(),
        orders: c["orders"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u32)
            .collect(),
        border: Border::parse("border", &s("border")).unwrap(),
        normalize: Normalize::parse("normalize", &s("normalize")).unwrap(),
        intensity: Intensity::parse("intensity", &s("intensity")).unwrap(),
        band_norm: BandNorm::None,
        combine: Combine::parse("combine", &s("combine")).unwrap(),
        crop: [crop[0], crop[1], crop[2], crop[3]],
        subsample: c["subsample"].as_u64().unwrap() as u32,
        stereo: Stereo::Mono,
        precision: Precision::F64,
    }
}

fn features(cfg: &FeatureConfig, img: &Plane) -> Vec<f64> {
    CpuExtractor::with_threads(cfg, 1)
        .unwrap()
        .extract(img)
        .unwrap()
}

#[test]
fn features_match_an_independent_numpy_implementation() {
    let g = common::json("features_golden.json");
    let (h, w) = (
        g["h"].as_u64().unwrap() as usize,
        g["w"].as_u64().unwrap() as usize,
    );
    let img = Plane::from_vec(w, h, common::floats(&g["image"])).unwrap();
    let cases = g["cases"].as_array().unwrap();
    assert!(cases.len() >= 10);
    for c in cases {
        let cfg = config_from_json(&c["config"]);
        let want = common::floats(&c["features"]);
        let got = features(&cfg, &img);
        assert_eq!(got.len(), want.len(), "length for {cfg:?}");
        // Values are O(1) or smaller: 1e-15 absolute covers rounding of exact zeros (acv order 0).
        let (e, i) = common::max_rel_err(&got, &want, 1e-6);
        assert!(
            e < 1e-9,
            "config {cfg:?}: feature {i} got {} want {} (rel {e})",
            got[i],
            want[i]
        );
    }
}

#[test]
fn mask_counts_and_order_are_the_specs() {
    assert_eq!(mask_table(Grid::G3x3, &[0, 1, 2]).len(), 35);
    assert_eq!(mask_table(Grid::G5x5, &[0, 1, 2]).len(), 219);
    assert_eq!(mask_table(Grid::G5x5, &[1]).len(), 13);
    assert_eq!(mask_table(Grid::G5x5, &[2]).len(), 205);
    assert_eq!(mask_table(Grid::G3x3, &[2]).len(), 29);
    // The order the golden generator's itertools produced.
    let g = common::json("features_golden.json");
    let want: Vec<Vec<(i32, i32)>> = g["masks_3x3"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            m.as_array()
                .unwrap()
                .iter()
                .map(|d| (d[0].as_i64().unwrap() as i32, d[1].as_i64().unwrap() as i32))
                .collect()
        })
        .collect();
    let got: Vec<Vec<(i32, i32)>> = mask_table(Grid::G3x3, &[0, 1, 2])
        .into_iter()
        .map(|m| m.disps)
        .collect();
    assert_eq!(got, want);
    // Hand-checked head of the table: order 0, then the five order-1 classes, then order 2.
    assert_eq!(
        &got[..7],
        &[
            vec![],
            vec![(-1, -1)],
            vec![(-1, 0)],
            vec![(-1, 1)],
            vec![(0, -1)],
            vec![(0, 0)],
            vec![(-1, -1), (-1, -1)],
        ]
    );
}

/// Octave spacing, gauss filter and one scale make the band the image itself.
fn identity_pyramid() -> FeatureConfig {
    FeatureConfig {
        scale_dist: ScaleDist::Octave,
        filter: Filter::Gauss,
        scales: 1,
        ..FeatureConfig::thesis()
    }
}

#[test]
fn hand_computed_features_of_a_3x3_image() {
    // Valid border: the centre (value 5) is the only reference point.
    let img = Plane::from_vec(3, 3, (1..=9).map(f64::from).collect()).unwrap();
    let f = features(&identity_pyramid(), &img);
    // f0 = 5; order 1: 5·b(a) for a = (-1,-1), (-1,0), (-1,1), (0,-1), (0,0);
    // order 2 starts with (-1,-1)(-1,-1): 5·1·1, then (-1,-1)(-1,0): 5·1·2, (-1,-1)(-1,1): 5·1·3.
    assert_eq!(
        &f[..9],
        &[5.0, 5.0, 10.0, 15.0, 20.0, 25.0, 5.0, 10.0, 15.0]
    );
    // Mean normalisation divides by n = 1, sum normalisation by the 9 base pixels.
    let sum = FeatureConfig {
        normalize: Normalize::Sum,
        ..identity_pyramid()
    };
    let fs = features(&sum, &img);
    assert!((fs[5] - 25.0 / 9.0).abs() < 1e-15);
}

#[test]
fn hand_computed_zero_border_counts_overlaps() {
    // All ones, zero outside: R(m) = (number of t whose displaced points all fall inside) / 9.
    let img = Plane::from_vec(3, 3, vec![1.0; 9]).unwrap();
    let cfg = FeatureConfig {
        border: Border::Zero,
        ..identity_pyramid()
    };
    let f = features(&cfg, &img);
    let want = [9.0, 4.0, 6.0, 4.0, 6.0, 9.0, 4.0, 4.0, 2.0];
    for (i, w) in want.iter().enumerate() {
        assert!(
            (f[i] - w / 9.0).abs() < 1e-15,
            "feature {i}: {} vs {}",
            f[i],
            w / 9.0
        );
    }
}

#[test]
fn hand_computed_acv_and_rms() {
    // ACV subtracts the mean over all pixels (5): the centre becomes 0, so every feature is 0
    // except through the centre... which is in every product: all zero.
    let img = Plane::from_vec(3, 3, (1..=9).map(f64::from).collect()).unwrap();
    let acv = FeatureConfig {
        features: FeatureKind::Acv,
        ..identity_pyramid()
    };
    assert!(features(&acv, &img).iter().all(|v| *v == 0.0));
    // rms over the valid pixels (the centre, 5): order-k features divided by 5^(k+1).
    let rms = FeatureConfig {
        intensity: Intensity::Rms,
        ..identity_pyramid()
    };
    let f = features(&rms, &img);
    assert!((f[0] - 1.0).abs() < 1e-15);
    assert!((f[2] - 10.0 / 25.0).abs() < 1e-15);
    assert!((f[7] - 10.0 / 125.0).abs() < 1e-15);
}

/// The definition, written out directly with no blocking or grouping.
fn direct(cfg: &FeatureConfig, img: &Plane) -> Vec<f64> {
    let r = cfg.grid.radius() as isize;
    let masks = mask_table(cfg.grid, &cfg.orders);
    let spec = vctx::FeatureSpec::new(cfg, img.width, img.height).unwrap();
    assert_eq!(spec.input, (img.width, img.height));
    // Pyramid bands from the library (checked against OpenCV elsewhere).
    let mut pyr = vctx::pyramid::Pyramid::new(
        cfg.scale_dist,
        cfg.filter,
        cfg.scales as usize,
        img.width,
        img.height,
    );
    pyr.build(img);
    let base = (img.width * img.height) as f64;
    let mut out = vec![0.0; spec.image_len()];
    for (bi, b) in pyr.bands.iter().enumerate() {
        let (w, h) = (b.width as isize, b.height as isize);
        let mean = if cfg.features == FeatureKind::Acv {
            b.data.iter().sum::<f64>() / (w * h) as f64
        } else {
            0.0
        };
        let val = |y: isize, x: isize| {
            if y < 0 || x < 0 || y >= h || x >= w {
                0.0
            } else {
                b.at(y as usize, x as usize) - mean
            }
        };
        let (y0, y1, x0, x1) = match cfg.border {
            Border::Valid => (r, h - r, r, w - r),
            Border::Zero => (0, h, 0, w),
        };
        let n = ((y1 - y0) * (x1 - x0)) as f64;
        for (mi, m) in masks.iter().enumerate() {
            let mut s = 0.0;
            for y in y0..y1 {
                for x in x0..x1 {
                    let mut p = val(y, x);
                    for d in &m.disps {
                        p *= val(y + d.0 as isize, x + d.1 as isize);
                    }
                    s += p;
                }
            }
            let v = if cfg.normalize == Normalize::Mean {
                s / n
            } else {
                s / base
            };
            let idx = if cfg.combine == Combine::Add {
                mi
            } else {
                bi * masks.len() + mi
            };
            out[idx] += v;
        }
    }
    out
}

#[test]
fn blocked_sums_equal_the_direct_definition_on_awkward_sizes() {
    let mut seed = 1;
    for grid in [Grid::G3x3, Grid::G5x5] {
        for dist in [ScaleDist::Octave, ScaleDist::HalfOctave] {
            for border in [Border::Valid, Border::Zero] {
                for (kind, combine) in [
                    (FeatureKind::Acf, Combine::Add),
                    (FeatureKind::Acv, Combine::Concat),
                ] {
                    let cfg = FeatureConfig {
                        grid,
                        scale_dist: dist,
                        border,
                        features: kind,
                        combine,
                        scales: 3,
                        ..FeatureConfig::thesis()
                    };
                    let (mw, mh) = vctx::FeatureSpec::min_input_size(&cfg);
                    // the smallest accepted image, odd sizes, and a wider one (several lanes)
                    for (w, h) in [(mw, mh), (mw + 3, mh + 6), (53, mh + 1)] {
                        seed += 1;
                        let img = common::random_plane(w, h, seed);
                        let got = features(&cfg, &img);
                        let want = direct(&cfg, &img);
                        let (e, i) = common::max_rel_err(&got, &want, 1e-5);
                        assert!(
                            e < 1e-10,
                            "{cfg:?} {w}x{h}: feature {i} got {} want {}",
                            got[i],
                            want[i]
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn thread_count_and_batching_do_not_change_a_bit() {
    let cfg = FeatureConfig {
        grid: Grid::G5x5,
        ..FeatureConfig::thesis()
    };
    let imgs: Vec<Plane> = (0..5)
        .map(|s| common::random_plane(160, 120, 100 + s))
        .collect();
    let one = CpuExtractor::with_threads(&cfg, 1)
        .unwrap()
        .extract(&imgs[0])
        .unwrap();
    let mut two = CpuExtractor::with_threads(&cfg, 2).unwrap();
    assert_eq!(two.extract(&imgs[0]).unwrap(), one);
    let mut batch = vec![0.0; 5 * 219];
    two.extract_batch(&imgs, &mut batch).unwrap();
    assert_eq!(&batch[..219], &one[..]);
    for (i, img) in imgs.iter().enumerate() {
        assert_eq!(
            &batch[i * 219..(i + 1) * 219],
            &features(&cfg, img)[..],
            "frame {i}"
        );
    }
}

fn place(obj: &Plane, w: usize, h: usize, x: usize, y: usize) -> Plane {
    let mut p = Plane::zeros(w, h);
    for oy in 0..obj.height {
        for ox in 0..obj.width {
            p.data[(y + oy) * w + x + ox] = obj.at(oy, ox);
        }
    }
    p
}

fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    let scale = b.iter().map(|v| v.abs()).fold(0.0, f64::max);
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * scale,
            "{what}: feature {i}: {x} vs {y} (scale {scale})"
        );
    }
}

#[test]
fn zero_border_features_of_an_object_do_not_depend_on_where_it_is() {
    let obj = common::random_plane(10, 8, 42);
    // Two half-octave scales never decimate: any shift. Three scales decimate once (even
    // shifts), six scales decimate twice (shifts by multiples of 4).
    // Half-octave: two scales never decimate (any shift), three decimate once (even shifts), six
    // twice (multiples of 4). Octave laplace band k reads G_{k+1}: multiples of 2^scales. The
    // object stays ~90 px from the edges: six bands reach ~44 px around it, and no further.
    let cases = [
        (ScaleDist::HalfOctave, 2u32, 1isize),
        (ScaleDist::HalfOctave, 3, 2),
        (ScaleDist::HalfOctave, 6, 4),
        (ScaleDist::Octave, 1, 2),
        (ScaleDist::Octave, 3, 8),
    ];
    for (dist, scales, step) in cases {
        let cfg = FeatureConfig {
            border: Border::Zero,
            scales,
            scale_dist: dist,
            grid: Grid::G5x5,
            ..FeatureConfig::thesis()
        };
        let at =
            |x: isize, y: isize| features(&cfg, &place(&obj, 200, 200, x as usize, y as usize));
        let reference = at(96, 96);
        for (dx, dy) in [(1, 0), (0, 1), (3, 2), (-2, 5), (5, -3)] {
            let (x, y) = (96 + dx * step, 96 + dy * step);
            assert_close(
                &at(x, y),
                &reference,
                1e-12,
                &format!("{dist} {scales} scales, object at ({x},{y})"),
            );
        }
    }
}

#[test]
fn acv_ignores_an_added_constant_and_acf_does_not() {
    let img = common::random_plane(48, 40, 5);
    let shifted = Plane::from_vec(48, 40, img.data.iter().map(|v| v + 0.3).collect()).unwrap();
    let acv = FeatureConfig {
        features: FeatureKind::Acv,
        filter: Filter::Gauss,
        scales: 3,
        ..FeatureConfig::thesis()
    };
    assert_close(
        &features(&acv, &shifted),
        &features(&acv, &img),
        1e-10,
        "acv",
    );
    let acf = FeatureConfig {
        features: FeatureKind::Acf,
        ..acv.clone()
    };
    let (a, b) = (features(&acf, &shifted), features(&acf, &img));
    assert!(
        (a[0] - b[0] - 0.3 * 3.0).abs() < 1e-9,
        "acf order 0 grows by the constant per band"
    );
}

#[test]
fn rms_intensity_ignores_contrast_and_plain_features_scale_by_its_power() {
    let img = common::random_plane(48, 40, 6);
    let c = 2.5;
    let scaled = Plane::from_vec(48, 40, img.data.iter().map(|v| v * c).collect()).unwrap();
    for kind in [FeatureKind::Acf, FeatureKind::Acv] {
        let rms = FeatureConfig {
            intensity: Intensity::Rms,
            features: kind,
            grid: Grid::G5x5,
            ..FeatureConfig::thesis()
        };
        assert_close(
            &features(&rms, &scaled),
            &features(&rms, &img),
            1e-11,
            "rms",
        );
    }
    let plain = FeatureConfig::thesis();
    let (a, b) = (features(&plain, &scaled), features(&plain, &img));
    let orders = mask_table(Grid::G3x3, &[0, 1, 2]);
    for (i, m) in orders.iter().enumerate() {
        let want = b[i] * c.powi(m.order() as i32 + 1);
        assert!(
            (a[i] - want).abs() <= 1e-12 * want.abs().max(1e-12),
            "feature {i}"
        );
    }
}

#[test]
fn order_zero_features_are_additive_and_order_one_are_not() {
    let (a, b) = (
        common::random_plane(40, 36, 7),
        common::random_plane(40, 36, 8),
    );
    let sum = Plane::from_vec(
        40,
        36,
        a.data.iter().zip(&b.data).map(|(x, y)| x + y).collect(),
    )
    .unwrap();
    for dist in [ScaleDist::Octave, ScaleDist::HalfOctave] {
        let cfg = FeatureConfig {
            orders: vec![0, 1],
            scale_dist: dist,
            scales: 3,
            combine: Combine::Concat,
            ..FeatureConfig::thesis()
        };
        let (fa, fb, fs) = (features(&cfg, &a), features(&cfg, &b), features(&cfg, &sum));
        for band in 0..3 {
            let i = band * 6; // order 0 is first of each band's 6 masks
            assert!(
                (fs[i] - fa[i] - fb[i]).abs() < 1e-14,
                "{dist} band {band} order 0"
            );
            let j = i + 5; // (0,0): the band's mean square, not additive
            assert!(
                (fs[j] - fa[j] - fb[j]).abs() > 1e-6,
                "{dist} band {band} order 1"
            );
        }
        // combine = add is the sum over bands of combine = concat.
        let add = FeatureConfig {
            combine: Combine::Add,
            ..cfg.clone()
        };
        let fadd = features(&add, &a);
        for m in 0..6 {
            let s: f64 = (0..3).map(|band| fa[band * 6 + m]).sum();
            assert!(
                (fadd[m] - s).abs() <= 1e-15 * s.abs().max(1.0),
                "add vs concat {m}"
            );
        }
    }
}

/// A view-filling texture of gratings; `zoom` = 2 is the same scene from twice as far.
fn grating_texture(size: usize, zoom: f64) -> Plane {
    let comps = [
        (0.3f64, 14.0f64, 0.0f64),
        (1.4, 11.0, 1.0),
        (2.3, 17.0, 2.0),
    ];
    let data = (0..size * size)
        .map(|i| {
            let (y, x) = ((i / size) as f64, (i % size) as f64);
            0.5 + comps
                .iter()
                .map(|(theta, period, phase)| {
                    let u = x * theta.cos() + y * theta.sin();
                    0.1 * (std::f64::consts::TAU * u * zoom / period + phase).sin()
                })
                .sum::<f64>()
        })
        .collect();
    Plane::from_vec(size, size, data).unwrap()
}

#[test]
fn a_texture_zoomed_by_two_moves_its_band_features_by_two_half_octave_bands() {
    // The far view's band k should match the near view's band k + 2 (σ doubles every two
    // half-octave bands); with mean normalisation a view-filling texture keeps its per-band
    // values. Unshifted bands differ by far more.
    let (near, far) = (grating_texture(256, 1.0), grating_texture(256, 2.0));
    let cfg = FeatureConfig {
        scales: 8,
        combine: Combine::Concat,
        orders: vec![1],
        ..FeatureConfig::thesis()
    };
    let (fnear, ffar) = (features(&cfg, &near), features(&cfg, &far));
    let nm = 5;
    let energy = |f: &[f64], band: usize| f[band * nm + 4]; // mask (0,0): the band's mean square
                                                            // Measured: |log ratio| shifted 0.025, 0.014, 0.008, 0.046; unshifted 1.6, 0.72, 0.62, 2.7.
                                                            // (Bands 4-5 of a 256-pixel view drift: the invariance holds over a limited range, SPEC §9.)
    for k in 0..4 {
        let shifted = (energy(&ffar, k) / energy(&fnear, k + 2)).ln().abs();
        let unshifted = (energy(&ffar, k) / energy(&fnear, k)).ln().abs();
        assert!(
            shifted < 0.1,
            "band {k}: far vs near band {} log energy ratio {shifted}",
            k + 2
        );
        assert!(
            unshifted > 5.0 * shifted && unshifted > 0.5,
            "band {k}: unshifted {unshifted} vs shifted {shifted}"
        );
    }
}

/// Octave spacing gives the same bits on one and two threads: streamed (a 2100-column frame,
/// cut into column strips at its first two levels) and on the planar engine (a 20-column frame
/// whose fourth level, 3 columns, is too narrow for the streamed pyrUp: its `pyr_down` and
/// `pyr_up` are cut into row chunks on two threads).
#[test]
fn octave_frames_do_not_depend_on_the_thread_count() {
    let wide = common::random_plane(2100, 64, 77);
    let narrow = common::random_plane(20, 700, 78);
    let configs = [
        FeatureConfig {
            scale_dist: ScaleDist::Octave,
            scales: 3,
            ..FeatureConfig::thesis()
        },
        FeatureConfig {
            scale_dist: ScaleDist::Octave,
            scales: 3,
            filter: Filter::Gauss,
            ..FeatureConfig::thesis()
        },
        FeatureConfig {
            scale_dist: ScaleDist::Octave,
            features: FeatureKind::Acv,
            scales: 3,
            ..FeatureConfig::thesis()
        },
        FeatureConfig {
            scale_dist: ScaleDist::Octave,
            border: Border::Zero,
            scales: 3,
            ..FeatureConfig::thesis()
        },
    ];
    for cfg in configs {
        let narrow_cfg = FeatureConfig {
            scales: 4,
            ..cfg.clone()
        };
        for (img, cfg) in [(&wide, cfg), (&narrow, narrow_cfg)] {
            let one = CpuExtractor::with_threads(&cfg, 1)
                .unwrap()
                .extract(img)
                .unwrap();
            let two = CpuExtractor::with_threads(&cfg, 2)
                .unwrap()
                .extract(img)
                .unwrap();
            assert_eq!(one, two, "{cfg:?} {}x{}", img.width, img.height);
        }
    }
}

/// Striped frames (500 rows: two stripes in each octave, run on the pool) give the same bits on one
/// thread, two threads and in a batch: the default, the zero border (zero rows at the stripes'
/// outer ends) and acv (the means' totals from the stripes, added in order).
#[test]
fn striped_frames_do_not_depend_on_the_thread_count() {
    let imgs: Vec<Plane> = (0..3)
        .map(|s| common::random_plane(40, 500, 900 + s))
        .collect();
    let configs = [
        FeatureConfig::thesis(),
        FeatureConfig {
            border: Border::Zero,
            ..FeatureConfig::thesis()
        },
        FeatureConfig {
            features: FeatureKind::Acv,
            ..FeatureConfig::thesis()
        },
    ];
    for cfg in configs {
        let d = CpuExtractor::new(&cfg).unwrap().descriptor_len();
        let mut one = CpuExtractor::with_threads(&cfg, 1).unwrap();
        let mut two = CpuExtractor::with_threads(&cfg, 2).unwrap();
        let mut batch = vec![0.0; imgs.len() * d];
        two.extract_batch(&imgs, &mut batch).unwrap();
        for (i, img) in imgs.iter().enumerate() {
            let a = one.extract(img).unwrap();
            assert_eq!(two.extract(img).unwrap(), a, "{cfg:?}");
            assert_eq!(&batch[i * d..(i + 1) * d], &a[..], "{cfg:?}");
        }
    }
}

/// Frames wider than a column strip (1703 columns: three strips at octave 0, two at octave 1,
/// E_o handed on row-major) give the same bits on one and two threads, from a mono8 frame
/// (converted a strip at a time, with a row stride and a crop) and from the f64 plane of the
/// same values, for the default, the zero border with a crop, acv, 5x5 and octave spacing. (The values
/// themselves are checked against the planar engine at every option by the streamed engine's
/// unit test, with strips of 24 columns.)
#[test]
fn column_strips_do_not_depend_on_threads_or_pixel_type() {
    let (w, h, stride) = (1703, 131, 1710);
    let mut s = 77u64;
    let px: Vec<u8> = (0..stride * h)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 56) as u8
        })
        .collect();
    let frame = vctx::Frame::mono8(w, h, stride, &px).unwrap();
    let plane = Plane {
        width: w,
        height: h,
        data: (0..h)
            .flat_map(|y| {
                px[y * stride..y * stride + w]
                    .iter()
                    .map(|&v| v as f64 / 255.0)
            })
            .collect(),
    };
    let configs = [
        FeatureConfig::thesis(),
        FeatureConfig {
            border: Border::Zero,
            crop: [3, 0, 2, 1],
            ..FeatureConfig::thesis()
        },
        FeatureConfig {
            features: FeatureKind::Acv,
            ..FeatureConfig::thesis()
        },
        FeatureConfig {
            grid: Grid::G5x5,
            scales: 5,
            ..FeatureConfig::thesis()
        },
        // Octave spacing: G_0 is the image itself, copied (converted) a strip at a time.
        FeatureConfig {
            scale_dist: ScaleDist::Octave,
            crop: [1, 4, 0, 3],
            ..FeatureConfig::thesis()
        },
        FeatureConfig {
            scale_dist: ScaleDist::Octave,
            filter: Filter::Gauss,
            features: FeatureKind::Acv,
            ..FeatureConfig::thesis()
        },
    ];
    for cfg in configs {
        let mut one = CpuExtractor::with_threads(&cfg, 1).unwrap();
        let mut two = CpuExtractor::with_threads(&cfg, 2).unwrap();
        let a = one.extract(&plane).unwrap();
        assert!(a.iter().all(|v| v.is_finite()), "{cfg:?}");
        assert_eq!(two.extract(&plane).unwrap(), a, "{cfg:?}");
        assert_eq!(one.extract_frame(&frame).unwrap(), a, "{cfg:?} mono8");
        assert_eq!(two.extract_frame(&frame).unwrap(), a, "{cfg:?} mono8");
    }
}

/// The table-free mask count (used per frame by the length checks) is the table's length for
/// every grid and every set of orders, repeated or unsorted ones included.
#[test]
fn mask_count_is_the_table_length() {
    use vctx::masks::mask_count;
    for grid in [Grid::G3x3, Grid::G5x5] {
        for orders in [
            &[0u32][..],
            &[1],
            &[2],
            &[0, 1],
            &[0, 2],
            &[1, 2],
            &[0, 1, 2],
            &[2, 0, 2],
        ] {
            assert_eq!(
                mask_count(grid, orders),
                mask_table(grid, orders).len(),
                "{grid} {orders:?}"
            );
        }
    }
    assert_eq!(mask_count(Grid::G3x3, &[0, 1, 2]), 35);
    assert_eq!(mask_count(Grid::G5x5, &[0, 1, 2]), 219);
}

/// A smooth gradient with faint noise: bands far smaller than the intensity (the hard case
/// for f32, whose rounding is relative to the pixel values, not to the bands).
fn faint(width: usize, height: usize, seed: u64) -> Plane {
    let noise = common::random_plane(width, height, seed);
    let data = (0..height)
        .flat_map(|y| (0..width).map(move |x| (x, y)))
        .zip(&noise.data)
        .map(|((x, y), n)| {
            0.3 + 0.4 * (x as f64 / width as f64) + 0.2 * (y as f64 / height as f64) + 0.02 * n
        })
        .collect();
    Plane {
        width,
        height,
        data,
    }
}

/// `precision = "f32"`: every feature within SPEC §3's tolerance of the f64 engine's.
fn assert_f32_agrees(cfg: &FeatureConfig, img: &Plane, what: &str) -> f64 {
    let f64_cfg = FeatureConfig {
        precision: Precision::F64,
        ..cfg.clone()
    };
    let f32_cfg = FeatureConfig {
        precision: Precision::F32,
        ..cfg.clone()
    };
    let want = features(&f64_cfg, img);
    let got = features(&f32_cfg, img);
    let tol = vctx::tolerance::tolerance(cfg, img).unwrap();
    assert_eq!(got.len(), want.len());
    let w = vctx::tolerance::worst(&got, &want, &tol).unwrap();
    assert!(
        w.ratio() <= 1.0,
        "{what} {}x{} ({}): feature {}: f32 {} f64 {} |Δ| {} > tolerance {}",
        img.width,
        img.height,
        cfg.summary(),
        w.index,
        got[w.index],
        want[w.index],
        w.difference,
        w.tolerance
    );
    // Not the f64 engine's bits: the f32 engine did run (but octave frames too small for the
    // streamed engine's lanes go to the planar one, in f64).
    let base = vctx::FeatureSpec::new(cfg, img.width, img.height)
        .unwrap()
        .base
        .0;
    let planar = cfg.scale_dist == ScaleDist::Octave && base < 4 << cfg.scales;
    assert!(
        planar || got != want,
        "{what}: f32 features equal the f64 ones bit for bit: {}x{} {}",
        img.width,
        img.height,
        cfg.summary()
    );
    w.ratio()
}

#[test]
fn f32_features_agree_with_f64_within_the_spec_tolerance_over_every_option() {
    let mut k = 0u64;
    let mut worst: f64 = 0.0;
    for grid in [Grid::G3x3, Grid::G5x5] {
        for dist in [ScaleDist::HalfOctave, ScaleDist::Octave] {
            for filter in [Filter::Laplace, Filter::Gauss] {
                for border in [Border::Valid, Border::Zero] {
                    for j in 0..2u64 {
                        k += 1;
                        let cfg = FeatureConfig {
                            grid,
                            scale_dist: dist,
                            filter,
                            border,
                            features: [FeatureKind::Acf, FeatureKind::Acv][(k % 2) as usize],
                            intensity: [Intensity::None, Intensity::Rms][(k / 2 % 2) as usize],
                            normalize: [Normalize::Mean, Normalize::Sum][(k / 4 % 2) as usize],
                            combine: [Combine::Add, Combine::Concat][(k / 8 % 2) as usize],
                            orders: [vec![0, 1, 2], vec![2], vec![1, 2]][(k % 3) as usize].clone(),
                            scales: [3, 4, 5][(k % 3) as usize],
                            crop: [[0; 4], [1, 2, 0, 3]][j as usize],
                            subsample: k.is_multiple_of(5) as u32,
                            ..FeatureConfig::thesis()
                        };
                        // Odd sizes; the frame one pixel above the minimum the scales allow.
                        let min = vctx::FeatureSpec::min_input_size(&cfg);
                        for (w, h) in [(97, 65), (min.0 + 1, min.1 + 1), (130, 77)] {
                            let w = w.max(min.0 + 1);
                            let h = h.max(min.1 + 1);
                            let img = match (w + k as usize) % 2 {
                                0 => common::random_plane(w, h, k),
                                _ => faint(w, h, k),
                            };
                            worst = worst.max(assert_f32_agrees(&cfg, &img, "option sweep"));
                        }
                    }
                }
            }
        }
    }
    eprintln!("worst |f32 − f64| / tolerance over the sweep: {worst:.3e}");
}

#[test]
fn f32_features_agree_with_f64_on_wide_and_large_frames() {
    // Column strips (1703 wide), a photo-like faint frame, and 4096x4096: each reference row's
    // f32 sums go into f64, so the error does not grow with the frame.
    let mut worst: f64 = 0.0;
    for (w, h, cfg) in [
        (1703, 131, FeatureConfig::thesis()),
        (
            1283,
            97,
            FeatureConfig {
                grid: Grid::G5x5,
                features: FeatureKind::Acv,
                ..FeatureConfig::thesis()
            },
        ),
        (4096, 4096, FeatureConfig::thesis()),
    ] {
        worst = worst.max(assert_f32_agrees(&cfg, &faint(w, h, 5), "large"));
    }
    eprintln!("worst |f32 − f64| / tolerance on large frames: {worst:.3e}");
}

#[test]
fn f32_features_do_not_depend_on_threads_or_pixel_type() {
    let (w, h) = (1703, 203);
    let plane = faint(w, h, 9);
    let px: Vec<u8> = plane.data.iter().map(|v| (v * 255.0) as u8).collect();
    let frame = vctx::Frame::mono8(w, h, w, &px).unwrap();
    let as_plane = Plane {
        width: w,
        height: h,
        data: px.iter().map(|&v| v as f64 / 255.0).collect(),
    };
    for cfg in [
        FeatureConfig::thesis(),
        FeatureConfig {
            scale_dist: ScaleDist::Octave,
            features: FeatureKind::Acv,
            ..FeatureConfig::thesis()
        },
    ] {
        let cfg = FeatureConfig {
            precision: Precision::F32,
            ..cfg
        };
        let one = CpuExtractor::with_threads(&cfg, 1)
            .unwrap()
            .extract_frame(&frame)
            .unwrap();
        let two = CpuExtractor::with_threads(&cfg, 2)
            .unwrap()
            .extract_frame(&frame)
            .unwrap();
        let from_plane = CpuExtractor::with_threads(&cfg, 2)
            .unwrap()
            .extract(&as_plane)
            .unwrap();
        assert_eq!(one, two, "{}", cfg.summary());
        assert_eq!(one, from_plane, "{}", cfg.summary());
    }
}

/// SPEC §9.2: with `band_norm = "l2"` each band's vector is divided by its Euclidean norm
/// before the bands combine: concatenated, each band's segment of the plain features scaled to
/// unit norm; added, the sum of those unit vectors. A constant frame's bands stay zeros (and
/// the frame is degenerate), never NaN.
#[test]
fn band_norm_scales_each_band_to_unit_norm_before_combining() {
    let img = common::random_plane(90, 70, 77);
    let plain = FeatureConfig {
        combine: Combine::Concat,
        scales: 4,
        ..FeatureConfig::thesis()
    };
    let normed = |combine| FeatureConfig {
        band_norm: BandNorm::L2,
        combine,
        ..plain.clone()
    };
    let p = CpuExtractor::with_threads(&plain, 1)
        .unwrap()
        .extract(&img)
        .unwrap();
    let c = CpuExtractor::with_threads(&normed(Combine::Concat), 1)
        .unwrap()
        .extract(&img)
        .unwrap();
    let a = CpuExtractor::with_threads(&normed(Combine::Add), 1)
        .unwrap()
        .extract(&img)
        .unwrap();
    let mut sum = vec![0.0; 35];
    for b in 0..4 {
        let seg = &p[b * 35..(b + 1) * 35];
        let norm = seg.iter().map(|v| v * v).sum::<f64>().sqrt();
        for (i, v) in seg.iter().enumerate() {
            let want = v / norm;
            assert!(
                (c[b * 35 + i] - want).abs() <= 1e-15 * want.abs().max(1e-3),
                "band {b} feature {i}"
            );
            sum[i] += want;
        }
        let got: f64 = c[b * 35..(b + 1) * 35].iter().map(|v| v * v).sum();
        assert!((got - 1.0).abs() < 1e-12, "band {b}: norm² {got}");
    }
    let (e, i) = common::max_rel_err(&a, &sum, 1e-6);
    assert!(e < 1e-12, "added: feature {i} off by {e}");
    // A constant frame: zeros, flagged.
    let mut ex = CpuExtractor::with_threads(&normed(Combine::Add), 1).unwrap();
    let flat = ex
        .extract(&Plane::from_u8(48, 40, &[90; 48 * 40]).unwrap())
        .unwrap();
    assert!(flat.iter().all(|&v| v == 0.0) && ex.degenerate());
}

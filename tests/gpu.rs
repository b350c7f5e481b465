//! The GPU engine: shader validation with naga (no GPU needed), and agreement with the CPU
//! reference path within the SPEC §3 tolerance over every configuration option, awkward sizes,
//! batches and stereo. GPU tests skip without an adapter unless `VCTX_REQUIRE_GPU=1`
//! (`.ci/run` sets it and installs lavapipe).

mod common;
use std::sync::{Arc, OnceLock};
use vctx::config::{
    Border, Combine, FeatureConfig, FeatureKind, Filter, Grid, Intensity, Normalize, ScaleDist,
    Stereo,
};
use vctx::{CpuExtractor, GpuContext, GpuExtractor, Plane};

/// The shared device, or None (test skipped) without an adapter unless VCTX_REQUIRE_GPU=1.
fn gpu() -> Option<Arc<GpuContext>> {
    static CTX: OnceLock<Option<Arc<GpuContext>>> = OnceLock::new();
    CTX.get_or_init(|| match GpuContext::new() {
        Ok(c) => {
            eprintln!("GPU tests on {}", c.adapter);
            Some(Arc::new(c))
        }
        Err(e) => {
            if std::env::var("VCTX_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("VCTX_REQUIRE_GPU=1 but no GPU: {e}");
            }
            eprintln!("skipping GPU tests: {e}");
            None
        }
    })
    .clone()
}

/// The SPEC §3 tolerance of every output feature: per band and mask
/// 1e-4 · Σ_t |b(t) b(t+a_1)...| / n + 1e-7, carried through the normalisation and summed over
/// the bands that add into the feature.
fn tolerance(cfg: &FeatureConfig, img: &Plane) -> Vec<f64> {
    let r = cfg.grid.radius() as isize;
    let masks = vctx::masks::mask_table(cfg.grid, &cfg.orders);
    let spec = vctx::FeatureSpec::new(cfg, img.width, img.height).unwrap();
    let [cl, cr, ct, cb] = cfg.crop.map(|v| v as usize);
    let mut base = Plane::default();
    base.copy_rect_from(img, cl, ct, img.width - cl - cr, img.height - ct - cb);
    for _ in 0..cfg.subsample {
        let (mut d, mut t) = (Plane::default(), Plane::default());
        vctx::pyramid::pyr_down(&base, &mut d, &mut t);
        base = d;
    }
    let mut pyr = vctx::pyramid::Pyramid::new(
        cfg.scale_dist,
        cfg.filter,
        cfg.scales as usize,
        base.width,
        base.height,
    );
    pyr.build(&base);
    let base_px = (spec.base.0 * spec.base.1) as f64;
    let mut out = vec![0.0; spec.image_len()];
    for (bi, b) in pyr.bands.iter().enumerate() {
        let (w, h) = (b.width as isize, b.height as isize);
        let mean = match cfg.features {
            FeatureKind::Acv => b.data.iter().sum::<f64>() / (w * h) as f64,
            FeatureKind::Acf => 0.0,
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
        let mut sq = 0.0;
        for y in y0..y1 {
            for x in x0..x1 {
                sq += val(y, x) * val(y, x);
            }
        }
        let rms = (sq / n).sqrt();
        for (mi, m) in masks.iter().enumerate() {
            let mut s = 0.0;
            for y in y0..y1 {
                for x in x0..x1 {
                    let mut p = val(y, x).abs();
                    for d in &m.disps {
                        p *= val(y + d.0 as isize, x + d.1 as isize).abs();
                    }
                    s += p;
                }
            }
            let mut tol = 1e-4 * s / n + 1e-7;
            if cfg.normalize == Normalize::Sum {
                tol *= n / base_px;
            }
            if cfg.intensity == Intensity::Rms {
                tol /= rms.powi(m.order() as i32 + 1);
            }
            let idx = match cfg.combine {
                Combine::Add => mi,
                Combine::Concat => bi * masks.len() + mi,
            };
            out[idx] += tol;
        }
    }
    out
}

fn assert_agree(cfg: &FeatureConfig, img: &Plane, gpu: &[f64], cpu: &[f64], what: &str) {
    let tol = tolerance(cfg, img);
    let per_band = vctx::masks::mask_table(cfg.grid, &cfg.orders).len();
    for (i, ((g, c), t)) in gpu.iter().zip(cpu).zip(&tol).enumerate() {
        let (band, feature) = match cfg.combine {
            Combine::Add => ("all".to_string(), i),
            Combine::Concat => ((i / per_band).to_string(), i % per_band),
        };
        assert!(
            (g - c).abs() <= *t,
            "{what}: {}x{} band {band} feature {feature}: gpu {g} cpu {c} |Δ| {} > {t} ({})",
            img.width,
            img.height,
            (g - c).abs(),
            cfg.summary()
        );
    }
    assert_eq!(gpu.len(), cpu.len());
}

fn compare(ctx: &Arc<GpuContext>, cfg: &FeatureConfig, img: &Plane, what: &str) {
    let mut g = GpuExtractor::with_context(Arc::clone(ctx), cfg).unwrap();
    let mut c = CpuExtractor::with_threads(cfg, 1).unwrap();
    let gv = g.extract(img).unwrap();
    let cv = c.extract(img).unwrap();
    assert_agree(cfg, img, &gv, &cv, what);
}

#[test]
fn gpu_agrees_with_cpu_over_every_option() {
    let Some(ctx) = gpu() else { return };
    let mut k = 0usize;
    let mut seed = 100;
    for grid in [Grid::G3x3, Grid::G5x5] {
        for dist in [ScaleDist::HalfOctave, ScaleDist::Octave] {
            for filter in [Filter::Laplace, Filter::Gauss] {
                for border in [Border::Valid, Border::Zero] {
                    // Cycle the remaining options so that every value meets every
                    // grid/spacing/filter/border combination at least once.
                    for j in 0..4 {
                        k += 1;
                        let cfg = FeatureConfig {
                            grid,
                            scale_dist: dist,
                            filter,
                            border,
                            features: [FeatureKind::Acf, FeatureKind::Acv][j % 2],
                            normalize: [Normalize::Mean, Normalize::Sum][(j / 2) % 2],
                            intensity: [Intensity::None, Intensity::Rms][(j + k) % 2],
                            combine: [Combine::Add, Combine::Concat][(j + k / 2) % 2],
                            scales: [1, 3, 4][k % 3],
                            crop: if k.is_multiple_of(5) {
                                [1, 2, 3, 0]
                            } else {
                                [0; 4]
                            },
                            subsample: if k.is_multiple_of(7) { 1 } else { 0 },
                            ..FeatureConfig::default()
                        };
                        seed += 1;
                        let (mw, mh) = vctx::FeatureSpec::min_input_size(&cfg);
                        let img = common::random_plane(
                            (41 + (k % 4)).max(mw + k % 3),
                            (33 + (k % 3)).max(mh + k % 2),
                            seed,
                        );
                        compare(&ctx, &cfg, &img, &format!("config {k}"));
                    }
                }
            }
        }
    }
}

#[test]
fn generic_and_specialised_sums_kernels_agree() {
    let Some(ctx) = gpu() else { return };
    for grid in [Grid::G3x3, Grid::G5x5] {
        for intensity in [Intensity::None, Intensity::Rms] {
            let cfg = FeatureConfig {
                grid,
                intensity,
                scales: 3,
                ..FeatureConfig::default()
            };
            let img = common::random_plane(45, 38, 77);
            let mut a = GpuExtractor::with_kernel(Arc::clone(&ctx), &cfg, false).unwrap();
            let mut b = GpuExtractor::with_kernel(Arc::clone(&ctx), &cfg, true).unwrap();
            let (va, vb) = (a.extract(&img).unwrap(), b.extract(&img).unwrap());
            let cpu = CpuExtractor::with_threads(&cfg, 1)
                .unwrap()
                .extract(&img)
                .unwrap();
            assert_agree(&cfg, &img, &va, &cpu, "generic kernel");
            assert_agree(&cfg, &img, &vb, &cpu, "specialised kernel");
        }
    }
}

#[test]
fn gpu_agrees_on_awkward_sizes() {
    let Some(ctx) = gpu() else { return };
    let mut seed = 500;
    for grid in [Grid::G3x3, Grid::G5x5] {
        for dist in [ScaleDist::HalfOctave, ScaleDist::Octave] {
            let cfg = FeatureConfig {
                grid,
                scale_dist: dist,
                ..FeatureConfig::default()
            };
            let (mw, mh) = vctx::FeatureSpec::min_input_size(&cfg);
            // The smallest accepted image (its last band is (2r+1)² pixels), odd widths, one
            // more than the smallest, and a 160x120 frame.
            for (w, h) in [
                (mw, mh),
                (mw + 1, mh),
                (mw + 6, mh + 3),
                (77.max(mw + 12), 51.max(mh + 2)),
                (160.max(mw), 120.max(mh)),
            ] {
                seed += 1;
                let img = common::random_plane(w, h, seed);
                compare(&ctx, &cfg, &img, &format!("{grid:?} {dist:?}"));
            }
            // Below the smallest: the same error as the CPU.
            let mut g = GpuExtractor::with_context(Arc::clone(&ctx), &cfg).unwrap();
            let e = g
                .extract(&common::random_plane(mw - 1, mh, 1))
                .unwrap_err()
                .to_string();
            assert!(e.contains(&format!("needs at least {mw}x{mh}")), "{e}");
        }
    }
}

#[test]
fn gpu_batches_stereo_and_errors() {
    let Some(ctx) = gpu() else { return };
    let cfg = FeatureConfig::default();
    let frames: Vec<Plane> = (0..7)
        .map(|i| common::random_plane(48, 40, 900 + i))
        .collect();
    let mut g = GpuExtractor::with_context(Arc::clone(&ctx), &cfg).unwrap();
    let d = g.descriptor_len();
    let singles: Vec<Vec<f64>> = frames.iter().map(|f| g.extract(f).unwrap()).collect();
    // One submission of 7, and chunks of 3 (rotating staging buffers): the same numbers, bit
    // for bit (the reductions have a fixed order).
    for max in [64, 3] {
        g.set_max_batch(max);
        let mut out = vec![0.0; 7 * d];
        g.extract_batch(&frames, &mut out).unwrap();
        for (i, s) in singles.iter().enumerate() {
            assert_eq!(
                &out[i * d..(i + 1) * d],
                &s[..],
                "max batch {max}, frame {i}"
            );
        }
    }
    let mut c = CpuExtractor::with_threads(&cfg, 1).unwrap();
    for (f, s) in frames.iter().zip(&singles) {
        assert_agree(&cfg, f, s, &c.extract(f).unwrap(), "batch");
    }
    // Stereo: add, concat and pair against the CPU.
    for stereo in [Stereo::Add, Stereo::Concat, Stereo::Pair] {
        let cfg = FeatureConfig {
            stereo,
            ..FeatureConfig::default()
        };
        let mut g = GpuExtractor::with_context(Arc::clone(&ctx), &cfg).unwrap();
        let mut c = CpuExtractor::with_threads(&cfg, 1).unwrap();
        let gs = g.extract_pair(&frames[0], &frames[1]).unwrap();
        let cs = c.extract_pair(&frames[0], &frames[1]).unwrap();
        assert_eq!(gs.len(), cs.len());
        let mono = FeatureConfig::default();
        let (tl, tr) = (tolerance(&mono, &frames[0]), tolerance(&mono, &frames[1]));
        let tol: Vec<Vec<f64>> = match stereo {
            Stereo::Add => vec![tl.iter().zip(&tr).map(|(a, b)| a + b).collect()],
            Stereo::Concat => vec![tl.iter().chain(&tr).copied().collect()],
            _ => vec![tl, tr],
        };
        for ((gv, cv), t) in gs.iter().zip(&cs).zip(&tol) {
            for (i, ((a, b), t)) in gv.iter().zip(cv).zip(t).enumerate() {
                assert!((a - b).abs() <= *t, "{stereo:?} feature {i}: {a} vs {b}");
            }
        }
        // A single image is not a stereo sample.
        assert!(g.extract(&frames[0]).is_err());
    }
    // Bad input: a NaN pixel, mixed sizes in a batch, a wrong output length.
    let mut bad = frames[0].clone();
    bad.data[5] = f64::NAN;
    let e = g.extract(&bad).unwrap_err().to_string();
    assert!(e.contains("finite"), "{e}");
    let mixed = vec![frames[0].clone(), common::random_plane(50, 40, 1)];
    let e = g
        .extract_batch(&mixed, &mut vec![0.0; 2 * d])
        .unwrap_err()
        .to_string();
    assert!(e.contains("batch image 1 size"), "{e}");
    assert!(g.extract_batch(&frames, &mut vec![0.0; d]).is_err());
}

#[test]
fn gpu_backend_through_the_binary() {
    if gpu().is_none() {
        return;
    }
    let img = common::data("textures/test/brick/00.png")
        .display()
        .to_string();
    let (ok, gout, err) = common::vctx(&["features", "--backend", "gpu", &img]);
    assert!(ok, "{err}");
    let (ok, cout, err) = common::vctx(&["features", "--backend", "cpu", &img]);
    assert!(ok, "{err}");
    let row = |s: &str| -> Vec<f64> {
        s.lines()
            .nth(1)
            .unwrap()
            .split(',')
            .skip(1)
            .map(|v| v.parse().unwrap())
            .collect()
    };
    let (g, c) = (row(&gout), row(&cout));
    let plane = vctx::image::load_gray(std::path::Path::new(&img)).unwrap();
    assert_agree(&FeatureConfig::default(), &plane, &g, &c, "vctx features");
    let (ok, out, err) = common::vctx(&[
        "bench",
        "--backend",
        "gpu",
        "--width",
        "64",
        "--height",
        "48",
        "--frames",
        "8",
        "--batch",
        "4",
        "--json",
    ]);
    assert!(ok, "{err}");
    let j: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    assert_eq!(j["backend"], "gpu");
    assert_eq!(j["batch"], 4);
    assert!(j["adapter"].as_str().is_some_and(|a| !a.is_empty()), "{j}");
    assert!(j["fps"].as_f64().unwrap() > 0.0);
    let (ok, out, err) = common::vctx(&[
        "bench",
        "--backend",
        "auto",
        "--width",
        "64",
        "--height",
        "48",
        "--frames",
        "4",
        "--json",
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("\"backend\":\"gpu\""), "{out}");
}

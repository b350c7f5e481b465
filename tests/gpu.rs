//! The GPU engine: shader validation with naga (no GPU needed), and agreement with the CPU
//! reference path within the SPEC §3 tolerance over every configuration option, awkward sizes,
//! batches and stereo. GPU tests skip without an adapter unless `VCTX_REQUIRE_GPU=1`
//! (`.ci/run` sets it and installs lavapipe).

#![cfg(feature = "gpu")]

mod common;
use std::sync::{Arc, OnceLock};
use vctx::config::{
    BandNorm, Border, Combine, FeatureConfig, FeatureKind, Filter, Grid, Intensity, Normalize,
    ScaleDist, Stereo,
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

fn tolerance(cfg: &FeatureConfig, img: &Plane) -> Vec<f64> {
    vctx::gpu::tolerance::tolerance(cfg, img).unwrap()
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
                            band_norm: [BandNorm::None, BandNorm::L2][(j + k / 3) % 2],
                            combine: [Combine::Add, Combine::Concat][(j + k / 2) % 2],
                            scales: [1, 3, 4][k % 3],
                            crop: if k.is_multiple_of(5) {
                                [1, 2, 3, 0]
                            } else {
                                [0; 4]
                            },
                            subsample: if k.is_multiple_of(7) { 1 } else { 0 },
                            ..FeatureConfig::thesis()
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
                ..FeatureConfig::thesis()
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

/// Every kernel shape (the GPU's, the CPU adapter's, odd steps that leave a walk's last step
/// part-filled, with and without subgroup reductions, 5x5 sums from a shared tile or per chunk) agrees
/// with the CPU; the octave kernel's workgroup size changes no bit.
#[test]
fn every_kernel_shape_agrees_with_the_cpu() {
    use vctx::gpu::Tuning;
    let Some(_) = gpu() else { return };
    let shapes = [
        Tuning::GPU,
        Tuning::CPU_ADAPTER,
        Tuning {
            octave_invocations: 64,
            sums_rows_3x3: 3,
            subgroups: false,
            shared_tile_sums: true,
        },
        Tuning {
            octave_invocations: 128,
            sums_rows_3x3: 1,
            subgroups: true,
            shared_tile_sums: true,
        },
        Tuning {
            subgroups: false,
            ..Tuning::GPU
        },
    ];
    let contexts: Vec<Arc<GpuContext>> = shapes
        .iter()
        .map(|&t| Arc::new(GpuContext::new().unwrap().with_tuning(t).unwrap()))
        .collect();
    // Shapes the kernels cannot take are errors saying what they can (the check needs no
    // device; `with_tuning` returns its error).
    let bad = |octave_invocations, sums_rows_3x3| Tuning {
        octave_invocations,
        sums_rows_3x3,
        ..Tuning::GPU
    };
    for (t, says) in [
        (bad(32, 4), "64, 128 or 256"),
        (bad(96, 4), "64, 128 or 256"),
        (bad(512, 4), "64, 128 or 256"),
        (bad(256, 0), "1 to 8"),
        (bad(256, 9), "1 to 8"),
    ] {
        let e = t.check().unwrap_err().to_string();
        assert!(e.contains(says), "{e}");
    }
    let e = GpuContext::new()
        .unwrap()
        .with_tuning(bad(32, 4))
        .unwrap_err();
    assert!(e.to_string().contains("64, 128 or 256"), "{e}");
    // The device's subgroup operations are requested and used where the adapter has them.
    let has = contexts[0]
        .device
        .features()
        .contains(vctx::wgpu::Features::SUBGROUP);
    for (ctx, t) in contexts.iter().zip(&shapes) {
        assert_eq!(ctx.subgroups(), has && t.subgroups);
    }
    for (grid, border, features) in [
        (Grid::G3x3, Border::Valid, FeatureKind::Acf),
        (Grid::G3x3, Border::Zero, FeatureKind::Acv),
        (Grid::G5x5, Border::Valid, FeatureKind::Acf),
        (Grid::G5x5, Border::Zero, FeatureKind::Acv),
    ] {
        let cfg = FeatureConfig {
            grid,
            border,
            features,
            ..FeatureConfig::thesis()
        };
        let (mw, mh) = vctx::FeatureSpec::min_input_size(&cfg);
        for (k, (w, h)) in [(mw, mh), (mw + 7, mh + 5), (131, 97)]
            .into_iter()
            .enumerate()
        {
            let img = common::random_plane(w, h, 900 + k as u64);
            let mut c = CpuExtractor::with_threads(&cfg, 1).unwrap();
            let cv = c.extract(&img).unwrap();
            let mut results: Vec<((i32, bool), Vec<f64>)> = Vec::new();
            for (ctx, t) in contexts.iter().zip(&shapes) {
                assert_eq!(ctx.tuning(), *t);
                let mut g = GpuExtractor::with_context(Arc::clone(ctx), &cfg).unwrap();
                let gv = g.extract(&img).unwrap();
                assert_agree(&cfg, &img, &gv, &cv, &format!("{t:?} {}", cfg.summary()));
                // Three octave kernels and the sums: one shared-tile dispatch, or one per chunk
                // of 40 masks (5x5: six); acv adds the two band-mean passes.
                let sums = match grid {
                    Grid::G5x5 if !t.shared_tile_sums => 6,
                    _ => 1,
                };
                let means = if features == FeatureKind::Acv { 2 } else { 0 };
                assert_eq!(g.dispatches(), 3 + means + sums, "{t:?} {}", cfg.summary());
                results.push(((t.sums_rows(grid.radius()), ctx.subgroups()), gv));
            }
            // The same sums walk with another octave workgroup size, shared tile or not: the same
            // bits.
            for (i, (ra, a)) in results.iter().enumerate() {
                for (rb, b) in &results[i + 1..] {
                    assert!(ra != rb || a == b, "{ra:?}: {}", cfg.summary());
                }
            }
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
                ..FeatureConfig::thesis()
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
    let cfg = FeatureConfig::thesis();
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
            ..FeatureConfig::thesis()
        };
        let mut g = GpuExtractor::with_context(Arc::clone(&ctx), &cfg).unwrap();
        let mut c = CpuExtractor::with_threads(&cfg, 1).unwrap();
        let gs = g.extract_pair(&frames[0], &frames[1]).unwrap();
        let cs = c.extract_pair(&frames[0], &frames[1]).unwrap();
        assert_eq!(gs.len(), cs.len());
        let mono = FeatureConfig::thesis();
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
    assert_agree(&FeatureConfig::thesis(), &plane, &g, &c, "vctx features");
    // VCTX_GPU_TUNING takes gpu or cpu; another value is an error, also under --backend auto.
    for backend in ["gpu", "auto"] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_vctx"))
            .args(["features", "--backend", backend, &img])
            .env("VCTX_GPU_TUNING", "fast")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{backend}: {err}");
        assert!(
            err.contains("VCTX_GPU_TUNING=fast is not supported: it takes gpu or cpu"),
            "{err}"
        );
    }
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
    let j = common::last_json(&out);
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
    assert_eq!(j["dispatches"], 4, "{j}");
    assert_eq!(j["submitted"], 4, "{j}");
    // verify-gpu: every (size, image, pixel form) is a JSON line within the tolerance, the
    // worst ratio being the largest |gpu − cpu| / tolerance (recomputed here).
    let (ok, out, err) = common::vctx(&[
        "verify-gpu",
        "--size",
        "64x48",
        "--size",
        "97x65",
        "--json",
        &img,
    ]);
    assert!(ok, "{err}");
    let checks: Vec<serde_json::Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(checks.len(), 2 * 2 * 2, "{out}");
    for c in &checks {
        assert_eq!(c["agree"], true, "{c}");
        let ratio = c["ratio"].as_f64().unwrap();
        assert!(ratio < 1.0, "{c}");
        let (d, t) = (
            c["difference"].as_f64().unwrap(),
            c["tolerance"].as_f64().unwrap(),
        );
        assert!((d / t - ratio).abs() <= 1e-12 * ratio.max(1.0), "{c}");
    }
    assert_eq!(checks[2]["image"], img.as_str());
    assert_eq!(checks[4]["width"], 97);
    // A file that is not an image is an error before any check, and the exit is non-zero.
    let (ok, _, err) = common::vctx(&["verify-gpu", "--size", "64x48", "Cargo.toml"]);
    assert!(!ok && err.contains("Cargo.toml"), "{err}");
    let (ok, _, err) = common::vctx(&["verify-gpu", "--size", "64by48"]);
    assert!(!ok && err.contains("WIDTHxHEIGHT"), "{err}");
}

/// Camera frames go up as they are: mono8 and mono16 frames (packed, turned into f32 on the
/// device by a table) give bit for bit the features of the f64 planes of the same pixels (cast to
/// f32 on the host), through the fused octave kernels (4 dispatches for the default), with
/// strided rows and a crop.
#[test]
fn u8_and_u16_frames_give_the_f32_paths_bits() {
    let Some(ctx) = gpu() else { return };
    for cfg in [
        FeatureConfig::thesis(),
        FeatureConfig {
            crop: [3, 2, 1, 4],
            grid: Grid::G5x5,
            ..FeatureConfig::thesis()
        },
    ] {
        let mut g = GpuExtractor::with_context(Arc::clone(&ctx), &cfg).unwrap();
        let (w, h, stride) = (67usize, 45usize, 70usize);
        let px: Vec<u8> = (0..stride * h)
            .map(|i| ((i * 37 + i / 7) % 251) as u8)
            .collect();
        let frame = vctx::Frame::mono8(w, h, stride, &px).unwrap();
        let plane = frame.to_plane();
        let a = g.extract(&frame).unwrap();
        if cfg.crop == [0; 4] {
            assert_eq!(g.dispatches(), 4, "octave kernels + sums");
        }
        let b = g.extract(&plane).unwrap();
        assert_eq!(a, b, "mono8 vs f64 plane {cfg:?}");
        let wide: Vec<u16> = px.iter().map(|&v| v as u16 * 257 + 3).collect();
        let frame16 = vctx::Frame::mono16(w, h, stride, &wide).unwrap();
        assert_eq!(
            g.extract(&frame16).unwrap(),
            g.extract(&frame16.to_plane()).unwrap(),
            "mono16 {cfg:?}"
        );
    }
}

/// Many batches of distinct frames through the ring (more submissions than slots, a last
/// short batch): every frame's features are the ones it gets alone, in its place.
#[test]
fn the_ring_keeps_every_frame_in_its_place() {
    let Some(ctx) = gpu() else { return };
    let cfg = FeatureConfig::thesis();
    let mut g = GpuExtractor::with_context(Arc::clone(&ctx), &cfg).unwrap();
    let frames: Vec<Plane> = (0..11)
        .map(|s| common::random_plane(48, 40, 300 + s))
        .collect();
    let alone: Vec<Vec<f64>> = frames.iter().map(|f| g.extract(f).unwrap()).collect();
    let d = g.descriptor_len();
    let mut out = vec![0.0; frames.len() * d];
    g.extract_stream(&frames, 2, &mut out).unwrap();
    for (i, a) in alone.iter().enumerate() {
        assert_eq!(&out[i * d..(i + 1) * d], &a[..], "frame {i}");
    }
    // The host phases are counted, and pass times come with timestamp queries.
    let t = g.take_host_times();
    assert_eq!(t.frames, 22);
    assert!(t.prepare > 0.0 && t.finish > 0.0);
    let passes = g.pass_times();
    if ctx.timestamps {
        let names: Vec<&str> = passes.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["octave 0", "octave 1", "octave 2", "tile_sums"]);
        assert!(passes.iter().all(|(_, ms)| ms.is_finite() && *ms >= 0.0));
    } else {
        assert!(passes.is_empty());
    }
}

/// A device that does not finish within the context's timeout makes the call an error saying
/// so (not a wait for ever); the abandoned batches never reach a later call, which gets every
/// frame's own features once the limit allows the device its time.
#[test]
fn a_device_past_its_timeout_is_an_error_and_loses_nothing() {
    let Some(_) = gpu() else { return };
    let ctx = Arc::new(GpuContext::new().unwrap());
    assert_eq!(ctx.timeout(), vctx::gpu::DEFAULT_TIMEOUT);
    let cfg = FeatureConfig::thesis();
    let mut g = GpuExtractor::with_context(Arc::clone(&ctx), &cfg).unwrap();
    let pixels: Vec<Vec<u8>> = (0..8)
        .map(|s| {
            (0..640 * 480)
                .map(|i| ((i * 31 + s * 7) % 253) as u8)
                .collect()
        })
        .collect();
    let frames: Vec<vctx::Frame> = pixels
        .iter()
        .map(|px| vctx::Frame::mono8(640, 480, 640, px).unwrap())
        .collect();
    let alone: Vec<Vec<f64>> = frames.iter().map(|f| g.extract(f).unwrap()).collect();
    let d = g.descriptor_len();
    // Nothing may wait: every batch still on the device is a timeout (a batch of eight
    // 640x480 frames takes lavapipe many milliseconds; tried thrice in case one is done first).
    ctx.set_timeout(std::time::Duration::ZERO);
    let mut timed_out = 0;
    for _ in 0..3 {
        let mut out = vec![0.0; frames.len() * d];
        if let Err(e) = g.extract_batch(&frames, &mut out) {
            let e = e.to_string();
            assert!(e.contains("did not finish a batch within 0ns"), "{e}");
            assert!(e.contains("set_timeout"), "{e}");
            timed_out += 1;
        }
    }
    assert!(timed_out > 0, "no call timed out");
    // No limit at all (a timeout no clock can add) waits as long as it takes.
    ctx.set_timeout(std::time::Duration::MAX);
    let mut out = vec![0.0; frames.len() * d];
    g.extract_batch(&frames, &mut out).unwrap();
    for (i, a) in alone.iter().enumerate() {
        assert_eq!(&out[i * d..(i + 1) * d], &a[..], "frame {i}");
    }
}

/// A device that is gone (destroyed here, as a driver reset would lose it) makes every call an
/// error, never a panic or a hang: on a context of its own the error says the device was lost
/// and new extractors are refused; on a host application's device, a call that allocates new
/// buffers and one on the old ones are errors too.
#[test]
fn a_lost_device_makes_every_call_an_error() {
    use vctx::wgpu;
    let Some(_) = gpu() else { return };
    let cfg = FeatureConfig::thesis();
    let small = vec![90u8; 64 * 48];
    let larger = vec![90u8; 96 * 72];
    let small = vctx::Frame::mono8(64, 48, 64, &small).unwrap();
    let larger = vctx::Frame::mono8(96, 72, 96, &larger).unwrap();

    let ctx = Arc::new(GpuContext::new().unwrap());
    let mut g = GpuExtractor::with_context(Arc::clone(&ctx), &cfg).unwrap();
    assert_eq!(g.extract(&small).unwrap().len(), 35);
    assert_eq!(ctx.lost(), None);
    ctx.device.destroy();
    for (frame, what) in [(&small, "its plan"), (&larger, "a new plan")] {
        let e = g.extract(frame).unwrap_err().to_string();
        assert!(e.contains("device was lost (Destroyed)"), "{what}: {e}");
    }
    assert!(ctx.lost().is_some());
    let Err(e) = GpuExtractor::with_context(Arc::clone(&ctx), &cfg) else {
        panic!("an extractor on a lost device");
    };
    let e = e.to_string();
    assert!(e.contains("make a new GpuContext"), "{e}");

    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter = pollster::block_on(instance.request_adapter(&Default::default())).unwrap();
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        required_limits: adapter.limits(),
        ..Default::default()
    }))
    .unwrap();
    let host = Arc::new(GpuContext::from_device(device, queue, "host"));
    let mut g = GpuExtractor::with_context(Arc::clone(&host), &cfg).unwrap();
    assert_eq!(g.extract(&small).unwrap().len(), 35);
    host.device.destroy();
    assert!(g.extract(&small).is_err());
    assert!(g.extract(&larger).is_err());
}

/// A batch of 28 camera-sized frames (319x240 after the crop, strided rows), as u8 and as f64
/// planes: each frame gets the features it gets alone, in its place. Both batches (2.1 MB of u8,
/// 8.6 MB of f32) are packed on the host in parallel tasks whose runs of rows cut frames mid-way;
/// a frame alone is packed in one.
#[test]
fn a_batch_of_strided_cropped_frames_keeps_every_frame_in_its_place() {
    let Some(ctx) = gpu() else { return };
    let cfg = FeatureConfig {
        crop: [2, 1, 3, 0],
        ..FeatureConfig::thesis()
    };
    let mut g = GpuExtractor::with_context(Arc::clone(&ctx), &cfg).unwrap();
    let (w, h, stride) = (322usize, 243usize, 330usize);
    let pixels: Vec<Vec<u8>> = (0..28)
        .map(|s| {
            (0..stride * h)
                .map(|i| ((i * 37 + i / 7 + s * 101) % 251) as u8)
                .collect()
        })
        .collect();
    let frames: Vec<vctx::Frame> = pixels
        .iter()
        .map(|px| vctx::Frame::mono8(w, h, stride, px).unwrap())
        .collect();
    let planes: Vec<Plane> = frames.iter().map(|f| f.to_plane()).collect();
    let d = g.descriptor_len();
    let alone: Vec<Vec<f64>> = frames.iter().map(|f| g.extract(f).unwrap()).collect();
    let mut out = vec![0.0; frames.len() * d];
    g.set_max_batch(28);
    g.extract_batch(&frames, &mut out).unwrap();
    assert_eq!(g.submission_batch(), 28);
    let mut out_f = vec![0.0; frames.len() * d];
    g.extract_batch(&planes, &mut out_f).unwrap();
    for (i, a) in alone.iter().enumerate() {
        assert_eq!(&out[i * d..(i + 1) * d], &a[..], "u8 frame {i}");
        assert_eq!(&out_f[i * d..(i + 1) * d], &a[..], "f64 plane {i}");
    }
}

/// A device whose storage buffers hold fewer frames than the batch asked for: the engine
/// submits what fits (several submissions through the ring) and every frame's features are the
/// ones it gets alone.
#[test]
fn batches_are_cut_to_the_device_buffer_limits() {
    use vctx::wgpu;
    let Some(_) = gpu() else { return };
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let adapter = pollster::block_on(instance.request_adapter(&Default::default())).unwrap();
    let mut limits = adapter.limits();
    limits.max_storage_buffer_binding_size = 512 << 10;
    limits.max_buffer_size = 512 << 10;
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        required_limits: limits,
        ..Default::default()
    }))
    .unwrap();
    let ctx = Arc::new(GpuContext::from_device(device, queue, "limited"));
    let cfg = FeatureConfig::thesis();
    let mut g = GpuExtractor::with_context(ctx, &cfg).unwrap();
    let frames: Vec<Plane> = (0..20)
        .map(|s| common::random_plane(96, 80, 500 + s))
        .collect();
    let alone: Vec<Vec<f64>> = frames.iter().map(|f| g.extract(f).unwrap()).collect();
    let d = g.descriptor_len();
    let mut out = vec![0.0; frames.len() * d];
    g.extract_batch(&frames, &mut out).unwrap();
    let submitted = g.submission_batch();
    assert!(
        (2..20).contains(&submitted),
        "{submitted} frames per submission"
    );
    for (i, a) in alone.iter().enumerate() {
        assert_eq!(&out[i * d..(i + 1) * d], &a[..], "frame {i}");
    }
    // A frame that alone exceeds the limits is an error naming the buffer.
    let big = common::random_plane(400, 300, 9);
    let e = g.extract(&big).unwrap_err().to_string();
    assert!(
        e.contains("buffer needs") && e.contains("smaller batch or image"),
        "{e}"
    );
}

/// The GPU kit's run step (scripts/gpu_kit_run.sh) on a kit of the built binary: on a software
/// adapter it stops at once with exit 3; allowed to go on, every agreement check is a JSON line
/// that agrees and every bench run a JSON line with its name.
#[test]
fn the_gpu_kit_stops_on_a_software_adapter() {
    let Some(ctx) = gpu() else { return };
    if !ctx.adapter.contains("llvmpipe") {
        eprintln!("skipping: the kit's software check needs a software adapter");
        return;
    }
    let kit = common::tempdir("gpu-kit");
    std::fs::create_dir_all(kit.join("bin")).unwrap();
    std::fs::create_dir_all(kit.join("images")).unwrap();
    std::fs::create_dir_all(kit.join("debs")).unwrap();
    std::fs::copy(env!("CARGO_BIN_EXE_vctx"), kit.join("bin/vctx")).unwrap();
    std::fs::copy("scripts/gpu_kit_run.sh", kit.join("run.sh")).unwrap();
    std::fs::copy(
        common::data("textures/test/brick/00.png"),
        kit.join("images/brick.png"),
    )
    .unwrap();
    let run = |allow: &str, out: &str| {
        std::process::Command::new("bash")
            .arg(kit.join("run.sh"))
            .arg(kit.join(out))
            .env("VCTX_KIT_ALLOW_SOFTWARE", allow)
            .output()
            .unwrap()
    };
    let o = run("0", "stopped");
    let log = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(3), "{log}");
    assert!(log.contains("STOP: the adapter is software"), "{log}");
    assert!(!kit.join("stopped/bench.jsonl").exists());

    let o = run("1", "out");
    let log = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{log}");
    let lines = |f: &str| -> Vec<serde_json::Value> {
        std::fs::read_to_string(kit.join("out").join(f))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    // 2 grids x 2 sizes x (synthetic + 1 image) x 2 pixel forms.
    let verify = lines("verify.jsonl");
    assert_eq!(verify.len(), 16, "{log}");
    assert!(verify.iter().all(|c| c["agree"] == true));
    let bench = lines("bench.jsonl");
    assert_eq!(bench.len(), 10, "{log}");
    let run = |prefix: &str| {
        bench
            .iter()
            .find(|b| b["run"].as_str().unwrap().starts_with(prefix))
            .unwrap_or_else(|| panic!("no {prefix} line: {log}"))
    };
    let shaped = run("cpu-shaped u8");
    assert_eq!(shaped["tuning"], "cpu", "{log}");
    assert!(shaped["subgroups"].is_boolean(), "{log}");
    // 5x5 with the CPU adapter's shapes: three octave kernels and a sums pipeline per chunk.
    let shaped = run("cpu-shaped 5x5");
    assert_eq!(shaped["tuning"], "cpu", "{log}");
    assert_eq!(shaped["dispatches"], 9, "{log}");
    assert!(bench
        .iter()
        .all(|b| b["run"].is_string() && b["fps"].as_f64() > Some(0.0)));
    assert!(bench
        .iter()
        .any(|b| b["backend"] == "gpu" && b["dispatches"] == 4));
}

#[test]
fn band_shift_training_views_on_the_gpu_backend_are_the_cpu_engines() {
    let Some(ctx) = gpu() else { return };
    // The default trains two band shifts: the GPU backend must train it too.
    let cfg = FeatureConfig::default();
    let frame = common::random_plane(64, 48, 77);
    let mut g = GpuExtractor::with_context(Arc::clone(&ctx), &cfg).unwrap();
    let views = g.extract_shifts(&frame, 2).unwrap();
    let want = vctx::CpuExtractor::new(&cfg)
        .unwrap()
        .extract_shifts(&frame, 2)
        .unwrap();
    assert_eq!(views, want);
    assert_eq!(
        g.extract_shifts(&frame, 0).unwrap(),
        vec![g.extract(&frame).unwrap()]
    );
}

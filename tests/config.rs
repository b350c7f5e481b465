//! Configuration: TOML and legacy recog.cfg forms, and every error of SPEC §8 and §1.

mod common;
use vctx::config::*;
use vctx::{Config, CpuExtractor, Error, FeatureConfig, FeatureSpec, Plane};

#[test]
fn toml_defaults_and_overrides() {
    let c = Config::from_toml("", "empty.toml").unwrap();
    assert_eq!(c, Config::default());
    assert_eq!(c.features.combine, Combine::Concat);
    assert_eq!(c.classifier.shrinkage, Shrinkage::Auto);
    assert_eq!(c.classifier.power, 0.5);
    assert_eq!(c.classifier.scale_shifts, 2);
    assert_eq!(c.features.scales, 6);
    assert_eq!(c.features.scale_dist, ScaleDist::HalfOctave);
    let c = Config::from_toml(
        "[features]\ngrid = \"5x5\"\nscales = 3\nscale_dist = \"octave\"\nfeatures = \"acv\"\ncrop = [1, 2, 3, 4]\n[classifier]\nmode = \"complete\"\n[cluster]\nborder = \"within\"\n",
        "x.toml",
    )
    .unwrap();
    assert_eq!(c.features.grid, Grid::G5x5);
    assert_eq!(c.features.scales, 3);
    assert_eq!(c.features.crop, [1, 2, 3, 4]);
    assert_eq!(c.classifier.mode, Mode::Complete);
    assert_eq!(c.cluster.border, ClusterBorder::Within);
    // Round trip through the serialiser.
    assert_eq!(Config::from_toml(&c.to_toml(), "rt.toml").unwrap(), c);
}

#[test]
fn presets_are_starting_points_the_files_keys_override() {
    let t = Config::from_toml("preset = \"thesis\"\n", "t.toml").unwrap();
    assert_eq!(t, Config::thesis());
    assert_eq!(t.features.combine, Combine::Add);
    assert_eq!(t.classifier.shrinkage, Shrinkage::Fixed(0.0));
    assert_eq!((t.classifier.power, t.classifier.scale_shifts), (1.0, 0));
    assert_eq!(
        Config::from_toml("preset = \"default\"\n", "d.toml").unwrap(),
        Config::default()
    );
    // Keys given override the preset, in any section; the rest keep the preset's values.
    let c = Config::from_toml(
        "preset = \"thesis\"\n[features]\nscales = 3\n[classifier]\nscale_shifts = 2\n[novelty]\nmargin = 1.5\n",
        "o.toml",
    )
    .unwrap();
    let mut want = Config::thesis();
    want.features.scales = 3;
    want.classifier.scale_shifts = 2;
    want.novelty.margin = 1.5;
    assert_eq!(c, want);
    // A parsed configuration writes every value and no preset: it reads back equal.
    assert!(!c.to_toml().contains("preset"));
    assert_eq!(Config::from_toml(&c.to_toml(), "rt.toml").unwrap(), c);
    // A bad preset names the accepted ones; a preset inside a section is an unknown key.
    let e = config_err("preset = \"gist\"\n");
    assert!(e.contains("default") && e.contains("thesis"), "{e}");
    let e = config_err("[features]\npreset = \"thesis\"\n");
    assert!(e.contains("preset"), "{e}");
    // A preset's values are validated with the file's (thesis scales + shifts past 12).
    let e = config_err(
        "preset = \"thesis\"\n[features]\nscales = 12\n[classifier]\nscale_shifts = 2\n",
    );
    assert!(e.contains("12"), "{e}");
    // The legacy form starts from the thesis preset.
    let l = Config::from_legacy("Scales=3\n", "recog.cfg").unwrap();
    let mut want = Config::thesis();
    want.features.scales = 3;
    assert_eq!(l, want);
}

#[test]
fn a_files_keys_go_over_a_models_settings_key_by_key() {
    // A thesis model (margin 1, no shifts) run under a file that sets only persist and a
    // service limit: everything else stays the model's.
    let mut model = Config::thesis();
    model.novelty.blocks = 7;
    let file = Config::from_toml(
        "[novelty]\npersist = 5\n[service]\nmax_connections = 3\n",
        "run.toml",
    )
    .unwrap();
    assert!(!file.given.features() && !file.given.classifier());
    let run = file.over(&model).unwrap();
    let mut want = model.clone();
    want.novelty.persist = 5;
    want.service.max_connections = 3;
    assert_eq!(run, want);
    assert_eq!(run.novelty.margin, 1.0);
    // A preset gives its sections and margin; the file's keys still win over it.
    let file = Config::from_toml(
        "preset = \"default\"\n[classifier]\nmode = \"complete\"\n",
        "p.toml",
    )
    .unwrap();
    assert!(file.given.features() && file.given.classifier());
    let run = file.over(&model).unwrap();
    assert_eq!(run.features, FeatureConfig::default());
    assert_eq!(run.classifier.mode, Mode::Complete);
    assert_eq!(run.classifier.power, 0.5);
    assert_eq!((run.novelty.margin, run.novelty.blocks), (0.5, 7));
    // No file: the model's settings; a legacy file: all of its own.
    assert_eq!(Config::default().over(&model).unwrap(), model);
    let legacy = Config::from_legacy("Scales=3\n", "recog.cfg").unwrap();
    assert_eq!(legacy.over(&Config::default()).unwrap(), legacy);
}

fn config_err(text: &str) -> String {
    match Config::from_toml(text, "bad.toml") {
        Err(e @ Error::Config { .. }) => e.to_string(),
        other => panic!("expected a config error, got {other:?}"),
    }
}

#[test]
fn toml_errors_name_the_file_the_key_and_what_is_accepted() {
    let e = config_err("[features]\nscalez = 3\n");
    assert!(e.starts_with("bad.toml:2"), "{e}");
    assert!(e.contains("scalez") && e.contains("scales"), "{e}");
    let e = config_err("[features]\ngrid = \"7x7\"\n");
    assert!(
        e.contains("7x7") && e.contains("3x3") && e.contains("5x5"),
        "{e}"
    );
    let e = config_err("[features]\nscales = 13\n");
    assert!(
        e.contains("features.scales") && e.contains("1 to 12"),
        "{e}"
    );
    let e = config_err("[features]\norders = [3]\n");
    assert!(e.contains("features.orders"), "{e}");
    let e = config_err("[nonsense]\n");
    assert!(e.contains("nonsense"), "{e}");
    let e = config_err("[classifier]\nshrinkage = 1.5\n");
    assert!(
        e.contains("shrinkage") && e.contains("0 <= alpha < 1"),
        "{e}"
    );
    let e = config_err("[features\n");
    assert!(e.starts_with("bad.toml:1"), "{e}");
}

#[test]
fn legacy_recog_cfg_maps_every_key() {
    let text = "# a recog.cfg of the thesis\n\
        Features=ACV_5X5\nScales=3\nScaleDist=OCTAVE\nFilterType=GAUSS\nClasses=10\n\
        Stereo=1\nAddFeatures=no\nMode=complete\nBorder Choice=within\nUpdate=new\n\
        Subsample=3\nLeftOffset=1\nRightOffset=2\nTopOffset=3\nBottomOffset=4\n\
        use_classifier=in.vctx\nsave_classifier=out.vctx\nlogfile=log.txt\n\
        save_distances=d.txt\nsave_features=f.txt\n";
    let c = Config::from_legacy(text, "recog.cfg").unwrap();
    let f = &c.features;
    assert_eq!(
        (f.features, f.grid, f.scales),
        (FeatureKind::Acv, Grid::G5x5, 3)
    );
    assert_eq!((f.scale_dist, f.filter), (ScaleDist::Octave, Filter::Gauss));
    assert_eq!(f.stereo, Stereo::Concat);
    assert_eq!(f.subsample, 2, "Subsample = n >= 2 means n - 1 halvings");
    assert_eq!(f.crop, [1, 2, 3, 4]);
    assert_eq!(c.classifier.max_classes, 10);
    assert_eq!(c.classifier.mode, Mode::Complete);
    assert_eq!(c.cluster.border, ClusterBorder::Within);
    assert_eq!(c.cluster.update, Update::New);
    assert_eq!(
        c.files.use_classifier.as_deref(),
        Some(std::path::Path::new("in.vctx"))
    );
    assert_eq!(
        c.files.save_features.as_deref(),
        Some(std::path::Path::new("f.txt"))
    );
    // Stereo = 1 with AddFeatures = yes adds; 2 pairs; Subsample 0 and 1 mean none.
    let c = Config::from_legacy("Stereo=1\nAddFeatures=yes\nSubsample=1\n", "a.cfg").unwrap();
    assert_eq!((c.features.stereo, c.features.subsample), (Stereo::Add, 0));
    let c = Config::from_legacy("Stereo=2\nScaleDist=HALF-OCTAVE\n", "a.cfg").unwrap();
    assert_eq!(
        (c.features.stereo, c.features.scale_dist),
        (Stereo::Pair, ScaleDist::HalfOctave)
    );
}

fn legacy_err(text: &str) -> String {
    match Config::from_legacy(text, "recog.cfg") {
        Err(e @ Error::Config { .. }) => e.to_string(),
        other => panic!("expected a config error, got {other:?}"),
    }
}

#[test]
fn legacy_errors_name_the_line_and_accepted_values() {
    let e = legacy_err("Scales=3\nFeatures=ACF_7X7\n");
    assert!(e.starts_with("recog.cfg:2") && e.contains("ACF_3X3"), "{e}");
    let e = legacy_err("Colour=yes\n");
    assert!(
        e.starts_with("recog.cfg:1") && e.contains("unknown key") && e.contains("ScaleDist"),
        "{e}"
    );
    let e = legacy_err("\nScales 3\n");
    assert!(
        e.starts_with("recog.cfg:2") && e.contains("Key=Value"),
        "{e}"
    );
    let e = legacy_err("Scales=13\n");
    assert!(e.contains("1 to 12"), "{e}");
    let e = legacy_err("Classes=1\n");
    assert!(e.contains("2 to 200"), "{e}");
    let e = legacy_err("Stereo=3\n");
    assert!(e.contains("0, 1, 2"), "{e}");
    let e = legacy_err("Scales=3\nScales=6\n");
    assert!(e.contains("twice"), "{e}");
}

#[test]
fn too_small_images_are_an_error_with_the_smallest_accepted_size() {
    let cfg = FeatureConfig::thesis(); // 6 half-octave scales, 3x3: two halvings, 3 px bands
    assert_eq!(FeatureSpec::min_input_size(&cfg), (9, 9));
    let big = FeatureConfig {
        grid: Grid::G5x5,
        scale_dist: ScaleDist::Octave,
        scales: 3,
        crop: [1, 1, 2, 0],
        subsample: 1,
        ..cfg.clone()
    };
    // 5 px after 2 + 1 halvings: 4·8 + 1 = 33, plus the crop.
    assert_eq!(FeatureSpec::min_input_size(&big), (35, 35));
    for (w, h) in [(8, 9), (9, 8), (1, 1)] {
        let mut ex = CpuExtractor::new(&cfg).unwrap();
        match ex.extract(&Plane::zeros(w, h)) {
            Err(Error::ImageTooSmall {
                width,
                height,
                min_width: 9,
                min_height: 9,
                ..
            }) => {
                assert_eq!((width, height), (w, h));
            }
            other => panic!("{w}x{h}: {other:?}"),
        }
    }
    let mut ex = CpuExtractor::new(&cfg).unwrap();
    assert!(
        ex.extract(&Plane::zeros(9, 9)).is_ok(),
        "the smallest accepted size works"
    );
    let e = CpuExtractor::new(&big)
        .unwrap()
        .extract(&Plane::zeros(34, 40))
        .unwrap_err();
    let msg = e.for_source("frame.png").to_string();
    assert!(
        msg.contains("frame.png") && msg.contains("34x40") && msg.contains("35x35"),
        "{msg}"
    );
}

#[test]
fn non_finite_pixels_are_errors_and_constant_frames_are_degenerate() {
    let mut img = Plane::zeros(20, 20);
    img.data[5] = f64::NAN;
    let mut ex = CpuExtractor::new(&FeatureConfig::thesis()).unwrap();
    assert!(matches!(ex.extract(&img), Err(Error::NonFinite { .. })));
    // On two threads the check is cut into chunks: an infinity in the last one is found, in a
    // single frame and in a batch (named by its index).
    let mut two = CpuExtractor::with_threads(&FeatureConfig::thesis(), 2).unwrap();
    let mut big = Plane::zeros(300, 300);
    *big.data.last_mut().unwrap() = f64::INFINITY;
    assert!(matches!(two.extract(&big), Err(Error::NonFinite { .. })));
    let batch = [Plane::zeros(300, 300), big];
    let mut out = vec![0.0; 2 * two.descriptor_len()];
    let e = two.extract_batch(&batch, &mut out).unwrap_err();
    assert!(e.to_string().contains("batch image 1"), "{e}");
    // A constant frame (a black camera frame at night) is an answer, not an error: under
    // intensity = "rms" its bands (rms 0) contribute zeros, and the frame is flagged; a frame
    // with contrast is not. The same in the default configuration (flagged from Σ b²).
    let rms = FeatureConfig {
        intensity: Intensity::Rms,
        ..FeatureConfig::thesis()
    };
    for cfg in [rms, FeatureConfig::thesis()] {
        let mut ex = CpuExtractor::with_threads(&cfg, 1).unwrap();
        for level in [0.0, 0.5] {
            let v = ex.extract(&Plane::from_u8(24, 20, &[(level * 255.0) as u8; 480]).unwrap());
            let v = v.unwrap();
            assert!(ex.degenerate(), "{cfg:?} level {level}");
            assert!(v.iter().all(|x| x.is_finite()), "{v:?}");
            if cfg.intensity == Intensity::Rms {
                assert!(v.iter().all(|&x| x == 0.0), "{v:?}");
            }
        }
        let textured = ex.extract(&common::random_plane(24, 20, 3)).unwrap();
        assert!(!ex.degenerate());
        assert!(textured.iter().all(|x| x.is_finite()));
    }
}

/// The CPU extractor finds a non-finite pixel from the features when there is no crop (see
/// `CpuExtractor::checks_after`): that is only right if a NaN or ±∞ anywhere in the frame,
/// corners included, makes some feature non-finite, in every configuration family. Checked
/// here just above each configuration's smallest size, every pixel for the default and the border
/// rows and columns plus a diagonal for the others; with a crop, a NaN in the cropped-away
/// margin is still an error.
#[test]
fn a_non_finite_pixel_anywhere_is_an_error_in_every_configuration() {
    let base = FeatureConfig::thesis();
    let configs = [
        base.clone(),
        FeatureConfig {
            filter: Filter::Gauss,
            ..base.clone()
        },
        FeatureConfig {
            orders: vec![2],
            ..base.clone()
        },
        FeatureConfig {
            grid: Grid::G5x5,
            scales: 3,
            ..base.clone()
        },
        FeatureConfig {
            intensity: Intensity::Rms,
            ..base.clone()
        },
        FeatureConfig {
            normalize: Normalize::Sum,
            combine: Combine::Concat,
            ..base.clone()
        },
        FeatureConfig {
            scale_dist: ScaleDist::Octave,
            scales: 3,
            ..base.clone()
        },
        FeatureConfig {
            features: FeatureKind::Acv,
            border: Border::Zero,
            ..base.clone()
        },
        FeatureConfig {
            subsample: 1,
            scales: 2,
            ..base.clone()
        },
        FeatureConfig {
            crop: [2, 1, 0, 3],
            scales: 2,
            ..base.clone()
        },
    ];
    for (c, cfg) in configs.iter().enumerate() {
        let (mw, mh) = FeatureSpec::min_input_size(cfg);
        let (w, h) = (
            mw + 3 + 9 * (c == 4) as usize + cfg.crop[0] as usize + cfg.crop[1] as usize,
            mh + 2 + 9 * (c == 4) as usize + cfg.crop[2] as usize + cfg.crop[3] as usize,
        );
        let img = Plane::from_vec(
            w,
            h,
            (0..w * h)
                .map(|i| ((i * i * 7919 + i * 13) % 997) as f64 / 997.0)
                .collect(),
        )
        .unwrap();
        let mut ex = CpuExtractor::new(cfg).unwrap();
        assert!(
            ex.extract(&img).unwrap().iter().all(|v| v.is_finite()),
            "config {c}"
        );
        let positions: Vec<(usize, usize)> = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .filter(|&(x, y)| c == 0 || x == 0 || y == 0 || x == w - 1 || y == h - 1 || x == y)
            .collect();
        for (k, (x, y)) in positions.into_iter().enumerate() {
            let mut bad = img.clone();
            bad.data[y * w + x] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][k % 3];
            assert!(
                matches!(ex.extract(&bad), Err(Error::NonFinite { .. })),
                "config {c}: {} at ({x}, {y}) of {w}x{h}",
                bad.data[y * w + x]
            );
        }
    }
}

#[test]
fn stereo_modes_combine_left_and_right() {
    let l = Plane::from_vec(
        24,
        20,
        (0..480).map(|i| ((i * 7919) % 97) as f64 / 97.0).collect(),
    )
    .unwrap();
    let r = Plane::from_vec(
        24,
        20,
        (0..480)
            .map(|i| ((i * 104729) % 89) as f64 / 89.0)
            .collect(),
    )
    .unwrap();
    let mono = FeatureConfig::thesis();
    let fl = CpuExtractor::new(&mono).unwrap().extract(&l).unwrap();
    let fr = CpuExtractor::new(&mono).unwrap().extract(&r).unwrap();
    let run = |stereo| {
        CpuExtractor::new(&FeatureConfig {
            stereo,
            ..mono.clone()
        })
        .unwrap()
        .extract_pair(&l, &r)
        .unwrap()
    };
    assert_eq!(run(Stereo::Mono), vec![fl.clone()]);
    let add: Vec<f64> = fl.iter().zip(&fr).map(|(a, b)| a + b).collect();
    assert_eq!(run(Stereo::Add), vec![add]);
    assert_eq!(run(Stereo::Concat), vec![[fl.clone(), fr.clone()].concat()]);
    assert_eq!(run(Stereo::Pair), vec![fl, fr]);
    let small = Plane::zeros(20, 20);
    let mut ex = CpuExtractor::new(&FeatureConfig {
        stereo: Stereo::Add,
        ..mono
    })
    .unwrap();
    assert!(matches!(
        ex.extract_pair(&l, &small),
        Err(Error::Stereo { .. })
    ));
}

#[test]
fn images_decode_to_unit_range_for_8_and_16_bit() {
    use image::{ImageBuffer, Luma, Rgb};
    let dir = std::env::temp_dir().join(format!("vctx-decode-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p8 = dir.join("g8.png");
    ImageBuffer::<Luma<u8>, _>::from_raw(2, 1, vec![0u8, 255])
        .unwrap()
        .save(&p8)
        .unwrap();
    assert_eq!(vctx::image::load_gray(&p8).unwrap().data, vec![0.0, 1.0]);
    let p16 = dir.join("g16.png");
    ImageBuffer::<Luma<u16>, _>::from_raw(2, 1, vec![65535u16, 32768])
        .unwrap()
        .save(&p16)
        .unwrap();
    let g = vctx::image::load_gray(&p16).unwrap();
    assert_eq!(g.data, vec![1.0, 32768.0 / 65535.0]);
    let prgb = dir.join("rgb.ppm");
    ImageBuffer::<Rgb<u8>, _>::from_raw(1, 1, vec![255u8, 0, 0])
        .unwrap()
        .save(&prgb)
        .unwrap();
    let want =
        image::DynamicImage::ImageRgb8(ImageBuffer::from_raw(1, 1, vec![255u8, 0, 0]).unwrap())
            .to_luma8();
    assert_eq!(
        vctx::image::load_gray(&prgb).unwrap().data,
        vec![want.as_raw()[0] as f64 / 255.0]
    );
    // Truncated and garbage files are decode errors naming the file.
    let png = std::fs::read(&p16).unwrap();
    let trunc = dir.join("trunc.png");
    std::fs::write(&trunc, &png[..png.len() / 2]).unwrap();
    let e = vctx::image::load_gray(&trunc).unwrap_err();
    assert!(
        matches!(e, Error::Decode { .. }) && e.to_string().contains("trunc.png"),
        "{e}"
    );
    let junk = dir.join("junk.png");
    std::fs::write(&junk, b"not an image at all").unwrap();
    assert!(matches!(
        vctx::image::load_gray(&junk),
        Err(Error::Decode { .. })
    ));
    std::fs::remove_dir_all(&dir).ok();
}

/// `[ros2]`: defaults, a file's keys, and the values a node could not run with refused by
/// name; an operator's setting, never written into a model's configuration.
#[test]
fn ros2_section_parses_validates_and_stays_out_of_models() {
    let d = Config::default().ros2;
    assert_eq!(
        (
            d.image_topic.as_str(),
            d.namespace.as_str(),
            d.node_name.as_str()
        ),
        ("/camera/image_raw", "/", "vctx")
    );
    assert_eq!(
        (d.reliable, d.depth, d.mode.as_str(), d.reject),
        (false, 5, "classify", false)
    );
    let c = Config::from_toml(
        "[ros2]\nimage_topic = \"front/image\"\nnamespace = \"/robot1\"\ndepth = 1\nmode = \"cluster\"\n",
        "t",
    )
    .unwrap();
    assert_eq!(
        (c.ros2.image_topic.as_str(), c.ros2.namespace.as_str()),
        ("front/image", "/robot1")
    );
    assert_eq!((c.ros2.depth, c.ros2.mode.as_str()), (1, "cluster"));
    for (bad, key) in [
        ("depth = 0", "ros2.depth"),
        ("mode = \"track\"", "ros2.mode"),
        ("mode = \"cluster\"\nreject = true", "ros2.reject"),
        ("node_name = \"my node\"", "ros2.node_name"),
        ("namespace = \"robot1\"", "ros2.namespace"),
        ("image_topic = \"/cam//image\"", "ros2.image_topic"),
    ] {
        let e = config_err(&format!("[ros2]\n{bad}\n"));
        assert!(e.contains(key), "{bad}: {e}");
    }
    let json = serde_json::to_string(&c).unwrap();
    assert!(!json.contains("image_topic"), "{json}");
}

/// The configurations docs/ ships (and the figures beside them) stay what they say: each
/// parses and validates, and one that sets `[novelty] false_alarm` names its calibration (the
/// rate is the Gaussian quantile's; under the held-out default it would be read by nothing but
/// the fallback, as docs/novelty-5x5.toml's was when the default changed under it).
#[test]
fn every_documented_configuration_loads_and_names_the_calibration_its_rate_needs() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 3, "{files:?}");
    for f in &files {
        let name = f.file_name().unwrap().to_string_lossy();
        let text = std::fs::read_to_string(f).unwrap();
        let c = Config::from_toml(&text, &name).unwrap_or_else(|e| panic!("{name}: {e}"));
        c.validate().unwrap();
        let table: toml::Table = text.parse().unwrap();
        let novelty = table.get("novelty").and_then(|v| v.as_table());
        if let Some(n) = novelty.filter(|n| n.contains_key("false_alarm")) {
            assert!(
                n.contains_key("calibrate"),
                "{name}: a false_alarm without a calibrate"
            );
        }
        if name == "novelty-5x5.toml" {
            assert_eq!(c.novelty.calibrate, Calibrate::Gaussian);
            assert_eq!(c.novelty.false_alarm, 1e-8);
        }
    }
    assert!(files.iter().any(|f| f.ends_with("novelty-5x5.toml")));
}

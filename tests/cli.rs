//! End-to-end tests through the built `vctx` binary.

mod common;
use common::{tempdir, vctx, vctx_status};
use std::path::{Path, PathBuf};
use std::process::Command;

fn sample() -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("data/camera.png")
        .display()
        .to_string()
}

fn write_png(path: &Path, w: u32, h: u32, seed: u64) {
    let p = common::random_plane(w as usize, h as usize, seed);
    let px: Vec<u8> = p.data.iter().map(|v| (v * 255.0) as u8).collect();
    image::GrayImage::from_raw(w, h, px)
        .unwrap()
        .save(path)
        .unwrap();
}

#[test]
fn masks_prints_the_table() {
    let (ok, out, _) = vctx(&["masks"]);
    assert!(ok);
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 35);
    assert_eq!(lines[0], "0 0");
    assert_eq!(lines[1], "1 1 (-1,-1)");
    assert_eq!(lines[6], "6 2 (-1,-1) (-1,-1)");
    let (ok, out, _) = vctx(&["masks", "--grid", "5x5"]);
    assert!(ok);
    assert_eq!(out.lines().count(), 219);
    // A bad enumerated value is clap's usage error (status 2) listing the values.
    let (code, _, err) = common::vctx_status(&["masks", "--grid", "4x4"]);
    assert!(
        code == Some(2) && err.contains("possible values: 3x3, 5x5"),
        "{err}"
    );
}

#[test]
fn features_csv_matches_the_library_and_round_trips() {
    let d = tempdir("features");
    let (a, b) = (d.join("a.png"), d.join("b,odd name.png"));
    write_png(&a, 64, 48, 1);
    write_png(&b, 50, 41, 2);
    let list = d.join("list.txt");
    std::fs::write(&list, format!("# frames\n{}\n\n", b.display())).unwrap();
    let out = d.join("f.csv");
    let (ok, stdout, err) = vctx(&[
        "features",
        a.to_str().unwrap(),
        "--list",
        list.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(stdout.is_empty());
    let csv = std::fs::read_to_string(&out).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 3);
    let header: Vec<&str> = rows[0].split(',').collect();
    // The default: 6 bands of 35 concatenated.
    assert_eq!(header.len(), 211);
    assert_eq!(
        (header[0], header[1], header[210]),
        ("path", "s0_f0", "s5_f34")
    );
    assert!(
        rows[2].starts_with(&format!("\"{}\",", b.display())),
        "a path with a comma is quoted"
    );
    let img = vctx::image::load_gray(&a).unwrap();
    let want = vctx::CpuExtractor::new(&vctx::FeatureConfig::default())
        .unwrap()
        .extract(&img)
        .unwrap();
    let got: Vec<f64> = rows[1]
        .split(',')
        .skip(1)
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(got, want, "values are written in round-trip form");
    // stdout without --output
    let (ok, stdout, _) = vctx(&["features", a.to_str().unwrap()]);
    assert!(ok);
    assert_eq!(stdout.lines().nth(1), Some(rows[1]));
}

#[test]
fn features_headers_for_concat_and_stereo() {
    let d = tempdir("stereo");
    let (l, r) = (d.join("l.png"), d.join("r.png"));
    write_png(&l, 40, 40, 3);
    write_png(&r, 40, 40, 4);
    let cfg = d.join("c.toml");
    std::fs::write(
        &cfg,
        "[features]\nstereo = \"concat\"\ncombine = \"concat\"\nscales = 2\n",
    )
    .unwrap();
    let (ok, out, err) = vctx(&[
        "features",
        "--config",
        cfg.to_str().unwrap(),
        l.to_str().unwrap(),
        "--right",
        r.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let header: Vec<&str> = out.lines().next().unwrap().split(',').collect();
    assert_eq!(header.len(), 1 + 2 * 2 * 35);
    assert_eq!(
        (header[1], header[36], header[71], header[140]),
        ("l_s0_f0", "l_s1_f0", "r_s0_f0", "r_s1_f34")
    );
    // pair: two rows, one per image
    std::fs::write(&cfg, "[features]\nstereo = \"pair\"\n").unwrap();
    let (ok, out, _) = vctx(&[
        "features",
        "--config",
        cfg.to_str().unwrap(),
        l.to_str().unwrap(),
        "--right",
        r.to_str().unwrap(),
    ]);
    assert!(ok);
    let rows: Vec<&str> = out.lines().collect();
    assert_eq!(rows.len(), 3);
    assert!(rows[1].starts_with(l.to_str().unwrap()) && rows[2].starts_with(r.to_str().unwrap()));
    // a stereo mode without right images is an error
    let (ok, _, err) = vctx(&[
        "features",
        "--config",
        cfg.to_str().unwrap(),
        l.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("--right"), "{err}");
}

#[test]
fn errors_are_one_clear_line_naming_the_file() {
    // A view range outside (0, 1] or reversed: clap's usage error (exit 2) saying what is wanted.
    for bad in ["0.9-0.5", "0-0.5", "0.5-1.5", "half"] {
        let (code, _, err) = vctx_status(&["walks", "--views", bad]);
        assert_eq!(code, Some(2), "{bad}: {err}");
        assert!(
            err.contains("expected MIN-MAX with 0 < MIN <= MAX <= 1"),
            "{err}"
        );
    }
    let d = tempdir("errors");
    let tiny = d.join("tiny.png");
    write_png(&tiny, 8, 20, 5);
    let (ok, _, err) = vctx(&["features", tiny.to_str().unwrap()]);
    assert!(!ok);
    assert!(
        err.contains("tiny.png") && err.contains("8x20") && err.contains("9x9"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");

    let corrupt = d.join("corrupt.png");
    std::fs::write(&corrupt, b"\x89PNG\r\n\x1a\n garbage").unwrap();
    let (ok, _, err) = vctx(&["features", corrupt.to_str().unwrap()]);
    assert!(
        !ok && err.contains("corrupt.png") && err.contains("decode"),
        "{err}"
    );

    let (ok, _, err) = vctx(&["features", d.join("missing.png").to_str().unwrap()]);
    assert!(!ok && err.contains("missing.png"), "{err}");

    let toml = d.join("bad.toml");
    std::fs::write(&toml, "[features]\nscales = 6\nfilterr = \"gauss\"\n").unwrap();
    let (ok, _, err) = vctx(&["features", "--config", toml.to_str().unwrap(), &sample()]);
    assert!(
        !ok && err.contains("bad.toml:3") && err.contains("filterr"),
        "{err}"
    );

    let cfg = d.join("recog.cfg");
    std::fs::write(&cfg, "Scales=6\nFilterType=MEXICAN\n").unwrap();
    let (ok, _, err) = vctx(&["features", "--config", cfg.to_str().unwrap(), &sample()]);
    assert!(
        !ok && err.contains("recog.cfg:2") && err.contains("GAUSS, LAPLACE"),
        "{err}"
    );

    let other = d.join("conf.yaml");
    std::fs::write(&other, "scales: 3").unwrap();
    let (ok, _, err) = vctx(&["features", "--config", other.to_str().unwrap(), &sample()]);
    assert!(
        !ok && err.contains(".toml") && err.contains(".cfg"),
        "{err}"
    );

    let (code, _, err) = common::vctx_status(&["features", "--backend", "tpu", &sample()]);
    assert!(
        code == Some(2) && err.contains("possible values: cpu, gpu, auto"),
        "{err}"
    );
    let (ok, _, err) = vctx(&["features"]);
    assert!(!ok && err.contains("image"), "{err}");
}

/// `vctx bench --width 96 --height 64 ARGS --json`: its stdout and the JSON line it ends with.
fn bench_json(args: &[&str]) -> (String, serde_json::Value) {
    let mut all = vec!["bench", "--width", "96", "--height", "64"];
    all.extend_from_slice(args);
    all.push("--json");
    let (ok, out, err) = vctx(&all);
    assert!(ok, "{all:?}: {err}");
    let v = common::last_json(&out);
    (out, v)
}

#[test]
fn bench_reports_json() {
    let (_, v) = bench_json(&["--frames", "4", "--threads", "1"]);
    assert_eq!(v["width"], 96);
    assert_eq!(v["height"], 64);
    assert_eq!(v["features"], 210);
    assert_eq!(v["backend"], "cpu");
    assert_eq!(v["threads"], 1);
    assert_eq!(v["precision"], "f64");
    assert!(v["fps"].as_f64().unwrap() > 0.0);
    assert!(
        (v["ms_per_frame"].as_f64().unwrap() * v["fps"].as_f64().unwrap() - 1000.0).abs() < 1e-6
    );
    // The per-frame spread: ordered, and the mean of the calls lies within it.
    let f = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"));
    assert!(0.0 < f("ms_min") && f("ms_min") <= f("ms_median") && f("ms_median") <= f("ms_p90"));
    assert!(f("ms_min") <= f("ms_per_frame") * (1.0 + 1e-9), "{v}");
    let (ok, _, err) = vctx(&["bench", "--width", "8", "--height", "8", "--frames", "1"]);
    assert!(!ok && err.contains("9x9"), "{err}");
    let (_, v) = bench_json(&["--frames", "2", "--precision", "f32"]);
    assert_eq!(v["precision"], "f32");
    assert_eq!(v["interval_ms"], 0.0);
    // Paced like a camera: call k starts no earlier than k·20 ms, so 5 frames take at least
    // 80 ms (a bound the sleeps guarantee, whatever the machine's speed).
    let (out, v) = bench_json(&["--frames", "5", "--interval", "20"]);
    assert_eq!(v["interval_ms"], 20.0);
    assert!(v["fps"].as_f64().unwrap() <= 5.0 / 0.080, "{v}");
    assert!(out.contains("one every 20 ms"), "{out}");
    for bad in ["0", "-3", "20000", "fast"] {
        let (ok, _, err) = vctx(&["bench", &format!("--interval={bad}")]);
        assert!(
            !ok && err.contains("frame period in milliseconds"),
            "{bad}: {err}"
        );
    }
}

/// `bench --peak` names the kernels, counts the frame's multiply-adds as the library does, and
/// its limit and fraction follow from the measured FMA rate; the baseline forced by `VCTX_ISA`
/// sums by mask groups.
#[test]
fn bench_names_its_kernels_and_measures_against_the_fma_limit() {
    let args = [
        "bench",
        "--width",
        "96",
        "--height",
        "64",
        "--frames",
        "4",
        "--threads",
        "1",
        "--peak",
        "--json",
    ];
    let (ok, out, err) = vctx(&args);
    assert!(ok, "{err}");
    let v = common::last_json(&out);
    let k = &v["kernel_set"];
    assert_eq!(k["isa"], v["kernels"]);
    let passes: u64 = k["passes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_u64().unwrap())
        .sum();
    assert_eq!(passes, 35, "{k}");
    let spec = vctx::FeatureSpec::new(&vctx::FeatureConfig::default(), 96, 64).unwrap();
    assert_eq!(v["multiply_adds"].as_u64(), Some(spec.multiply_adds()));
    let f = |x: &serde_json::Value| x.as_f64().unwrap();
    let p = &v["peak"];
    assert!(f(&p["fma_per_thread"]) > 1e6, "{p}");
    let limit = f(&p["fma_per_thread"]) / spec.multiply_adds() as f64;
    assert!((f(&p["limit_fps"]) / limit - 1.0).abs() < 1e-9, "{p}");
    assert!((f(&p["fraction"]) * f(&p["limit_fps"]) / f(&v["fps"]) - 1.0).abs() < 1e-9);
    let summary = out.lines().next().unwrap();
    assert!(summary.contains(k["kernel"].as_str().unwrap()), "{summary}");
    assert!(out.contains("% of it"), "{out}");

    let out = std::process::Command::new(env!("CARGO_BIN_EXE_vctx"))
        .args(&args[..args.len() - 2])
        .arg("--json")
        .env("VCTX_ISA", "baseline")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let v = common::last_json(&text);
    assert_eq!(v["kernel_set"]["kernel"], "groups", "{text}");
    assert_eq!(v["kernel_set"]["isa"], "baseline");
    assert!(v["peak"].is_null());
}

#[test]
fn models_record_their_precision_and_classify_says_when_it_differs() {
    let dir = common::tempdir("precision");
    let (cfg, model) = (dir.join("f32.toml"), dir.join("m.vctx"));
    std::fs::write(&cfg, "[features]\nprecision = \"f32\"\n").unwrap();
    let labels = textures("train");
    let m = model.to_str().unwrap();
    let c = cfg.to_str().unwrap();
    let (ok, _, err) = vctx(&["train", "--config", c, "--labels", &labels, "--model", m]);
    assert!(ok, "{err}");
    let image = common::texture("test", "brick", 0);
    // The model's precision by default: no note, and the f32 engine's features.
    let (ok, same, err) = vctx(&["classify", "--model", m, &image]);
    assert!(ok && !err.contains("trained with"), "{err}");
    let (ok, other, err) = vctx(&["classify", "--model", m, "--precision", "f64", &image]);
    assert!(ok, "{err}");
    assert!(
        err.contains("trained with f32 features; classifying with f64"),
        "{err}"
    );
    // Same class; distances within the features' tolerance, not bit for bit.
    let row = |t: &str| {
        t.lines()
            .nth(1)
            .unwrap()
            .split(',')
            .map(str::to_string)
            .collect::<Vec<_>>()
    };
    let (a, b) = (row(&same), row(&other));
    assert_eq!(a[1], b[1]);
    let (da, db): (f64, f64) = (a[2].parse().unwrap(), b[2].parse().unwrap());
    assert!(
        da != db && (da - db).abs() < 1e-3 * da.abs(),
        "{da} vs {db}"
    );
    // The other precision of the same name is a clear error in a configuration.
    std::fs::write(&cfg, "[features]\nprecision = \"f16\"\n").unwrap();
    let (ok, _, err) = vctx(&["features", "--config", c, &image]);
    assert!(
        !ok && err.contains("precision") && err.contains("f32"),
        "{err}"
    );
}

#[test]
fn every_cpu_kernel_variant_gives_the_same_features() {
    // VCTX_ISA caps the SIMD variant; they differ only in summation order.
    let run = |isa: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_vctx"))
            .args(["features", &sample()])
            .env("VCTX_ISA", isa)
            .output()
            .unwrap();
        assert!(out.status.success());
        let text = String::from_utf8(out.stdout).unwrap();
        let row = text.lines().nth(1).unwrap().to_string();
        row.split(',')
            .skip(1)
            .map(|v| v.parse::<f64>().unwrap())
            .collect::<Vec<f64>>()
    };
    let base = run("baseline");
    for isa in ["avx2", "avx512"] {
        let v = run(isa);
        let (e, i) = common::max_rel_err(&v, &base, 1e-9);
        assert!(e < 1e-10, "{isa}: feature {i}: {} vs {}", v[i], base[i]);
    }
}

fn textures(split: &str) -> String {
    common::data(&format!("textures/{split}"))
        .display()
        .to_string()
}

/// `train` says what novelty threshold the model has and how it was set: the held-out blocks'
/// margin x largest score (the threshold `classify --reject` then uses, the class that set
/// it), or the Gaussian quantile under `calibrate = "gaussian"`.
#[test]
fn train_reports_the_novelty_threshold_and_the_class_that_set_it() {
    let d = tempdir("tau-report");
    let model = d.join("m.vctx");
    let m = model.to_str().unwrap();
    let (ok, _, err) = vctx(&["train", "--labels", &textures("train"), "--model", m]);
    assert!(ok, "{err}");
    let line = err
        .lines()
        .find(|l| l.starts_with("vctx: novelty threshold "))
        .unwrap_or_else(|| panic!("{err}"));
    let number = |after: &str| -> f64 {
        let rest = &line[line.find(after).unwrap_or_else(|| panic!("{line}")) + after.len()..];
        rest.split([':', ',', ' ']).next().unwrap().parse().unwrap()
    };
    let (tau, margin, max) = (
        number("novelty threshold "),
        number("margin "),
        number("held-out score "),
    );
    // The default margin, and τ printed to 4 decimals.
    assert_eq!(margin, 0.5, "{line}");
    assert!((tau - margin * max).abs() <= 1e-4, "{line}");
    let class = line
        .split("of class ")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap();
    assert!(["brick", "grass", "gravel"].contains(&class), "{line}");
    // 18 images, 3 views each, 3 classes; the others' largest held-out score at most τ's own.
    assert!(
        line.contains("(54 held-out frames of 3 classes; the other classes' largest is 0."),
        "{line}"
    );
    // classify --reject measures with the same threshold.
    let brick = format!("{}/brick/00.png", textures("test"));
    let (ok, out, err) = vctx(&["classify", "--model", m, "--reject", &brick]);
    assert!(ok, "{err}");
    let rows: Vec<&str> = out.lines().collect();
    let col = rows[0].split(',').position(|c| c == "threshold").unwrap();
    let used: f64 = rows[1].split(',').nth(col).unwrap().parse().unwrap();
    assert!((used - tau).abs() <= 1e-4, "{used} vs {line}");
    // The Gaussian calibration says so.
    let cfg = d.join("g.toml");
    std::fs::write(&cfg, "[novelty]\ncalibrate = \"gaussian\"\n").unwrap();
    let args = [
        "train",
        "--new",
        "--config",
        cfg.to_str().unwrap(),
        "--labels",
        &textures("train"),
        "--model",
        m,
    ];
    let (ok, _, err) = vctx(&args);
    assert!(ok, "{err}");
    assert!(
        err.contains("the Gaussian quantile of false_alarm 0.01") && !err.contains("held-out"),
        "{err}"
    );
}

#[test]
fn train_classify_eval_merge_end_to_end() {
    let d = tempdir("e2e");
    let model = d.join("m.vctx");
    let m = model.to_str().unwrap();
    let (ok, _, err) = vctx(&["train", "--labels", &textures("train"), "--model", m]);
    assert!(ok, "{err}");
    assert!(
        // The default trains two band-shifted views per image too (SPEC §9.1).
        err.contains("18 images (54 samples)") && err.contains("3 classes"),
        "{err}"
    );
    // classify the brick test windows: header, one row each, the class with the least distance
    let bricks: Vec<String> = (0..3)
        .map(|i| format!("{}/brick/{i:02}.png", textures("test")))
        .collect();
    let mut args = vec!["classify", "--model", m];
    args.extend(bricks.iter().map(String::as_str));
    let (ok, out, err) = vctx(&args);
    assert!(ok, "{err}");
    let rows: Vec<&str> = out.lines().collect();
    assert_eq!(
        rows[0],
        "path,class,distance,posterior,d_brick,d_grass,d_gravel"
    );
    assert_eq!(rows.len(), 4);
    for r in &rows[1..] {
        let f: Vec<&str> = r.split(',').collect();
        assert_eq!(f[1], "brick", "{r}");
        let ds: Vec<f64> = f[4..].iter().map(|v| v.parse().unwrap()).collect();
        let dist: f64 = f[2].parse().unwrap();
        assert_eq!(dist, ds[0]);
        assert!(ds.iter().all(|v| *v >= dist));
        let p: f64 = f[3].parse().unwrap();
        assert!(p > 0.0 && p <= 1.0);
    }
    // the library gives the same distances
    let mut lib = vctx::Model::load(&model).unwrap();
    let img = vctx::image::load_gray(std::path::Path::new(&bricks[0])).unwrap();
    let x = vctx::CpuExtractor::new(&lib.config.features)
        .unwrap()
        .extract(&img)
        .unwrap();
    let dec = lib
        .classify(&x, vctx::config::Mode::Transformed, "b")
        .unwrap();
    let first: Vec<f64> = rows[1]
        .split(',')
        .skip(4)
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(first, dec.distances);

    // continue training with another feature configuration: an error, the model untouched
    let before = std::fs::read(&model).unwrap();
    let cfg = d.join("c.toml");
    std::fs::write(&cfg, "[features]\ngrid = \"5x5\"\n").unwrap();
    let (ok, _, err) = vctx(&[
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--labels",
        &textures("train"),
        "--model",
        m,
    ]);
    assert!(
        !ok && err.contains("another feature configuration"),
        "{err}"
    );
    assert_eq!(std::fs::read(&model).unwrap(), before);
    // continue with the same configuration: twice the samples
    let (ok, _, err) = vctx(&["train", "--labels", &textures("train"), "--model", m]);
    assert!(ok && err.contains("108 samples"), "{err}");

    // eval --json, and --compare with all three modes
    let (ok, out, err) = vctx(&[
        "eval",
        "--train",
        &textures("train"),
        "--test",
        &textures("test"),
        "--json",
    ]);
    assert!(ok, "{err}");
    let v = common::last_json(&out);
    assert_eq!(
        v["classes"],
        serde_json::json!(["brick", "grass", "gravel"])
    );
    assert_eq!(v["mode"], "transformed");
    let conf: Vec<Vec<u64>> = serde_json::from_value(v["confusion"].clone()).unwrap();
    let total: u64 = conf.iter().flatten().sum();
    let diag: u64 = (0..3).map(|i| conf[i][i]).sum();
    assert_eq!(total, 9);
    assert!((v["accuracy"].as_f64().unwrap() - diag as f64 / 9.0).abs() < 1e-12);
    assert_eq!(v["per_class"]["brick"], 1.0);
    let (ok, out, _) = vctx(&[
        "eval",
        "--train",
        &textures("train"),
        "--test",
        &textures("test"),
        "--compare",
        "--json",
    ]);
    assert!(ok);
    let v = common::last_json(&out);
    for mode in ["transformed", "complete", "euclidean"] {
        assert_eq!(v["modes"][mode]["mode"], mode);
    }

    // merge: a manifest-trained half and a directory-trained model
    let manifest = d.join("labels.csv");
    let mut text = String::from("path,label\n");
    for label in ["brick", "grass"] {
        for i in 0..6 {
            text.push_str(&format!(
                "{}/{label}/{i:02}.png,{label}\n",
                textures("train")
            ));
        }
    }
    std::fs::write(&manifest, text).unwrap();
    let half = d.join("half.vctx");
    let (ok, _, err) = vctx(&[
        "train",
        "--labels",
        manifest.to_str().unwrap(),
        "--model",
        half.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let merged = d.join("merged.vctx");
    let (ok, _, err) = vctx(&[
        "merge",
        m,
        half.to_str().unwrap(),
        "-o",
        merged.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let mm = vctx::Model::load(&merged).unwrap();
    // Three samples per image (two band shifts).
    assert_eq!(mm.stats().total(), 108 + 36);
    assert_eq!(mm.class_names(), vec!["brick", "grass", "gravel"]);

    // a damaged model file is an error naming it
    let bytes = std::fs::read(&model).unwrap();
    let broken = d.join("broken.vctx");
    std::fs::write(&broken, &bytes[..bytes.len() - 9]).unwrap();
    let (ok, _, err) = vctx(&["classify", "--model", broken.to_str().unwrap(), &bricks[0]]);
    assert!(
        !ok && err.contains("broken.vctx") && err.contains("truncated"),
        "{err}"
    );

    // one class: transformed mode is an error, euclidean works
    let one = d.join("one.csv");
    std::fs::write(
        &one,
        format!("path,label\n{},brick\n{},brick\n", bricks[0], bricks[1]),
    )
    .unwrap();
    let onem = d.join("one.vctx");
    assert!(
        vctx(&[
            "train",
            "--labels",
            one.to_str().unwrap(),
            "--model",
            onem.to_str().unwrap()
        ])
        .0
    );
    let (ok, _, err) = vctx(&["classify", "--model", onem.to_str().unwrap(), &bricks[2]]);
    assert!(
        !ok && err.contains("need at least 2 trained classes, have 1"),
        "{err}"
    );
    let (ok, out, _) = vctx(&[
        "classify",
        "--model",
        onem.to_str().unwrap(),
        "--distance",
        "euclidean",
        &bricks[2],
    ]);
    assert!(ok && out.lines().nth(1).unwrap().contains(",brick,"));

    // plot writes a PNG
    let png = d.join("p.png");
    let (ok, _, err) = vctx(&[
        "plot",
        "--model",
        m,
        "--labels",
        &textures("train"),
        "--test",
        &textures("test"),
        "--output",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let img = image::open(&png).unwrap();
    // 900 for the chart, 210 for the legend beside it (it never covers the data).
    assert_eq!((img.width(), img.height()), (1110, 650));
}

#[test]
fn demo_prints_the_recognition_table_and_writes_the_plot() {
    let d = tempdir("demo");
    let (ok, out, err) = vctx(&["demo", "--output", d.to_str().unwrap()]);
    assert!(ok, "{err}");
    let rates = |label: &str| -> Vec<f64> {
        let line = out
            .lines()
            .find(|l| l.starts_with(label))
            .unwrap_or_else(|| panic!("{out}"));
        line[label.len()..]
            .split_whitespace()
            .map(|v| v.trim_end_matches('%').parse().unwrap())
            .collect()
    };
    for label in ["thesis, 1 scale", "thesis, 6 half-octave scales", "default"] {
        let r = rates(label);
        assert_eq!(r.len(), 3, "{out}");
        assert!(r[0] >= 90.0, "{label}: at the training distance {r:?}");
    }
    assert!(d.join("demo_lda.png").exists());
}

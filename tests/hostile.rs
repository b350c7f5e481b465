//! What a hostile probe found (issue 31), each case a test that failed before its fix: a frame
//! that poisons the model, images without a pixel cap on the command line, durations that
//! panic, answers that disagree with the state, slow-loris clients, raw frames beyond their
//! limit or their size, symlinks, truncated images, and saves that change a model's mode or
//! replace its symlink.

mod common;
use common::{address, serve_stdin, spawn_serve, tempdir, texture, trained, vctx, vctx_status};
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::fs::PermissionsExt;
use std::time::{Duration, Instant};

/// A request line followed by its raw bytes.
fn raw_request(v: Value, bytes: &[u8]) -> Vec<u8> {
    let mut out = format!("{v}\n").into_bytes();
    out.extend_from_slice(bytes);
    out
}

/// A 64FC1 frame (little-endian) of `w` x `h` values around `scale`.
fn f64_frame(w: usize, h: usize, scale: f64) -> Vec<u8> {
    let p = common::random_plane(w, h, 9);
    p.data
        .iter()
        .flat_map(|v| ((0.5 + v) * scale).to_le_bytes())
        .collect()
}

#[test]
fn a_frame_that_would_poison_the_statistics_is_refused_and_changes_nothing() {
    let (_d, m) = trained("hostile-poison");
    let before = vctx::Model::load(&m).unwrap();
    let (w, h) = (48usize, 48usize);
    let px = f64_frame(w, h, 1e100);
    let frame = |id: &str, mode: &str| {
        let mut v = json!({"id": id, "mode": mode, "frame": {"width": w, "height": h, "encoding": "64FC1", "bytes": px.len()}});
        if mode == "train" {
            v["class"] = json!("brick");
        }
        raw_request(v, &px)
    };
    let mut input = Vec::new();
    for mode in ["train", "train_new", "cluster"] {
        input.extend(frame(mode, mode));
    }
    input.extend(format!("{}\n", json!({"id": "save", "mode": "save"})).as_bytes());
    input.extend(
        format!(
            "{}\n",
            json!({"id": "after", "mode": "classify", "image": texture("test", "grass", 0)})
        )
        .as_bytes(),
    );
    let (resp, ok, err) = serve_stdin(
        &["--model", m.to_str().unwrap(), "--allow-any-path"],
        &input,
    );
    assert!(ok, "{err}");
    for r in &resp[..3] {
        assert_eq!(r["ok"], false, "{r}");
        let e = r["error"].as_str().unwrap();
        assert!(e.contains("beyond ±1e100"), "{r}");
    }
    assert_eq!(resp[3]["ok"], true, "{}", resp[3]);
    // Nothing changed: the saved model equals the one before, loads, and still classifies.
    let after = vctx::Model::load(&m).unwrap();
    assert_eq!(after.stats(), before.stats());
    assert_eq!(resp[4]["class"], "grass", "{}", resp[4]);
    // The library refuses such a sample on every training path, and the model stays as it was.
    let mut lib = before.clone();
    let huge = vec![1e200; lib.dim()];
    assert!(lib.train("brick", &huge, "huge").is_err());
    assert!(lib.train("newclass", &huge, "huge").is_err());
    assert!(lib.train_new(None, &huge, "huge").is_err());
    assert_eq!(lib.stats(), before.stats());
    assert_eq!(lib.class_names(), before.class_names());
    // Within the magnitude bound but far from a class's first sample, the update's result is
    // checked too: a scatter whose rounding breaks positive semi-definiteness is undone.
    let mut m2 = vctx::Model::new(vctx::Config::thesis());
    let mut x = vec![1e-90; m2.dim()];
    m2.train("tiny", &x, "first").unwrap();
    x[0] = 1e100;
    x[1] = -1e100;
    let snapshot = m2.stats().clone();
    match m2.train("tiny", &x, "far") {
        Ok(_) => {
            assert!(vctx::Model::from_bytes(&m2.to_bytes(), std::path::Path::new("m")).is_ok())
        }
        Err(e) => {
            assert!(e.to_string().contains("model unchanged"), "{e}");
            assert_eq!(m2.stats(), &snapshot);
        }
    }
}

/// A 16x16 baseline JPEG whose frame header (SOF0) is then made to claim `w` x `h`.
fn jpeg_claiming(w: u16, h: u16) -> Vec<u8> {
    let img = image::GrayImage::from_fn(16, 16, |x, y| image::Luma([(x * 16 + y) as u8]));
    let mut bytes = Vec::new();
    image::DynamicImage::ImageLuma8(img)
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
    let sof = bytes.windows(2).position(|p| p == [0xFF, 0xC0]).unwrap();
    bytes[sof + 5..sof + 7].copy_from_slice(&h.to_be_bytes());
    bytes[sof + 7..sof + 9].copy_from_slice(&w.to_be_bytes());
    bytes
}

#[test]
fn the_command_line_caps_pixels_and_reads_only_regular_files() {
    let d = tempdir("hostile-cli");
    let bomb = d.join("bomb.jpg");
    std::fs::write(&bomb, jpeg_claiming(65500, 65500)).unwrap();
    let (model, _) = (d.join("m.vctx"), ());
    common::train_textures(&model);
    let b = bomb.to_str().unwrap();
    for args in [
        vec!["features", b],
        vec!["classify", "--model", model.to_str().unwrap(), b],
    ] {
        let (code, _, err) = vctx_status(&args);
        assert_eq!(code, Some(1), "{args:?}: {err}");
        assert!(
            err.contains("65500x65500") && err.contains("max_pixels"),
            "{err}"
        );
    }
    // The cap is a setting: [input] in --config, or --max-pixels.
    let small = d.join("small.png");
    image::GrayImage::from_fn(64, 48, |x, y| image::Luma([(x ^ y) as u8]))
        .save(&small)
        .unwrap();
    let s = small.to_str().unwrap();
    let (code, _, err) = vctx_status(&["features", "--max-pixels", "1000", s]);
    assert!(code == Some(1) && err.contains("3072 pixels"), "{err}");
    let cfg = d.join("input.toml");
    std::fs::write(&cfg, "[input]\nmax_pixels = 1000\n").unwrap();
    let (code, _, err) = vctx_status(&["features", "--config", cfg.to_str().unwrap(), s]);
    assert!(code == Some(1) && err.contains("input.max_pixels"), "{err}");
    let (code, _, err) = vctx_status(&["features", "--max-image-bytes", "100", s]);
    assert!(code == Some(1) && err.contains("max_image_bytes"), "{err}");
    // A device and a FIFO are refused at once, never read.
    let fifo = d.join("fifo.png");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let t = Instant::now();
    for p in ["/dev/zero", fifo.to_str().unwrap()] {
        let (code, _, err) = vctx_status(&["features", p]);
        assert_eq!(code, Some(1), "{p}: {err}");
        assert!(err.contains("not a regular file"), "{p}: {err}");
    }
    assert!(t.elapsed() < Duration::from_secs(20), "a refusal blocked");
}

#[test]
fn durations_and_sizes_out_of_range_are_refused_when_parsed() {
    let (d, m) = trained("hostile-durations");
    let m = m.to_str().unwrap();
    for v in ["1e20", "1e-10", "nan", "-1"] {
        let opt = format!("--idle-timeout={v}");
        let (code, _, err) = vctx_status(&["serve", "--model", m, &opt]);
        assert_eq!(code, Some(2), "--idle-timeout {v}: {err}");
        assert!(
            err.contains("--idle-timeout") && err.contains("30 days"),
            "{err}"
        );
    }
    for (key, value) in [
        ("idle_timeout", "1e20"),
        ("idle_timeout", "1e-10"),
        ("request_timeout", "0"),
        ("max_line_bytes", "0"),
    ] {
        let cfg = d.join(format!("{key}.toml"));
        std::fs::write(&cfg, format!("[service]\n{key} = {value}\n")).unwrap();
        let (code, _, err) =
            vctx_status(&["serve", "--model", m, "--config", cfg.to_str().unwrap()]);
        assert_eq!(code, Some(1), "{key} = {value}: {err}");
        assert!(err.contains(&format!("service.{key}")), "{err}");
    }
}

#[test]
fn a_log_that_fails_after_an_update_is_a_warning_in_an_ok_answer() {
    let (d, m) = trained("hostile-logfull");
    let cfg = d.join("full.toml");
    std::fs::write(&cfg, "[files]\nlogfile = \"/dev/full\"\n").unwrap();
    let req =
        json!({"id": 1, "mode": "train", "image": texture("test", "grass", 0), "class": "grass"});
    let (resp, ok, err) = serve_stdin(
        &[
            "--model",
            m.to_str().unwrap(),
            "--allow-any-path",
            "--config",
            cfg.to_str().unwrap(),
        ],
        format!("{req}\n").as_bytes(),
    );
    assert!(ok, "{err}");
    assert_eq!(resp[0]["ok"], true, "{}", resp[0]);
    let warn = resp[0]["warnings"][0].as_str().unwrap();
    assert!(warn.contains("No space left"), "{warn}");
    // The answer said it was trained: it was, and saved.
    assert_eq!(vctx::Model::load(&m).unwrap().stats().total(), 19);
}

#[test]
fn a_client_that_trickles_a_request_is_cut_off_at_the_request_deadline() {
    let (_d, m) = trained("hostile-loris");
    let mut child = spawn_serve(&[
        "--model",
        m.to_str().unwrap(),
        "--listen",
        "127.0.0.1:0",
        "--idle-timeout",
        "30",
        "--request-timeout",
        "1",
        "--max-connections",
        "2",
    ]);
    let addr = address(&mut child);
    // Two clients hold every slot, each sending a request a byte every 100 ms (4 s for the
    // line): the deadline cuts both off after about 1 s, answered with a line that says why.
    let line = format!(
        "{}\n",
        json!({"id": 1, "mode": "stats", "pad": "x".repeat(10)})
    );
    let loris = |addr: String, line: String| {
        std::thread::spawn(move || {
            let mut c = std::net::TcpStream::connect(&addr).unwrap();
            let t = Instant::now();
            let mut sent = 0;
            for b in line.bytes() {
                if c.write_all(&[b]).is_err() {
                    break;
                }
                sent += 1;
                std::thread::sleep(Duration::from_millis(100));
            }
            let mut answer = String::new();
            let _ = BufReader::new(&c).read_line(&mut answer);
            (sent, line.len(), t.elapsed(), answer)
        })
    };
    let lorises: Vec<_> = (0..2).map(|_| loris(addr.clone(), line.clone())).collect();
    for l in lorises {
        let (sent, len, _, answer) = l.join().unwrap();
        assert!(
            sent < len,
            "the whole trickled line was taken ({sent} of {len} bytes)"
        );
        assert!(answer.contains("service.request_timeout"), "{answer:?}");
    }
    // The slots are free again: a good client is answered.
    let mut good = std::net::TcpStream::connect(&addr).unwrap();
    let r = common::ask(&mut good, &json!({"id": 2, "mode": "stats"}));
    assert_eq!(r["ok"], true, "{r}");
    let _ = child.kill();
    let _ = child.wait();
}

#[test]
fn raw_frames_beyond_their_limit_or_size_are_refused_and_skipped() {
    let (_d, m) = trained("hostile-raw");
    let (w, h) = (64usize, 48usize);
    let px = vec![100u8; w * h];
    let ok_frame = |id: &str| {
        raw_request(
            json!({"id": id, "mode": "classify", "frame": {"width": w, "height": h, "encoding": "mono8", "bytes": px.len()}}),
            &px,
        )
    };
    let mut input = Vec::new();
    // 1 MiB is the limit here: 1.5 MiB of raw bytes are refused (not 2x the limit).
    let big = vec![7u8; 1536 * 1024];
    input.extend(raw_request(
        json!({"id": "big", "mode": "classify", "frame": {"width": 1536, "height": 1024, "encoding": "mono8", "bytes": big.len()}}),
        &big,
    ));
    input.extend(ok_frame("after-big"));
    // Bytes that do not match width x height x encoding (and step).
    input.extend(raw_request(
        json!({"id": "short", "mode": "classify", "frame": {"width": w, "height": h, "encoding": "mono8", "bytes": px.len() - 1}}),
        &px[1..],
    ));
    input.extend(raw_request(
        json!({"id": "long", "mode": "classify", "frame": {"width": w, "height": h, "encoding": "mono16", "bytes": px.len()}}),
        &px,
    ));
    input.extend(ok_frame("after-mismatch"));
    // Both data and bytes.
    input.extend(raw_request(
        json!({"id": "both", "mode": "classify", "frame": {"width": w, "height": h, "encoding": "mono8", "data": "AAAA", "bytes": px.len()}}),
        &px,
    ));
    input.extend(ok_frame("after-both"));
    let (resp, ok, err) = serve_stdin(
        &[
            "--model",
            m.to_str().unwrap(),
            "--max-image-bytes",
            "1048576",
        ],
        &input,
    );
    assert!(ok, "{err}");
    let ids: Vec<&str> = resp.iter().map(|r| r["id"].as_str().unwrap()).collect();
    assert_eq!(
        ids,
        [
            "big",
            "after-big",
            "short",
            "long",
            "after-mismatch",
            "both",
            "after-both"
        ]
    );
    let by = |id: &str| resp.iter().find(|r| r["id"] == id).unwrap();
    assert!(
        by("big")["error"]
            .as_str()
            .unwrap()
            .contains("max_image_bytes"),
        "{}",
        by("big")
    );
    for (id, want) in [
        ("short", "exactly 3072 bytes"),
        ("long", "exactly 6144 bytes"),
    ] {
        let e = by(id)["error"].as_str().unwrap();
        assert!(e.contains(want), "{id}: {e}");
    }
    assert!(
        by("both")["error"].as_str().unwrap().contains("either"),
        "{}",
        by("both")
    );
    for id in ["after-big", "after-mismatch", "after-both"] {
        assert_eq!(by(id)["ok"], true, "{}", by(id));
    }
}

#[test]
fn with_allow_any_path_a_symlink_is_a_path_like_any_other() {
    let (d, m) = trained("hostile-anypath");
    let link = d.join("link.png");
    std::os::unix::fs::symlink(texture("test", "brick", 0), &link).unwrap();
    let req = json!({"id": 1, "mode": "classify", "image": link});
    let (resp, ok, err) = serve_stdin(
        &["--model", m.to_str().unwrap(), "--allow-any-path"],
        format!("{req}\n").as_bytes(),
    );
    assert!(ok, "{err}");
    assert_eq!(
        (resp[0]["ok"].clone(), resp[0]["class"].clone()),
        (json!(true), json!("brick")),
        "{}",
        resp[0]
    );
}

#[test]
fn a_truncated_jpeg_is_an_error_unless_lenient() {
    let d = tempdir("hostile-truncated");
    let img = image::GrayImage::from_fn(80, 64, |x, y| image::Luma([((x * 7) ^ (y * 3)) as u8]));
    let mut bytes = Vec::new();
    image::DynamicImage::ImageLuma8(img)
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
    let whole = d.join("whole.jpg");
    std::fs::write(&whole, &bytes).unwrap();
    let (ok, _, err) = vctx(&["features", whole.to_str().unwrap()]);
    assert!(ok, "{err}");
    for frac in [0.3, 0.6, 0.9, 0.99] {
        let cut = d.join(format!("cut{frac}.jpg"));
        std::fs::write(&cut, &bytes[..(bytes.len() as f64 * frac) as usize]).unwrap();
        let c = cut.to_str().unwrap();
        let (code, _, err) = vctx_status(&["features", c]);
        assert!(
            code == Some(1) && err.contains("truncated JPEG"),
            "{frac}: {err}"
        );
        let (ok, _, err) = vctx(&["features", "--lenient", c]);
        assert!(ok, "--lenient {frac}: {err}");
    }
    // The service refuses it too.
    let (_d, m) = trained("hostile-truncated-serve");
    let cut = d.join("cut0.6.jpg");
    let req = json!({"id": 1, "mode": "classify", "image": cut});
    let (resp, _, _) = serve_stdin(
        &["--model", m.to_str().unwrap(), "--allow-any-path"],
        format!("{req}\n").as_bytes(),
    );
    assert!(
        resp[0]["error"]
            .as_str()
            .unwrap()
            .contains("truncated JPEG"),
        "{}",
        resp[0]
    );
}

#[test]
fn a_save_keeps_the_models_mode_and_writes_through_its_symlink() {
    let (d, m) = trained("hostile-saves");
    std::fs::set_permissions(&m, std::fs::Permissions::from_mode(0o600)).unwrap();
    let req =
        json!({"id": 1, "mode": "train", "image": texture("test", "grass", 0), "class": "grass"});
    let (resp, ok, err) = serve_stdin(
        &["--model", m.to_str().unwrap(), "--allow-any-path"],
        format!("{req}\n{}\n", json!({"id": 2, "mode": "save"})).as_bytes(),
    );
    assert!(ok && resp[1]["ok"] == true, "{err} {resp:?}");
    let mode = |p: &std::path::Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode(&m), 0o600);
    assert_eq!(vctx::Model::load(&m).unwrap().stats().total(), 19);
    // vctx train keeps it too.
    let labels = common::data("textures/train").display().to_string();
    let (ok, _, err) = vctx(&["train", "--labels", &labels, "--model", m.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert_eq!(mode(&m), 0o600);
    // Through a symlink: the target is replaced, the link stays a link.
    let link = d.join("current.vctx");
    std::os::unix::fs::symlink(&m, &link).unwrap();
    let (ok, _, err) = vctx(&[
        "train",
        "--labels",
        &labels,
        "--model",
        link.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(vctx::Model::load(&m).unwrap().stats().total(), 19 + 36);
    assert_eq!(mode(&m), 0o600);
    // A new file gets the umask's mode (not the 0600 of some other file).
    let fresh = d.join("fresh.vctx");
    common::train_textures(&fresh);
    let umask_mode = {
        let probe = d.join("probe");
        std::fs::write(&probe, "").unwrap();
        mode(&probe)
    };
    assert_eq!(mode(&fresh), umask_mode);
}

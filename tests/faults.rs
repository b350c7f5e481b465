//! The service and the file writers under hostile input and faults (issue 18): FIFOs, devices,
//! decompression bombs, invalid UTF-8, overlong lines, many idle connections, planted temporary
//! files, a full disk, kill -9 during saves, crafted model files; and frames sent in requests.

mod common;
use common::{texture, vctx};
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::spawn_serve as serve;
use common::{address, ask, serve_stdin, term, trained};

#[test]
fn fifos_devices_and_paths_outside_the_root_are_refused_without_blocking() {
    let (d, m) = trained("fault-files");
    let root = d.join("frames");
    std::fs::create_dir_all(&root).unwrap();
    std::fs::copy(texture("test", "brick", 0), root.join("ok.png")).unwrap();
    assert!(Command::new("mkfifo")
        .arg(root.join("fifo"))
        .status()
        .unwrap()
        .success());
    std::os::unix::fs::symlink("/etc/passwd", root.join("escape.png")).unwrap();
    std::fs::create_dir_all(root.join("sub")).unwrap();
    let mut child = serve(&[
        "--model",
        m.to_str().unwrap(),
        "--listen",
        "127.0.0.1:0",
        "--root",
        root.to_str().unwrap(),
    ]);
    let addr = address(&mut child);
    let mut a = std::net::TcpStream::connect(&addr).unwrap();
    let t = Instant::now();
    std::os::unix::fs::symlink("/nonexistent/x.png", root.join("dangling.png")).unwrap();
    let outside = "refused: not inside the service's root";
    let cases = [
        ("fifo", "not a regular file"),
        ("sub", "not a regular file"),
        // Outside the root: one answer whether or not a file exists there.
        ("escape.png", outside),
        ("dangling.png", outside),
        ("../m.vctx", outside),
        ("../no-such-file.png", outside),
        ("/etc/passwd", outside),
        ("/no/such/file.png", outside),
        ("sub/../../m.vctx", outside),
        // Inside it, a missing file is said to be missing.
        ("sub/missing.png", "No such file"),
    ];
    for (p, want) in cases {
        let r = ask(&mut a, &json!({"id": p, "mode": "classify", "image": p}));
        assert_eq!(r["ok"], false, "{p}: {r}");
        assert!(r["error"].as_str().unwrap().contains(want), "{p}: {r}");
    }
    assert!(t.elapsed() < Duration::from_secs(5), "a refusal blocked");
    // Another client is answered meanwhile, and a file in the root is read.
    let mut b = std::net::TcpStream::connect(&addr).unwrap();
    // A relative path, and an absolute path that resolves inside the root, are read.
    let inside = root.canonicalize().unwrap().join("sub/../ok.png");
    for p in ["ok.png", inside.to_str().unwrap()] {
        let r = ask(&mut b, &json!({"id": 1, "mode": "classify", "image": p}));
        assert_eq!(
            (r["ok"].clone(), r["class"].clone()),
            (json!(true), json!("brick")),
            "{p}: {r}"
        );
    }
    assert!(term(&mut child) < Duration::from_secs(1));

    // Without a root, paths are refused unless --allow-any-path; devices stay refused.
    let (resp, ok, _) = serve_stdin(
        &["--model", m.to_str().unwrap()],
        format!(
            "{}\n",
            json!({"id": 1, "mode": "classify", "image": texture("test", "brick", 0)})
        )
        .as_bytes(),
    );
    assert!(ok);
    assert!(
        resp[0]["error"]
            .as_str()
            .unwrap()
            .contains("--allow-any-path"),
        "{}",
        resp[0]
    );
    let (resp, _, _) = serve_stdin(
        &["--model", m.to_str().unwrap(), "--allow-any-path"],
        format!(
            "{}\n",
            json!({"id": 1, "mode": "classify", "image": "/dev/zero"})
        )
        .as_bytes(),
    );
    assert!(
        resp[0]["error"]
            .as_str()
            .unwrap()
            .contains("not a regular file"),
        "{}",
        resp[0]
    );
}

/// A PNG whose header claims `w` x `h` pixels (the pixel data is not there).
fn png_header(w: u32, h: u32) -> Vec<u8> {
    fn crc(bytes: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &b in bytes {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    }
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    // IHDR, a first IDAT (an empty zlib stream: the decoder would ask for more) and IEND.
    for (kind, body) in [
        (b"IHDR", ihdr),
        (b"IDAT", vec![0x78, 0x01, 0x01, 0x00, 0x00, 0xff, 0xff]),
        (b"IEND", Vec::new()),
    ] {
        let mut chunk = kind.to_vec();
        chunk.extend_from_slice(&body);
        out.extend_from_slice(&(body.len() as u32).to_be_bytes());
        out.extend_from_slice(&chunk);
        out.extend_from_slice(&crc(&chunk).to_be_bytes());
    }
    out
}

#[test]
fn bombs_overlong_lines_and_invalid_utf8_are_answered_and_the_stream_goes_on() {
    let (d, m) = trained("fault-lines");
    let root = d.join("frames");
    std::fs::create_dir_all(&root).unwrap();
    std::fs::write(root.join("bomb.png"), png_header(20000, 20000)).unwrap();
    let cfg = d.join("limits.toml");
    std::fs::write(
        &cfg,
        "[service]\nmax_line_bytes = 4096\nmax_pixels = 1000000\n",
    )
    .unwrap();
    let mut input = Vec::new();
    input.extend_from_slice(b"\xff\xfe not utf-8\n");
    input.extend_from_slice(format!("{}\n", json!({"id": 2, "mode": "stats"})).as_bytes());
    input.extend_from_slice(
        format!("{{\"id\": 3, \"pad\": \"{}\"}}\n", "x".repeat(10_000)).as_bytes(),
    );
    input.extend_from_slice(
        format!(
            "{}\n",
            json!({"id": 4, "mode": "classify", "image": "bomb.png"})
        )
        .as_bytes(),
    );
    let big = json!({"id": 5, "mode": "classify", "frame": {"width": 5000, "height": 5000, "encoding": "mono8", "bytes": 25_000_000}});
    input.extend_from_slice(format!("{big}\n").as_bytes());
    input.extend(std::iter::repeat_n(0u8, 25_000_000));
    input.extend_from_slice(format!("{}\n", json!({"id": 6, "mode": "stats"})).as_bytes());
    let (resp, ok, err) = serve_stdin(
        &[
            "--model",
            m.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--root",
            root.to_str().unwrap(),
        ],
        &input,
    );
    assert!(ok, "{err}");
    assert_eq!(resp.len(), 6, "{resp:?}");
    let e = |i: usize| resp[i]["error"].as_str().unwrap_or_default().to_string();
    assert!(e(0).contains("UTF-8"), "{}", e(0));
    assert_eq!(resp[1]["ok"], true);
    assert!(e(2).contains("max_line_bytes"), "{}", e(2));
    assert!(
        e(3).contains("20000x20000") && e(3).contains("max_pixels"),
        "{}",
        e(3)
    );
    assert!(
        e(4).contains("max_pixels") || e(4).contains("max_image_bytes"),
        "{}",
        e(4)
    );
    assert_eq!(
        (resp[5]["id"].clone(), resp[5]["ok"].clone()),
        (json!(6), json!(true))
    );
    // The same through the library: the decoder refuses before allocating the pixels.
    let e = vctx::image::decode_gray_limited(&png_header(20000, 20000), 1 << 24).unwrap_err();
    assert!(matches!(e, vctx::Error::Limit { .. }), "{e}");
}

#[test]
fn connections_beyond_the_limit_are_refused_and_idle_ones_closed() {
    let (d, m) = trained("fault-conns");
    let cfg = d.join("c.toml");
    std::fs::write(&cfg, "[service]\nmax_connections = 4\nidle_timeout = 1.5\n").unwrap();
    let mut child = serve(&[
        "--model",
        m.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--listen",
        "127.0.0.1:0",
    ]);
    let addr = address(&mut child);
    let idle: Vec<_> = (0..3)
        .map(|_| std::net::TcpStream::connect(&addr).unwrap())
        .collect();
    let mut active = std::net::TcpStream::connect(&addr).unwrap();
    assert_eq!(
        ask(&mut active, &json!({"id": 1, "mode": "stats"}))["ok"],
        true
    );
    // The fifth gets one line saying why, then the connection closes.
    std::thread::sleep(Duration::from_millis(100));
    let mut extra = std::net::TcpStream::connect(&addr).unwrap();
    let mut text = String::new();
    extra.read_to_string(&mut text).unwrap();
    assert!(text.contains("max_connections"), "{text}");
    // Idle connections are closed after the timeout, with a last line; their slots free up.
    let mut r = BufReader::new(idle[0].try_clone().unwrap());
    let mut line = String::new();
    r.read_line(&mut line).unwrap();
    assert!(line.contains("idle_timeout"), "{line}");
    std::thread::sleep(Duration::from_millis(300));
    let mut again = std::net::TcpStream::connect(&addr).unwrap();
    assert_eq!(
        ask(&mut again, &json!({"id": 2, "mode": "stats"}))["ok"],
        true
    );
    // Many more connection attempts than the limit: no crash.
    let flood: Vec<_> = (0..50)
        .filter_map(|_| std::net::TcpStream::connect(&addr).ok())
        .collect();
    assert_eq!(
        ask(&mut again, &json!({"id": 3, "mode": "stats"}))["ok"],
        true
    );
    drop(flood);
    // SIGTERM ends it within a second, a client half-way through a line or not.
    write!(again, "{{\"id\": 4, \"mo").unwrap();
    assert!(term(&mut child) < Duration::from_secs(1));
}

#[test]
fn saves_cannot_be_redirected_and_failures_are_never_silent() {
    let (d, m) = trained("fault-saves");
    let before = std::fs::read(&m).unwrap();
    // A symlink planted where the old predictable temporary name was, and a stale temporary
    // file of a dead process.
    let victim = d.join("victim.txt");
    std::fs::write(&victim, "precious").unwrap();
    for pid in [std::process::id() + 1, 1] {
        std::os::unix::fs::symlink(&victim, d.join(format!(".m.vctx.tmp-{pid}"))).unwrap();
    }
    let stale = d.join(".m.vctx.tmp-999999999-0123456789abcdef");
    std::fs::write(&stale, "").unwrap();
    let g0 = texture("test", "grass", 0);
    let train = json!({"id": 1, "mode": "train", "image": g0, "class": "grass"});
    let (resp, ok, err) = serve_stdin(
        &["--model", m.to_str().unwrap(), "--allow-any-path"],
        format!("{train}\n{}\n", json!({"id": 2, "mode": "save"})).as_bytes(),
    );
    assert!(ok && resp[1]["ok"] == true, "{err} {resp:?}");
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
    assert!(
        !stale.exists(),
        "the dead process's temporary file is removed"
    );
    assert_eq!(vctx::Model::load(&m).unwrap().stats().total(), 19);

    // A full disk: the save request is answered ok:false, the final save fails the exit.
    let saved = std::fs::read(&m).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_vctx"))
        .args(["serve", "--model", m.to_str().unwrap(), "--allow-any-path"])
        .env("VCTX_TEST_FAULT", "enospc")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(format!("{train}\n{}\n", json!({"id": 2, "mode": "save"})).as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "a failed final save exits non-zero");
    assert!(
        stdout.lines().nth(1).unwrap().contains("No space left"),
        "{stdout}"
    );
    assert_eq!(
        std::fs::read(&m).unwrap(),
        saved,
        "the old model is untouched"
    );
    // train and merge too.
    let out = Command::new(env!("CARGO_BIN_EXE_vctx"))
        .args([
            "train",
            "--labels",
            common::data("textures/train").to_str().unwrap(),
            "--model",
            m.to_str().unwrap(),
        ])
        .env("VCTX_TEST_FAULT", "enospc")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert_eq!(std::fs::read(&m).unwrap(), saved);
    let temps = std::fs::read_dir(&d)
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name().to_string_lossy().contains(".tmp-") && e.file_type().unwrap().is_file()
        })
        .count();
    assert_eq!(temps, 0, "no temporary file is left behind");
    let _ = before;
}

#[test]
fn kill_9_during_saves_leaves_the_old_or_the_new_model() {
    let (d, m) = trained("fault-kill");
    let g0 = texture("test", "grass", 0);
    for round in 0..12 {
        let mut child = serve(&["--model", m.to_str().unwrap(), "--allow-any-path"]);
        let mut stdin = child.stdin.take().unwrap();
        let train = json!({"id": 1, "mode": "train", "image": g0, "class": "grass"});
        let mut lines = String::new();
        for _ in 0..40 {
            lines.push_str(&format!("{train}\n{}\n", json!({"id": 2, "mode": "save"})));
        }
        let _ = stdin.write_all(lines.as_bytes());
        std::thread::sleep(Duration::from_millis(20 + 7 * round));
        child.kill().unwrap();
        child.wait().unwrap();
        let model = vctx::Model::load(&m).unwrap_or_else(|e| panic!("round {round}: {e}"));
        assert!(model.stats().total() >= 18);
    }
    // Temporary files of the killed services are removed by the next save.
    let (_, ok, err) = serve_stdin(
        &["--model", m.to_str().unwrap(), "--allow-any-path"],
        format!(
            "{}\n{}\n",
            json!({"id": 1, "mode": "train", "image": g0, "class": "grass"}),
            json!({"id": 2, "mode": "save"})
        )
        .as_bytes(),
    );
    assert!(ok, "{err}");
    let temps: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(temps.is_empty(), "{temps:?}");
}

/// Rewrites a model file: `edit` changes the header JSON and the f64 data; lengths and the
/// FNV-1a checksum are recomputed, so only the semantic checks can refuse it.
fn craft(bytes: &[u8], edit: impl FnOnce(&mut Value, &mut Vec<f64>)) -> Vec<u8> {
    let u64_at = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().unwrap()) as usize;
    let hlen = u64_at(12);
    let mut header: Value = serde_json::from_slice(&bytes[20..20 + hlen]).unwrap();
    let dlen = u64_at(20 + hlen);
    let d0 = 28 + hlen;
    let mut data: Vec<f64> = bytes[d0..d0 + dlen]
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
        .collect();
    edit(&mut header, &mut data);
    let h = serde_json::to_vec(&header).unwrap();
    let mut out = bytes[..12].to_vec();
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    out.extend_from_slice(&((data.len() * 8) as u64).to_le_bytes());
    for v in &data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let mut f: u64 = 0xcbf2_9ce4_8422_2325;
    for b in &out {
        f ^= *b as u64;
        f = f.wrapping_mul(0x0100_0000_01b3);
    }
    out.extend_from_slice(&f.to_le_bytes());
    out
}

#[test]
fn crafted_models_are_refused_with_a_reason() {
    let (d, m) = trained("fault-models");
    let bytes = std::fs::read(&m).unwrap();
    let p = Path::new("crafted.vctx");
    assert!(
        vctx::Model::from_bytes(&craft(&bytes, |_, _| {}), p).is_ok(),
        "the crafting itself is sound"
    );
    // Per class (format 3): shift (35), sum (35), packed scatter (630), then its kept
    // vectors (35 each): class 1 starts after class 0's.
    let m0 = vctx::Model::load(&m).unwrap();
    let d35 = 2 * 35 + 35 * 36 / 2 + m0.stats().classes[0].retained.vectors.len();
    type Edit = Box<dyn FnOnce(&mut Value, &mut Vec<f64>)>;
    let cases: Vec<(Edit, &str)> = vec![
        (Box::new(|_, v| v[0] = f64::NAN), "shift value 0"),
        (
            Box::new(|h, _| h["classes"][1]["name"] = json!("brick")),
            "appears twice",
        ),
        (
            Box::new(|h, _| h["classes"][0]["name"] = json!("")),
            "name of 0 bytes",
        ),
        (
            Box::new(|h, _| h["classes"][0]["name"] = json!("x".repeat(1 << 20))),
            "bytes",
        ),
        (
            Box::new(|h, _| h["classes"][0]["name"] = json!("a\nb")),
            "control characters",
        ),
        (
            Box::new(|h, _| {
                h["classes"][0]["count"] = json!(u64::MAX);
                h["classes"][1]["count"] = json!(2);
            }),
            "overflow",
        ),
        (
            Box::new(|h, _| h["config"]["classifier"]["max_classes"] = json!(2)),
            "max_classes = 2",
        ),
        (Box::new(move |_, v| v[35 + 35] = -1e3), "negative variance"),
        (
            Box::new(move |_, v| v[d35 + 35 + 3] = f64::INFINITY),
            "not finite",
        ),
        (
            Box::new(move |_, v| v[d35 + 3] = f64::INFINITY),
            "shift value 3 is inf",
        ),
        (
            Box::new(move |_, v| v[2 * 35 + 630 + 5] = 1e300),
            "kept vector value 5 is 1e300 (finite",
        ),
        (
            Box::new(|h, _| h["classes"][0]["retained"]["kept"] = json!(7)),
            "data length does not match",
        ),
    ];
    for (edit, want) in cases {
        let e = vctx::Model::from_bytes(&craft(&bytes, edit), p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("crafted.vctx") && e.contains(want),
            "{want}: {e}"
        );
    }
    // Header lengths near 2^64 (offsets that would wrap): refused, not a panic or a wrap.
    for hlen in [
        u64::MAX,
        u64::MAX - 19,
        u64::MAX - 24,
        u64::MAX - 27,
        1 << 62,
    ] {
        let mut b = bytes.clone();
        b[12..20].copy_from_slice(&hlen.to_le_bytes());
        let e = vctx::Model::from_bytes(&b, p).unwrap_err().to_string();
        assert!(
            e.contains("crafted.vctx")
                && (e.contains("corrupt header length") || e.contains("truncated")),
            "{hlen}: {e}"
        );
    }
    // Paths stored in a model are never used: a model naming a log file creates nothing.
    let planted = d.join("planted.log");
    let with_log = craft(&bytes, |h, _| {
        h["config"]["files"]["logfile"] = json!(planted)
    });
    let mp = d.join("log.vctx");
    std::fs::write(&mp, with_log).unwrap();
    let (ok, _, err) = vctx(&[
        "cluster",
        "--model",
        mp.to_str().unwrap(),
        &texture("test", "brick", 0),
    ]);
    assert!(ok, "{err}");
    let (_, ok, err) = serve_stdin(
        &["--model", mp.to_str().unwrap(), "--allow-any-path"],
        format!(
            "{}\n",
            json!({"id":1,"mode":"classify","image":texture("test","brick",1)})
        )
        .as_bytes(),
    );
    assert!(ok, "{err}");
    assert!(!planted.exists(), "a model's [files] keys are ignored");
}

#[test]
fn train_needs_a_known_class_and_names_are_checked() {
    let (_d, m) = trained("fault-protocol");
    let g0 = texture("test", "grass", 0);
    let lines = [
        json!({"id": 1, "mode": "train", "image": g0, "class": "nosuch"}),
        json!({"id": 2, "mode": "train_new", "image": g0, "class": "bad\nname"}),
        json!({"id": 3, "mode": "stats"}),
    ];
    let input: String = lines.iter().map(|l| format!("{l}\n")).collect();
    let (resp, ok, _) = serve_stdin(
        &["--model", m.to_str().unwrap(), "--allow-any-path"],
        input.as_bytes(),
    );
    assert!(ok);
    let e = resp[0]["error"].as_str().unwrap();
    assert!(
        e.contains("nosuch") && e.contains("train_new") && e.contains("brick"),
        "{e}"
    );
    assert!(
        resp[1]["error"]
            .as_str()
            .unwrap()
            .contains("control characters"),
        "{}",
        resp[1]
    );
    assert_eq!(
        resp[2]["classes"].as_array().unwrap().len(),
        3,
        "nothing was created"
    );
}

#[test]
fn frames_in_requests_give_the_features_of_the_same_pixels_in_a_png() {
    let (d, m) = trained("frames");
    let png = texture("test", "gravel", 1);
    let img = image::open(&png).unwrap().to_luma8();
    let (w, h) = img.dimensions();
    let px = img.into_raw();
    use base64::Engine as _;
    let b64 = |b: &[u8]| base64::engine::general_purpose::STANDARD.encode(b);
    // The same pixels as rgb8 (gray in every channel: luma of (v, v, v) is v), padded rows.
    let step = 3 * w as usize + 5;
    let mut rgb = vec![0u8; step * h as usize];
    for y in 0..h as usize {
        for x in 0..w as usize {
            rgb[y * step + 3 * x..y * step + 3 * x + 3].fill(px[y * w as usize + x]);
        }
    }
    let mono16: Vec<u8> = px
        .iter()
        .flat_map(|&v| ((v as u16) * 257).to_be_bytes())
        .collect();
    let mut input = Vec::new();
    let push = |input: &mut Vec<u8>, v: Value| input.extend_from_slice(format!("{v}\n").as_bytes());
    push(
        &mut input,
        json!({"id": "file", "mode": "classify", "image": png}),
    );
    push(
        &mut input,
        json!({"id": "b64", "mode": "classify", "frame": {"width": w, "height": h, "encoding": "mono8", "data": b64(&px)}}),
    );
    push(
        &mut input,
        json!({"id": "raw", "mode": "classify", "frame": {"width": w, "height": h, "encoding": "mono8", "bytes": px.len()}}),
    );
    input.extend_from_slice(&px);
    push(
        &mut input,
        json!({"id": "rgb", "mode": "classify", "frame": {"width": w, "height": h, "encoding": "rgb8", "step": step, "data": b64(&rgb)}}),
    );
    push(
        &mut input,
        json!({"id": "bgr", "mode": "classify", "frame": {"width": w, "height": h, "encoding": "bgr8", "step": step, "bytes": rgb.len()}}),
    );
    input.extend_from_slice(&rgb);
    push(
        &mut input,
        json!({"id": "m16", "mode": "classify", "frame": {"width": w, "height": h, "encoding": "mono16", "is_bigendian": true, "data": b64(&mono16)}}),
    );
    push(
        &mut input,
        json!({"id": "short", "mode": "classify", "frame": {"width": w, "height": h, "encoding": "mono8", "data": b64(&px[..10])}}),
    );
    push(
        &mut input,
        json!({"id": "enc", "mode": "classify", "frame": {"width": w, "height": h, "encoding": "yuv422", "data": ""}}),
    );
    let (resp, ok, err) = serve_stdin(
        &["--model", m.to_str().unwrap(), "--allow-any-path"],
        &input,
    );
    assert!(ok, "{err}");
    assert_eq!(resp.len(), 8);
    let file = &resp[0];
    assert_eq!(file["ok"], true, "{file}");
    for r in &resp[1..5] {
        assert_eq!(r["ok"], true, "{r}");
        assert_eq!(r["distances"], file["distances"], "{}", r["id"]);
    }
    // mono16 of v·257: v·257 / 65535 is v / 255 up to rounding.
    for (name, want) in file["distances"].as_object().unwrap() {
        let got = resp[5]["distances"][name].as_f64().unwrap();
        let want = want.as_f64().unwrap();
        assert!((got - want).abs() <= 1e-9 * want, "{name}: {got} vs {want}");
    }
    assert!(
        resp[6]["error"].as_str().unwrap().contains("expected"),
        "{}",
        resp[6]
    );
    assert!(
        resp[7]["error"]
            .as_str()
            .unwrap()
            .contains("mono8 | mono16"),
        "{}",
        resp[7]
    );
    let _ = d;
}

/// Colour frames convert to gray exactly as the image crate converts a decoded colour file:
/// every 8-bit RGB value of a sweep, as rgb8, bgr8, rgba8 and bgra8 frames.
#[test]
fn colour_frames_convert_as_the_image_crate_does() {
    let (w, h) = (256usize, 64usize);
    let mut rgb = vec![0u8; w * h * 3];
    let mut s = 12345u64;
    for (i, v) in rgb.iter_mut().enumerate() {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        // Every value of each channel, and random combinations.
        *v = if i < 3 * 256 {
            (i / 3) as u8
        } else {
            (s >> 56) as u8
        };
    }
    let img = image::RgbImage::from_raw(w as u32, h as u32, rgb.clone()).unwrap();
    let want = image::DynamicImage::ImageRgb8(img).to_luma8().into_raw();
    let bgr: Vec<u8> = rgb.chunks(3).flat_map(|p| [p[2], p[1], p[0]]).collect();
    let rgba: Vec<u8> = rgb.chunks(3).flat_map(|p| [p[0], p[1], p[2], 7]).collect();
    let bgra: Vec<u8> = rgb
        .chunks(3)
        .flat_map(|p| [p[2], p[1], p[0], 200])
        .collect();
    use vctx::Encoding::*;
    for (enc, data, ch) in [
        (Rgb8, &rgb, 3),
        (Bgr8, &bgr, 3),
        (Rgba8, &rgba, 4),
        (Bgra8, &bgra, 4),
    ] {
        let f = vctx::Frame::color8(w, h, w * ch, enc, data).unwrap();
        let got = f.to_plane();
        for (i, (&g, &u)) in got.data.iter().zip(&want).enumerate() {
            assert_eq!(g, u as f64 / 255.0, "{enc} pixel {i}");
        }
    }
}

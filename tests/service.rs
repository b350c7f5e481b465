//! The clustering and stream commands and the recognition service, through the binary.

mod common;
use common::{tempdir, texture, vctx};
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::Command;

/// Parses CSV rows (no quoted fields in these tests) into header and rows.
fn csv(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = text.lines();
    let split = |l: &str| l.split(',').map(str::to_string).collect::<Vec<_>>();
    let header = split(lines.next().expect("header"));
    (header, lines.map(split).collect())
}

#[test]
fn cluster_command_founds_classes_and_saves_the_model() {
    let d = tempdir("cluster");
    let model = d.join("c.vctx");
    let m = model.to_str().unwrap();
    let mut images = Vec::new();
    for label in ["brick", "grass", "gravel"] {
        for n in 0..6 {
            images.push(texture("train", label, n));
        }
    }
    let mut args = vec!["cluster", "--model", m, "--extra", "2"];
    args.extend(images.iter().map(String::as_str));
    let (ok, out, err) = vctx(&args);
    assert!(ok, "{err}");
    let (header, rows) = csv(&out);
    assert_eq!(
        &header[..7],
        [
            "path",
            "class",
            "new",
            "status",
            "distance",
            "novelty",
            "threshold"
        ]
    );
    assert_eq!(rows.len(), 18);
    // The first image founds class 0 with nothing to compare; the next two are its extras.
    assert_eq!(&rows[0][1..5], ["0", "true", "founded", ""]);
    assert_eq!(&rows[1][1..4], ["0", "false", "extra"]);
    assert_eq!(&rows[2][1..4], ["0", "false", "extra"]);
    let new_rows = rows.iter().filter(|r| r[2] == "true").count();
    let classes = header.len() - 7;
    assert_eq!(new_rows, classes, "one d_ column per founded class");
    assert!(classes >= 2);
    // Every row's distance is its class's d_ cell (extras: the distance before training).
    for r in rows.iter().skip(1) {
        let k: usize = header
            .iter()
            .position(|h| *h == format!("d_{}", r[1]))
            .unwrap();
        if r[2] == "false" {
            assert_eq!(r[4], r[k], "{r:?}");
        }
    }
    // The saved model holds every image.
    let saved = vctx::Model::load(&model).unwrap();
    assert_eq!(saved.stats().total(), 18);
    assert_eq!(saved.class_names().len(), classes);
    assert!(saved.stats().classes.iter().all(|c| c.clustered));

    // Continuing with border none assigns everything to the existing classes.
    let mut args = vec![
        "cluster", "--model", m, "--border", "none", "--update", "new",
    ];
    let test: Vec<String> = (0..3).map(|n| texture("test", "brick", n)).collect();
    args.extend(test.iter().map(String::as_str));
    let (ok, out, err) = vctx(&args);
    assert!(ok, "{err}");
    assert!(csv(&out).1.iter().all(|r| r[2] == "false"));
    assert_eq!(vctx::Model::load(&model).unwrap().stats().total(), 21);

    // Bad values are errors naming the option, and the model is not touched.
    let before = std::fs::read(&model).unwrap();
    let (code, _, err) =
        common::vctx_status(&["cluster", "--model", m, "--border", "wide", &test[0]]);
    assert!(
        code == Some(2)
            && err.contains("--border")
            && err.contains("none, between, within, novelty"),
        "{err}"
    );
    let (ok, _, err) = vctx(&["cluster", "--model", m, &test[0], "/no/such.png"]);
    assert!(!ok && err.contains("/no/such.png"), "{err}");
    assert_eq!(std::fs::read(&model).unwrap(), before);
}

/// SPEC §6 written out again, independently of the library.
fn stable_column(rows: &[Vec<f64>], beta: f64) -> Vec<usize> {
    let mut f: Vec<f64> = Vec::new();
    rows.iter()
        .map(|d| {
            if f.is_empty() {
                f = d.clone();
            } else {
                for (a, b) in f.iter_mut().zip(d) {
                    *a += beta * (b - *a);
                }
            }
            (0..f.len())
                .min_by(|&i, &j| f[i].partial_cmp(&f[j]).unwrap())
                .unwrap()
        })
        .collect()
}

#[test]
fn classify_stream_adds_a_stable_class() {
    let d = tempdir("stream");
    let model = d.join("m.vctx");
    common::train_textures(&model);
    let m = model.to_str().unwrap();
    // brick x4, one grass frame, brick x2, then grass for good.
    let mut frames = Vec::new();
    for n in [0, 1, 2, 0] {
        frames.push(texture("test", "brick", n));
    }
    frames.push(texture("test", "grass", 0));
    frames.push(texture("test", "brick", 1));
    frames.push(texture("test", "brick", 2));
    for n in [0, 1, 2, 0, 1, 2, 0, 1] {
        frames.push(texture("test", "grass", n));
    }
    let mut args = vec!["classify", "--model", m, "--stream", "--beta", "0.25"];
    args.extend(frames.iter().map(String::as_str));
    let (ok, out, err) = vctx(&args);
    assert!(ok, "{err}");
    let (header, rows) = csv(&out);
    assert_eq!(
        &header[..5],
        ["path", "class", "distance", "posterior", "stable_class"]
    );
    let names: Vec<String> = header[5..].iter().map(|h| h[2..].to_string()).collect();
    let dist: Vec<Vec<f64>> = rows
        .iter()
        .map(|r| r[5..].iter().map(|v| v.parse().unwrap()).collect())
        .collect();
    let want = stable_column(&dist, 0.25);
    for (i, (r, k)) in rows.iter().zip(&want).enumerate() {
        assert_eq!(r[4], names[*k], "row {i}");
    }
    // The outlier frame is classified grass but the stable class stays brick; the stream ends
    // on grass.
    assert_eq!(
        (rows[4][1].as_str(), rows[4][4].as_str()),
        ("grass", "brick")
    );
    assert_eq!(rows.last().unwrap()[4], "grass");
    let (ok, _, err) = vctx(&["classify", "--model", m, "--beta", "0.5", &frames[0]]);
    assert!(!ok && err.contains("--stream"), "{err}");
    let (ok, _, err) = vctx(&[
        "classify", "--model", m, "--stream", "--beta", "2", &frames[0],
    ]);
    assert!(!ok && err.contains("0 < beta <= 1"), "{err}");
}

use common::spawn_serve;

#[test]
fn serve_answers_every_request_and_keeps_going() {
    let d = tempdir("serve");
    let model = d.join("m.vctx");
    common::train_textures(&model);
    let cfg = d.join("serve.toml");
    let (log, dists, feats) = (d.join("decisions.log"), d.join("d.log"), d.join("f.log"));
    std::fs::write(
        &cfg,
        format!(
            "[files]\nlogfile = {:?}\nsave_distances = {:?}\nsave_features = {:?}\n",
            log, dists, feats
        ),
    )
    .unwrap();
    // Paths relative to the service's root.
    let root = common::data("textures").display().to_string();
    let (b0, b1) = (
        "test/brick/00.png".to_string(),
        "test/brick/01.png".to_string(),
    );
    let (g0, v0) = ("test/grass/00.png", "test/gravel/00.png");
    let requests = [
        json!({"id": 1, "mode": "classify", "image": b0}).to_string(),
        r#"{"id": 2, "mode": "classify", "image": "#.to_string(),
        json!({"id": 3, "mode": "classify", "image": "test/no/such.png"}).to_string(),
        json!({"id": 4, "mode": "fly", "image": b0}).to_string(),
        json!({"id": 5, "mode": "stats"}).to_string(),
        json!({"id": 6, "mode": "train", "image": g0, "class": "grass"}).to_string(),
        json!({"id": 7, "mode": "train_new", "image": v0}).to_string(),
        json!({"id": "eight", "mode": "cluster", "image": b1}).to_string(),
        json!({"id": 9, "mode": "classify", "image": b1}).to_string(),
        json!({"id": 10, "mode": "save"}).to_string(),
        json!({"id": 11, "mode": "classify"}).to_string(),
        json!({"id": 12, "mode": "train", "image": g0}).to_string(),
    ];
    let mut child = spawn_serve(&[
        "--model",
        model.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--root",
        &root,
    ]);
    {
        let mut stdin = child.stdin.take().unwrap();
        for r in &requests {
            writeln!(stdin, "{r}").unwrap();
        }
    } // EOF
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    let resp: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("each response is one JSON line"))
        .collect();
    assert_eq!(resp.len(), requests.len(), "{stderr}");
    let ids: Vec<Value> = resp.iter().map(|r| r["id"].clone()).collect();
    assert_eq!(ids[0], json!(1));
    assert_eq!(ids[1], Value::Null, "a malformed line has no id to echo");
    assert_eq!(ids[7], json!("eight"));
    let ok: Vec<bool> = resp.iter().map(|r| r["ok"].as_bool().unwrap()).collect();
    assert_eq!(
        ok,
        [true, false, false, false, true, true, true, true, true, true, false, false]
    );
    // Every class's posterior (summing to 1), the best one the answer's class and posterior.
    let post = resp[0]["posteriors"].as_object().unwrap();
    assert_eq!(post.len(), resp[0]["distances"].as_object().unwrap().len());
    let sum: f64 = post.values().map(|v| v.as_f64().unwrap()).sum();
    assert!((sum - 1.0).abs() < 1e-12, "{}", resp[0]);
    assert_eq!(
        post[resp[0]["class"].as_str().unwrap()],
        resp[0]["posterior"]
    );
    let err = |i: usize| resp[i]["error"].as_str().unwrap().to_string();
    assert!(err(1).contains("malformed"), "{}", err(1));
    assert!(err(2).contains("test/no/such.png"), "{}", err(2));
    assert!(
        err(3).contains("fly") && err(3).contains("classify | cluster"),
        "{}",
        err(3)
    );
    assert!(err(10).contains("image"), "{}", err(10));
    assert!(err(11).contains("class"), "{}", err(11));
    // classify: class, distances by name, stable class.
    assert_eq!(resp[0]["class"], "brick");
    assert_eq!(resp[0]["stable_class"], "brick");
    assert_eq!(resp[0]["distances"].as_object().unwrap().len(), 3);
    // stats before training; train adds a sample; train_new founds class "3".
    assert_eq!(resp[4]["samples"], 18);
    assert_eq!(resp[4]["classes"].as_array().unwrap().len(), 3);
    assert_eq!(
        (resp[5]["class"].clone(), resp[5]["samples"].clone()),
        (json!("grass"), json!(7))
    );
    assert_eq!(
        (resp[6]["class"].clone(), resp[6]["new"].clone()),
        (json!("3"), json!(true))
    );
    assert!(resp[7]["new"].is_boolean() && resp[7]["distances"].is_object());
    assert_eq!(resp[9]["saved"], model.display().to_string());
    // The saved model classifies as the service did just before saving.
    let b1_path = texture("test", "brick", 1);
    let (okc, csv_out, e) = vctx(&["classify", "--model", model.to_str().unwrap(), &b1_path]);
    assert!(okc, "{e}");
    let (header, rows) = csv(&csv_out);
    for (h, v) in header[4..].iter().zip(&rows[0][4..]) {
        let name = &h[2..];
        let served = resp[8]["distances"][name].as_f64().unwrap();
        assert_eq!(served, v.parse::<f64>().unwrap(), "distance to {name}");
    }
    assert_eq!(rows[0][1], resp[8]["class"].as_str().unwrap());
    // Nothing changed after the save: not saved again at EOF.
    assert!(stderr.contains("not saved"), "{stderr}");
    // Legacy logs: one decision per classify/cluster/train, distances and features per frame.
    let lines = |p: &Path| std::fs::read_to_string(p).unwrap().lines().count();
    assert_eq!(lines(&log), 5);
    assert_eq!(lines(&dists), 3);
    assert_eq!(lines(&feats), 5);
    let first = std::fs::read_to_string(&log).unwrap();
    let f: Vec<&str> = first.lines().next().unwrap().split(',').collect();
    assert_eq!(
        (f[1], f[2], f[3], f[4]),
        ("classify", b0.as_str(), "brick", "false")
    );
    // A stats request reports the root and the limits.
    assert_eq!(
        resp[4]["root"],
        json!(std::fs::canonicalize(&root).unwrap().display().to_string())
    );
    assert_eq!(resp[4]["limits"]["max_pixels"], json!(4096 * 4096));
    assert_eq!(resp[4]["precision"], json!("f64"));
}

#[test]
fn serve_saves_on_sigterm_and_answers_over_tcp() {
    let d = tempdir("serve-signal");
    let model = d.join("m.vctx");
    common::train_textures(&model);
    let g0 = texture("test", "grass", 0);
    let mut child = spawn_serve(&["--model", model.to_str().unwrap(), "--allow-any-path"]);
    let mut stdin = child.stdin.take().unwrap();
    let mut stdout = BufReader::new(child.stdout.take().unwrap());
    writeln!(
        stdin,
        "{}",
        json!({"id": 1, "mode": "train", "image": g0, "class": "grass"})
    )
    .unwrap();
    let mut line = String::new();
    stdout.read_line(&mut line).unwrap();
    let r: Value = serde_json::from_str(&line).unwrap();
    assert_eq!(r["ok"], true, "{line}");
    let st = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    assert!(child.wait().unwrap().success());
    assert_eq!(vctx::Model::load(&model).unwrap().stats().total(), 19);

    // TCP: the port is printed on stderr.
    let mut child = spawn_serve(&[
        "--model",
        model.to_str().unwrap(),
        "--listen",
        "127.0.0.1:0",
    ]);
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    while !line.contains("listening on") {
        line.clear();
        assert!(stderr.read_line(&mut line).unwrap() > 0, "serve ended");
    }
    let addr = line.trim().rsplit(' ').next().unwrap().to_string();
    let conn = std::net::TcpStream::connect(&addr).unwrap();
    let mut w = conn.try_clone().unwrap();
    writeln!(w, "{}", json!({"id": 1, "mode": "stats"})).unwrap();
    writeln!(w, "not json").unwrap();
    let mut r = BufReader::new(conn);
    let (mut a, mut b) = (String::new(), String::new());
    r.read_line(&mut a).unwrap();
    r.read_line(&mut b).unwrap();
    let a: Value = serde_json::from_str(&a).unwrap();
    let b: Value = serde_json::from_str(&b).unwrap();
    assert_eq!(
        (a["samples"].clone(), b["ok"].clone()),
        (json!(19), json!(false))
    );
    Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(child.wait().unwrap().success());
}

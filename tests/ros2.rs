//! `vctx ros2` against an independent DDS (issue 33): inside a network namespace of the test's
//! own making (`unshare --net`, loopback up, multicast routed to it: no packet leaves the
//! machine), Eclipse Cyclone DDS (`tests/ros2_peer.py`, the `cyclonedds` wheel) publishes real
//! frames (bundled CC0 photos, mono8 and rgb8) as sensor_msgs/msg/Image; the node answers, and
//! every vision_msgs/msg/Classification is checked against `vctx classify` of the same pixels,
//! its header stamp against the frame's; then a train_new request and a frame of the new class.
//!
//! Skipped with a message where `unshare --net` is not permitted or no Python with cyclonedds
//! and OpenCV is found (`VCTX_PYTHON`, default python3); `VCTX_REQUIRE_ROS2=1` (CI) makes a
//! missing peer a failure.
#![cfg(feature = "ros2")]

mod common;

use common::tempdir;
use serde_json::Value;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_vctx");

fn skip(why: &str) {
    assert!(
        std::env::var_os("VCTX_REQUIRE_ROS2").is_none(),
        "VCTX_REQUIRE_ROS2 is set, but {why}"
    );
    eprintln!("ros2 test skipped: {why}");
}

/// `vctx classify` of one image: (class, posterior).
fn classify(model: &std::path::Path, image: &str) -> (String, f64) {
    let (_, rows) = vctx_csv(&["classify", "--model", model.to_str().unwrap(), image]);
    (rows[0][1].clone(), rows[0][3].parse().unwrap())
}

/// The peer's output: one JSON line per answer, `n` of them.
fn parse_answers(stdout: &str, n: usize) -> Vec<Value> {
    let v: Vec<Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(v.len(), n, "{stdout}");
    v
}

/// The Python with the independent peer, or None (skipped, with the reason) where the test
/// cannot run here.
fn peer() -> Option<String> {
    if !Command::new("unshare")
        .args(["--net", "true"])
        .status()
        .is_ok_and(|s| s.success())
    {
        skip("unshare --net is not permitted here (it needs root or user namespaces)");
        return None;
    }
    let python = std::env::var("VCTX_PYTHON").unwrap_or_else(|_| "python3".into());
    if !Command::new(&python)
        .args(["-c", "import cyclonedds, cv2"])
        .status()
        .is_ok_and(|s| s.success())
    {
        skip(&format!(
            "{python} has no cyclonedds and cv2 (pip install cyclonedds opencv-python-headless)"
        ));
        return None;
    }
    Some(python)
}

/// A model trained in `d` on the bundled labelled images (`labels`: a folder of class folders
/// or a manifest).
fn trained(d: &std::path::Path, labels: &str) -> std::path::PathBuf {
    let model = d.join("m.vctx");
    let out = Command::new(BIN)
        .args(["train", "--labels", labels, "--model"])
        .arg(&model)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    model
}

/// Runs the node (`vctx ros2 --model model node_args...`) and the peer sending `frames` in a
/// network namespace of its own; the node is stopped with SIGINT at the end. Returns the
/// peer's output (one JSON line per answer) and the node's stderr.
fn in_namespace(
    python: &str,
    d: &std::path::Path,
    model: &std::path::Path,
    node_args: &[&str],
    frames: &Value,
) -> (String, String) {
    let list = d.join("frames.json");
    std::fs::write(&list, frames.to_string()).unwrap();
    let err = d.join("node.err");
    // The namespace: loopback up with multicast (DDS discovery), nothing else.
    let script = format!(
        r#"set -e
ip link set lo up
ip link set lo multicast on
ip route add 224.0.0.0/4 dev lo
export CYCLONEDDS_URI='<CycloneDDS><Domain><General><Interfaces><NetworkInterface name="lo" multicast="true"/></Interfaces><AllowMulticast>true</AllowMulticast></General></Domain></CycloneDDS>'
"{bin}" ros2 --model "{model}" {args} --namespace /test --node-name ctx --image-topic /cam/image_raw >/dev/null 2>"{err}" &
node=$!
timeout 120 "{python}" tests/ros2_peer.py --node /test/ctx --topic cam/image_raw "{list}" || {{ kill $node; exit 3; }}
kill -INT $node
wait $node
"#,
        bin = BIN,
        model = model.display(),
        err = err.display(),
        list = list.display(),
        args = node_args.join(" "),
    );
    let out = Command::new("timeout")
        .args(["200", "unshare", "--net", "--", "bash", "-c", &script])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let node_err = std::fs::read_to_string(&err).unwrap_or_default();
    assert!(
        out.status.success(),
        "{stdout}\n{}\nnode: {node_err}",
        String::from_utf8_lossy(&out.stderr)
    );
    (stdout, node_err)
}

#[test]
fn the_node_answers_an_independent_dds_peer_as_classify_does() {
    let Some(python) = peer() else { return };
    let d = tempdir("ros2");
    let model = trained(&d, "tests/data/eval/same/train");
    let before = d.join("before.vctx");
    std::fs::copy(&model, &before).unwrap();
    let frames = serde_json::json!([
        {"path": "tests/data/eval/same/test/brick/00.png", "encoding": "mono8"},
        {"path": "tests/data/eval/same/test/grass/03.png", "encoding": "mono8"},
        {"path": "tests/data/eval/same/test/rocket/05.png", "encoding": "mono8"},
        {"path": "data/chelsea.png", "encoding": "rgb8"},
        {"path": "data/coffee.png", "encoding": "rgb8"},
        {"train_new": "portrait", "path": "data/astronaut.png", "encoding": "rgb8"},
    ]);
    let (stdout, node_err) = in_namespace(&python, &d, &model, &[], &frames);
    let answers = parse_answers(&stdout, 8);
    for (k, a) in answers.iter().enumerate() {
        if let Some(c) = a.get("control") {
            // The train_new request, answered on ~/answers.
            assert_eq!(c["ok"], true, "{c}");
            assert_eq!((&c["class"], &c["new"]), (&"portrait".into(), &true.into()));
            continue;
        }
        let path = a["path"].as_str().unwrap();
        let results = a["results"].as_array().unwrap_or_else(|| panic!("{a}"));
        let j = &a["json"];
        // The image's header, echoed: stamp and frame id.
        assert_eq!(a["frame_id"], "camera");
        assert_eq!(j["stamp"]["sec"], a["stamp"][0]);
        assert_eq!(j["stamp"]["nanosec"], a["stamp"][1]);
        let scores: Vec<f64> = results.iter().map(|r| r[1].as_f64().unwrap()).collect();
        assert!(scores.windows(2).all(|w| w[0] >= w[1]), "best first: {a}");
        assert!((scores.iter().sum::<f64>() - 1.0).abs() < 1e-9, "{a}");
        let best = (results[0][0].as_str().unwrap(), scores[0]);
        assert_eq!(j["class"], best.0);
        if k == answers.len() - 1 {
            // After train_new: the same frame is of the new class.
            assert_eq!(best.0, "portrait", "{a}");
            assert_eq!(results.len(), 9);
            continue;
        }
        // The same pixels through `vctx classify` (the model as it was before training).
        let (class, posterior) = classify(&before, path);
        assert_eq!(best.0, class, "{path}");
        assert!(
            (best.1 - posterior).abs() <= 1e-12,
            "{path}: {} vs {posterior}",
            best.1
        );
        assert_eq!(results.len(), 8);
    }
    // SIGINT: the model, changed by train_new, saved.
    assert!(node_err.contains("saved"), "{node_err}");
    // Every frame answered, none dropped (discovery may have taken a resent first frame too).
    let counts: Vec<u64> = node_err
        .lines()
        .find(|l| l.contains("frames received"))
        .and_then(|l| l.split_once("ros2: "))
        .unwrap_or_else(|| panic!("{node_err}"))
        .1
        .split(|c: char| !c.is_ascii_digit())
        .filter_map(|t| t.parse().ok())
        .collect();
    assert!(
        counts.len() == 3 && counts[0] >= 7 && counts[1] == counts[0] && counts[2] == 0,
        "{node_err}"
    );
    let out = Command::new(BIN)
        .args([
            "classify",
            "--model",
            model.to_str().unwrap(),
            "data/astronaut.png",
        ])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stdout).contains("portrait"));
}

/// `vctx <args>`'s CSV output: header and rows.
fn vctx_csv(args: &[&str]) -> (Vec<String>, Vec<Vec<String>>) {
    let out = Command::new(BIN).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let mut lines = text
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>());
    let header = lines.next().unwrap();
    (header, lines.collect())
}

fn column(header: &[String], name: &str) -> usize {
    header.iter().position(|h| h == name).unwrap()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

/// The node's modes are the service's: `--reject` answers as `vctx classify --reject` does
/// (unknown first, score 1, for a frame the novelty test rejects), and `--mode cluster` decides
/// a frame sequence as `vctx cluster` decides the same images, training the saved model alike.
#[test]
fn the_node_rejects_and_clusters_as_the_command_line_does() {
    let Some(python) = peer() else { return };
    let d = tempdir("ros2-modes");
    // Three texture classes: the photos are unseen.
    let mut manifest = String::from("path,label\n");
    for class in ["brick", "grass", "gravel"] {
        let dir = format!("tests/data/eval/same/train/{class}");
        let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().collect();
        files.sort_by_key(|f| f.file_name());
        for f in files {
            let path = std::fs::canonicalize(f.path()).unwrap();
            manifest.push_str(&format!("{},{class}\n", path.display()));
        }
    }
    std::fs::write(d.join("textures.csv"), manifest).unwrap();
    let model = trained(&d, d.join("textures.csv").to_str().unwrap());
    let m = model.to_str().unwrap();
    let frames = serde_json::json!([
        {"path": "tests/data/eval/same/test/brick/00.png", "encoding": "mono8"},
        {"path": "data/astronaut.png", "encoding": "rgb8"},
        {"path": "tests/data/eval/same/test/rocket/05.png", "encoding": "mono8"},
        {"path": "data/astronaut.png", "encoding": "rgb8"},
        {"path": "data/coffee.png", "encoding": "rgb8"},
        {"path": "data/chelsea.png", "encoding": "rgb8"},
    ]);
    let paths: Vec<&str> = frames
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["path"].as_str().unwrap())
        .collect();

    // --reject, against `vctx classify --reject` of the same images.
    let (stdout, _) = in_namespace(&python, &d, &model, &["--reject"], &frames);
    let answers = parse_answers(&stdout, paths.len());
    let mut args = vec!["classify", "--model", m, "--reject"];
    args.extend(&paths);
    let (header, rows) = vctx_csv(&args);
    let (class, novelty) = (column(&header, "class"), column(&header, "novelty"));
    let mut unknown = 0;
    for (a, r) in answers.iter().zip(&rows) {
        let (j, results) = (&a["json"], a["results"].as_array().unwrap());
        assert_eq!(j["class"], r[class].as_str(), "{a}");
        assert!(
            close(j["novelty"].as_f64().unwrap(), r[novelty].parse().unwrap()),
            "{a}"
        );
        assert_eq!(j["novel"], r[class] == "unknown", "{a}");
        // The Classification: the test's verdict first, then every posterior, best first.
        assert_eq!(results[0][0], r[class].as_str(), "{a}");
        if r[class] == "unknown" {
            unknown += 1;
            assert_eq!(results[0][1], 1.0);
            let rest: f64 = results[1..].iter().map(|h| h[1].as_f64().unwrap()).sum();
            assert!((rest - 1.0).abs() < 1e-9, "{a}");
        }
    }
    // The textures' frames are known, the photos are not (the test must see both).
    assert!(unknown > 0 && unknown < paths.len(), "{stdout}");

    // --mode cluster with the novelty border, against `vctx cluster` of the same images into
    // a copy of the model. The node answers a frame of an open run at once (pending); the
    // answer that resolves the run says how its frames were decided.
    let copy = d.join("copy.vctx");
    std::fs::copy(&model, &copy).unwrap();
    let cfg = d.join("cluster.toml");
    std::fs::write(&cfg, "[cluster]\nborder = \"novelty\"\n").unwrap();
    let c = cfg.to_str().unwrap();
    let (stdout, node_err) = in_namespace(
        &python,
        &d,
        &model,
        &["--mode", "cluster", "--config", c],
        &frames,
    );
    let answers = parse_answers(&stdout, paths.len());
    let mut args = vec!["cluster", "--model", copy.to_str().unwrap(), "--config", c];
    args.extend(&paths);
    let (header, rows) = vctx_csv(&args);
    let [class, new, status, distance] =
        ["class", "new", "status", "distance"].map(|n| column(&header, n));
    // Each frame's final (class, status): its answer, or the later answer that resolved it.
    let mut last: Vec<(Value, Value)> = Vec::new();
    for a in &answers {
        let j = &a["json"];
        last.push((j["class"].clone(), j["status"].clone()));
        for r in j["resolved"].as_array().into_iter().flatten() {
            let i = r["id"].as_u64().unwrap() as usize - 1;
            last[i] = (r["class"].clone(), r["status"].clone());
        }
    }
    let mut founded = 0;
    for ((a, r), (c, st)) in answers.iter().zip(&rows).zip(&last) {
        let j = &a["json"];
        assert_eq!(
            (c.as_str(), st.as_str()),
            (Some(r[class].as_str()), Some(r[status].as_str())),
            "{a}"
        );
        if !r[distance].is_empty() {
            assert!(
                close(
                    j["distance"].as_f64().unwrap(),
                    r[distance].parse().unwrap()
                ),
                "{a}"
            );
        }
        match j["status"].as_str() {
            // No class yet for a pending frame.
            Some("pending") => assert_eq!(a["results"], serde_json::json!([]), "{a}"),
            // The Classification names the class the frame was assigned to.
            _ => assert_eq!(a["results"], serde_json::json!([[r[class], 1.0]]), "{a}"),
        }
        founded += usize::from(r[new] == "true");
    }
    assert!(founded > 0, "the photos found classes: {stdout}");
    // Saved on SIGINT, trained as the command line trained its copy.
    assert!(node_err.contains("saved"), "{node_err}");
    let (node, cli) = (
        vctx::Model::load(&model).unwrap(),
        vctx::Model::load(&copy).unwrap(),
    );
    assert_eq!(node.class_names(), cli.class_names());
    assert_eq!(node.stats().total(), cli.stats().total());
}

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
    let out = Command::new(BIN)
        .args(["classify", "--model", model.to_str().unwrap(), image])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let row: Vec<&str> = text.lines().nth(1).unwrap().split(',').collect();
    (row[1].to_string(), row[3].parse().unwrap())
}

#[test]
fn the_node_answers_an_independent_dds_peer_as_classify_does() {
    if !Command::new("unshare")
        .args(["--net", "true"])
        .status()
        .is_ok_and(|s| s.success())
    {
        return skip("unshare --net is not permitted here (it needs root or user namespaces)");
    }
    let python = std::env::var("VCTX_PYTHON").unwrap_or_else(|_| "python3".into());
    if !Command::new(&python)
        .args(["-c", "import cyclonedds, cv2"])
        .status()
        .is_ok_and(|s| s.success())
    {
        return skip(&format!(
            "{python} has no cyclonedds and cv2 (pip install cyclonedds opencv-python-headless)"
        ));
    }
    let d = tempdir("ros2");
    let model = d.join("m.vctx");
    let out = Command::new(BIN)
        .args(["train", "--labels", "tests/data/eval/same/train", "--model"])
        .arg(&model)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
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
"{bin}" ros2 --model "{model}" --namespace /test --node-name ctx --image-topic /cam/image_raw >/dev/null 2>"{err}" &
node=$!
timeout 120 "{python}" tests/ros2_peer.py --node /test/ctx --topic cam/image_raw "{list}" || {{ kill $node; exit 3; }}
kill -INT $node
wait $node
"#,
        bin = BIN,
        model = model.display(),
        err = err.display(),
        list = list.display(),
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
    let answers: Vec<Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(answers.len(), 8, "{stdout}");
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

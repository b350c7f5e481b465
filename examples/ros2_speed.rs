//! The ROS 2 node's end-to-end speed with a native publisher (issue 33): a camera driver
//! (`usb_cam`, `v4l2_camera`) is C++, so the Python peer of `tests/ros2.rs`, whose DDS
//! serialiser is slow, is no measure of what a robot sees. This publishes a 640x480 `mono8`
//! frame (the bench's synthetic frame) as `sensor_msgs/msg/Image` through ros2-client
//! (RustDDS) and waits for the node's `vision_msgs/msg/Classification` of the same stamp:
//!
//! - closed loop: the next frame as soon as the answer is back (latency and rate);
//! - 30 Hz: a camera's rate (latency);
//! - pipelined: two frames in flight, the next published as each answer comes back (the node
//!   always has a frame waiting: its sustained rate without overrunning the transport);
//! - flood: frames back to back for a second (the node drops what it cannot keep up with).
//!
//! `--rounds closed,30hz,pipelined,flood` picks rounds, `--frames N` sizes them.
//!
//! Run beside a node, e.g. in a network namespace of one's own (as root):
//!
//!     cargo build --release --features ros2 --examples
//!     unshare --net bash -c 'ip link set lo up; ip link set lo multicast on; \
//!       ip route add 224.0.0.0/4 dev lo; \
//!       target/release/vctx ros2 --create --model /tmp/m.vctx --namespace /test --node-name ctx \
//!         --image-topic /cam/image_raw & sleep 1; \
//!       target/release/examples/ros2_speed --node /test/ctx --topic /cam/image_raw; kill -INT %1'
//!
//! (`--create` with an empty model answers every frame with a distance-less class, which is
//! enough for timing; pass a trained model to time real classifications.)
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{Context, MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use std::time::{Duration, Instant};
use vctx::ros2::msgs::{Classification, Header, Image, Time};

/// The rounds, in the order they run (`--rounds` picks some).
const ROUNDS: [&str; 4] = ["closed", "30hz", "pipelined", "flood"];

fn arg(name: &str, default: &str) -> String {
    let a: Vec<String> = std::env::args().collect();
    a.iter()
        .position(|x| x == name)
        .and_then(|i| a.get(i + 1).cloned())
        .unwrap_or_else(|| default.to_string())
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(((v.len() as f64 * q) as usize).min(v.len().saturating_sub(1)))
        .copied()
        .unwrap_or(f64::NAN)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let node_name = arg("--node", "/vctx");
    let topic = arg("--topic", "/camera/image_raw");
    let frames: usize = arg("--frames", "300").parse()?;
    // Which rounds, of ROUNDS (all by default).
    let rounds = arg("--rounds", &ROUNDS.join(","));
    let rounds: Vec<&str> = rounds.split(',').collect();
    if let Some(r) = rounds.iter().find(|r| !ROUNDS.contains(r)) {
        return Err(format!("--rounds: unknown round `{r}` ({})", ROUNDS.join(", ")).into());
    }
    let context = Context::new()?;
    let mut node = context.new_node(
        NodeName::new("/", "vctx_speed")?,
        NodeOptions::new().enable_rosout(false),
    )?;
    let sensor = QosProfile::publisher_default()
        .reliability_best_effort()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 5 });
    let reliable = QosProfile::subscription_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 100 });
    let image_topic = node.create_topic(
        &Name::parse(&topic)?,
        MessageTypeName::new("sensor_msgs", "Image"),
        &sensor,
    )?;
    let images = node.create_publisher::<Image>(&image_topic, Some(sensor.clone()))?;
    let answer_topic = node.create_topic(
        &Name::parse(&format!("{}/context", node_name.trim_end_matches('/')))?,
        MessageTypeName::new("vision_msgs", "Classification"),
        &reliable,
    )?;
    let mut answers =
        node.create_subscription::<Classification>(&answer_topic, Some(reliable.clone()))?;
    let mut poll = Poll::new()?;
    poll.registry()
        .register(&mut answers, Token(0), Interest::READABLE)?;
    let mut events = Events::with_capacity(4);

    let plane = vctx::app::bench::synthetic_frame(640, 480, 0);
    let pixels: Vec<u8> = plane
        .data
        .iter()
        .map(|&v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
        .collect();
    let mut msg = Image {
        header: Header {
            stamp: Time::default(),
            frame_id: "camera".into(),
        },
        height: 480,
        width: 640,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: 640,
        data: pixels,
    };
    // Answers by stamp second.
    let mut wait = |sec: i32, timeout: Duration, poll: &mut Poll| -> Option<Instant> {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            while let Ok(Some((c, _))) = answers.take() {
                if c.header.stamp.sec == sec {
                    return Some(Instant::now());
                }
            }
            let _ = poll.poll(&mut events, Some(Duration::from_millis(5)));
        }
        None
    };
    // Discovery: resend the first frame until it is answered.
    let t0 = Instant::now();
    loop {
        msg.header.stamp.sec = 1;
        images.publish(msg.clone())?;
        if wait(1, Duration::from_millis(500), &mut poll).is_some() {
            break;
        }
        if t0.elapsed() > Duration::from_secs(20) {
            return Err("no answer from the node in 20 s".into());
        }
    }
    for (round, (key, label, period)) in [
        ("closed", "closed loop", 0.0),
        ("30hz", "30 Hz", 1.0 / 30.0),
    ]
    .into_iter()
    .enumerate()
    {
        if !rounds.contains(&key) {
            continue;
        }
        let (mut lat, start) = (Vec::new(), Instant::now());
        for k in 0..frames {
            // Stamps of their own per round: a late answer is never taken for another frame's.
            let sec = 10_000 * (round as i32 + 1) + k as i32;
            msg.header.stamp.sec = sec;
            let t = Instant::now();
            images.publish(msg.clone())?;
            if let Some(at) = wait(sec, Duration::from_secs(2), &mut poll) {
                lat.push((at - t).as_secs_f64() * 1e3);
            }
            let left = period - t.elapsed().as_secs_f64();
            if left > 0.0 {
                std::thread::sleep(Duration::from_secs_f64(left));
            }
        }
        let rate = lat.len() as f64 / start.elapsed().as_secs_f64();
        let n = lat.len();
        println!(
            "{label}: {n} of {frames} answered, {rate:.0} frames/s, latency p50 {:.2} ms, p99 {:.2} ms",
            quantile(&mut lat, 0.5),
            quantile(&mut lat, 0.99)
        );
    }
    // Pipelined: two frames in flight (the next published as each answer comes back), so the
    // node's worker always has the next frame waiting while it classifies one: the sustained
    // rate without overrunning the transport. The node answers in order and, when two frames
    // wait, only the newer: a frame older than an answered one was dropped (no waiting for
    // it); one unanswered for 100 ms (30 frames' time) with nothing newer back counts as lost.
    if rounds.contains(&"pipelined") {
        let (mut lat, mut dropped, mut lost, start) = (Vec::new(), 0, 0, Instant::now());
        let mut sent_at = std::collections::VecDeque::new();
        let mut next = 0;
        while !sent_at.is_empty() || next < frames {
            while sent_at.len() < 2 && next < frames {
                msg.header.stamp.sec = 50_000 + next as i32;
                sent_at.push_back((msg.header.stamp.sec, Instant::now()));
                images.publish(msg.clone())?;
                next += 1;
            }
            let mut progressed = false;
            while let Ok(Some((c, _))) = answers.take() {
                let (sec, at) = (c.header.stamp.sec, Instant::now());
                while let Some(&(k, t)) = sent_at.front() {
                    if k > sec {
                        break;
                    }
                    sent_at.pop_front();
                    progressed = true;
                    if k == sec {
                        lat.push((at - t).as_secs_f64() * 1e3);
                    } else {
                        dropped += 1;
                    }
                }
            }
            if let Some(&(_, t)) = sent_at.front() {
                if t.elapsed() > Duration::from_millis(100) {
                    sent_at.pop_front();
                    lost += 1;
                } else if !progressed {
                    let _ = poll.poll(&mut events, Some(Duration::from_millis(1)));
                }
            }
        }
        let rate = lat.len() as f64 / start.elapsed().as_secs_f64();
        println!(
            "pipelined (2 in flight): {} of {frames} answered ({dropped} dropped by the node, {lost} lost), {rate:.0} frames/s, latency p50 {:.2} ms, p99 {:.2} ms",
            lat.len(),
            quantile(&mut lat, 0.5),
            quantile(&mut lat, 0.99)
        );
    }
    if rounds.contains(&"flood") {
        // Flood: back to back for about a second, answers counted as they come.
        let (start, mut sent, mut got, mut last) = (Instant::now(), 0, 0, Instant::now());
        // The flood's answers so far: counted, and the time of the last.
        let drain = |got: &mut u32, last: &mut Instant| {
            while let Ok(Some((c, _))) = answers.take() {
                if c.header.stamp.sec >= 100_000 {
                    *got += 1;
                    *last = Instant::now();
                }
            }
        };
        while start.elapsed() < Duration::from_secs(1) {
            msg.header.stamp.sec = 100_000 + sent;
            images.publish(msg.clone())?;
            sent += 1;
            drain(&mut got, &mut last);
        }
        let offered = sent as f64 / start.elapsed().as_secs_f64();
        let end = Instant::now() + Duration::from_millis(500);
        while Instant::now() < end {
            drain(&mut got, &mut last);
            let _ = poll.poll(&mut events, Some(Duration::from_millis(5)));
        }
        println!(
            "flood: {offered:.0} frames/s offered, {got} answered at {:.0} frames/s",
            got as f64 / (last - start).as_secs_f64()
        );
    }
    drop(node);
    Ok(())
}

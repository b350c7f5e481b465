//! `vctx ros2`: the recognition service as a ROS 2 node, in pure Rust (`ros2-client` on
//! RustDDS: no ROS installation needed). Feature `ros2`.
//!
//! The node subscribes to a camera's `sensor_msgs/msg/Image` topic and answers every frame it
//! keeps up with through the service's own code path ([`crate::service::Service::handle`]:
//! the same classification, novelty test, clustering and stabilisation as `vctx serve`):
//!
//! | topic (under the node: `<namespace>/<node_name>/...`) | type | |
//! |---|---|---|
//! | `context` | `vision_msgs/msg/Classification` | the frame's header; every class's posterior, best first |
//! | `context_json` | `std_msgs/msg/String` | the service's whole JSON answer, plus `stamp`, `received`, `dropped`, `node_ms` (DDS to answer) |
//! | `train` (in) | `std_msgs/msg/String` | train the last frame as that class |
//! | `train_new` (in) | `std_msgs/msg/String` | the last frame founds a new class (named by `data`, or the next free id when empty) |
//! | `save` (in) | `std_msgs/msg/Empty` | save the model |
//! | `stats` (in) | `std_msgs/msg/Empty` | ask for the model's statistics |
//! | `answers` | `std_msgs/msg/String` | the JSON answer to each request on the four topics above |
//!
//! Frames the node cannot keep up with are dropped, never queued: a receiving thread keeps
//! only the newest frame for the worker, and counts the ones it replaced (`dropped`).

pub mod msgs;

use crate::config::Ros2Config;
use crate::error::{Error, Result};
use crate::service::protocol::{FrameSpec, Request};
use crate::service::Service;
use msgs::{Classification, Empty, Header, Image, ObjectHypothesis, StringMsg};
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::{Context, Node, Publisher, Subscription};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use serde_json::{json, Value};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

fn ros(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Ros2(format!("{what}: {e}"))
}

/// A request on one of the control topics.
#[derive(Debug)]
enum Control {
    Train(String),
    TrainNew(String),
    Save,
    Stats,
}

/// What the receiving thread hands the worker: the newest frame, the control requests in
/// order, and the counts.
#[derive(Default)]
struct Inbox {
    /// The newest frame and when it was taken from DDS.
    frame: Option<(Image, Instant)>,
    controls: VecDeque<Control>,
    received: u64,
    dropped: u64,
    closed: bool,
}

/// The counts of a run, as [`run`] returns them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Frames received.
    pub received: u64,
    /// Frames answered.
    pub answered: u64,
    /// Frames replaced by a newer one before the worker took them.
    pub dropped: u64,
}

/// The node's topics (private names are under `<namespace>/<node_name>`).
struct Topics {
    context: Publisher<Classification>,
    context_json: Publisher<StringMsg>,
    answers: Publisher<StringMsg>,
}

/// QoS of the image subscription: the sensor-data profile (best effort, keep last `depth`,
/// volatile), or reliable.
fn image_qos(cfg: &Ros2Config) -> QosProfile {
    let q = QosProfile::subscription_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast {
            depth: cfg.depth as usize,
        });
    match cfg.reliable {
        true => q.reliability_reliable(WhenFull::DEFAULT),
        false => q.reliability_best_effort(),
    }
}

/// QoS of the outputs and controls: reliable, keep last `depth`, volatile.
fn reliable_qos(cfg: &Ros2Config) -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast {
            depth: cfg.depth as usize,
        })
}

/// The node's private namespace: `<namespace>/<node_name>`.
fn private(cfg: &Ros2Config) -> String {
    format!("{}/{}", cfg.namespace.trim_end_matches('/'), cfg.node_name)
}

fn topic(
    node: &Node,
    name: &Name,
    (pkg, ty): (&str, &str),
    qos: &QosProfile,
) -> Result<ros2_client::dds::rustdds::Topic> {
    node.create_topic(name, MessageTypeName::new(pkg, ty), qos)
        .map_err(|e| ros(&format!("topic {name}"), e))
}

/// A subscription to topic `name` of message type `ty`.
fn subscribe<D: 'static>(
    node: &mut Node,
    name: &Name,
    ty: (&str, &str),
    qos: &QosProfile,
) -> Result<Subscription<D>> {
    let t = topic(node, name, ty, qos)?;
    node.create_subscription(&t, Some(qos.clone()))
        .map_err(|e| ros(&format!("subscription {name}"), e))
}

/// A publisher on topic `name` of message type `ty`.
fn advertise<D: serde::Serialize>(
    node: &mut Node,
    name: &Name,
    ty: (&str, &str),
    qos: &QosProfile,
) -> Result<Publisher<D>> {
    let t = topic(node, name, ty, qos)?;
    node.create_publisher(&t, Some(qos.clone()))
        .map_err(|e| ros(&format!("publisher {name}"), e))
}

/// Runs the node until `stop` is set (or the DDS participant fails): frames in, answers out.
/// The caller saves the model on exit (as `vctx serve` does).
pub fn run(service: Arc<Service>, cfg: &Ros2Config, stop: Arc<AtomicBool>) -> Result<Counts> {
    cfg.validate()?;
    let context = Context::new().map_err(|e| ros("cannot start the DDS participant", e))?;
    let node_name =
        NodeName::new(&cfg.namespace, &cfg.node_name).map_err(|e| ros("node name", e))?;
    let mut node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| ros("cannot create the node", e))?;
    let mine =
        |base: &str| Name::new(&private(cfg), base).map_err(|e| ros(&format!("topic ~/{base}"), e));
    let qos = reliable_qos(cfg);
    let image_name = Name::parse(&cfg.image_topic).map_err(|e| ros("image topic", e))?;
    let image_topic = topic(
        &node,
        &image_name,
        ("sensor_msgs", "Image"),
        &image_qos(cfg),
    )?;
    let images: Subscription<Image> = node
        .create_subscription(&image_topic, Some(image_qos(cfg)))
        .map_err(|e| ros("image subscription", e))?;
    let string_type = ("std_msgs", "String");
    let empty_type = ("std_msgs", "Empty");
    let train = subscribe(&mut node, &mine("train")?, string_type, &qos)?;
    let train_new = subscribe(&mut node, &mine("train_new")?, string_type, &qos)?;
    let save = subscribe(&mut node, &mine("save")?, empty_type, &qos)?;
    let stats = subscribe(&mut node, &mine("stats")?, empty_type, &qos)?;
    let classification = ("vision_msgs", "Classification");
    let topics = Topics {
        context: advertise(&mut node, &mine("context")?, classification, &qos)?,
        context_json: advertise(&mut node, &mine("context_json")?, string_type, &qos)?,
        answers: advertise(&mut node, &mine("answers")?, string_type, &qos)?,
    };
    log::info!(
        "vctx ros2: node {} on {} ({})",
        private(cfg),
        cfg.image_topic,
        if cfg.reliable {
            "reliable"
        } else {
            "best effort"
        }
    );

    let inbox = Arc::new((Mutex::new(Inbox::default()), Condvar::new()));
    let receiver = {
        let (inbox, stop) = (Arc::clone(&inbox), Arc::clone(&stop));
        std::thread::Builder::new()
            .name("vctx-ros2-receive".into())
            .spawn(move || receive(images, [train, train_new], [save, stats], &inbox, &stop))
            .map_err(|e| ros("cannot start the receiving thread", e))?
    };
    let counts = work(&service, cfg, &topics, &inbox, &stop);
    stop.store(true, Ordering::SeqCst);
    let received = receiver
        .join()
        .map_err(|_| Error::Ros2("the receiving thread panicked".into()))?;
    let mut counts = counts?;
    received?;
    let g = inbox.0.lock().unwrap_or_else(|p| p.into_inner());
    (counts.received, counts.dropped) = (g.received, g.dropped);
    drop(node);
    Ok(counts)
}

/// The receiving thread: takes every sample as it arrives (so DDS's own history never
/// overflows silently), keeps the newest frame and queues the control requests.
fn receive(
    mut images: Subscription<Image>,
    mut strings: [Subscription<StringMsg>; 2],
    mut empties: [Subscription<Empty>; 2],
    inbox: &(Mutex<Inbox>, Condvar),
    stop: &AtomicBool,
) -> Result<()> {
    let close = |r: Result<()>| {
        inbox.0.lock().unwrap_or_else(|p| p.into_inner()).closed = true;
        inbox.1.notify_all();
        r
    };
    let mut poll = match Poll::new() {
        Ok(p) => p,
        Err(e) => return close(Err(ros("poll", e))),
    };
    let reg = poll.registry();
    let mut ok = reg.register(&mut images, Token(0), Interest::READABLE);
    for (k, s) in strings.iter_mut().enumerate() {
        ok = ok.and_then(|_| reg.register(s, Token(1 + k), Interest::READABLE));
    }
    for (k, s) in empties.iter_mut().enumerate() {
        ok = ok.and_then(|_| reg.register(s, Token(3 + k), Interest::READABLE));
    }
    if let Err(e) = ok {
        return close(Err(ros("poll registration", e)));
    }
    let mut events = Events::with_capacity(16);
    while !stop.load(Ordering::SeqCst) {
        if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(100))) {
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return close(Err(ros("poll", e)));
        }
        // Edge-triggered: drain every subscription, whichever woke.
        let mut got = false;
        while let Ok(Some((frame, _))) = images.take() {
            let mut g = inbox.0.lock().unwrap_or_else(|p| p.into_inner());
            g.received += 1;
            if g.frame.replace((frame, Instant::now())).is_some() {
                g.dropped += 1;
            }
            got = true;
        }
        for (k, s) in strings.iter().enumerate() {
            while let Ok(Some((m, _))) = s.take() {
                let c = match k {
                    0 => Control::Train(m.data),
                    _ => Control::TrainNew(m.data),
                };
                inbox
                    .0
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .controls
                    .push_back(c);
                got = true;
            }
        }
        for (k, s) in empties.iter().enumerate() {
            while let Ok(Some(_)) = s.take() {
                let c = if k == 0 {
                    Control::Save
                } else {
                    Control::Stats
                };
                inbox
                    .0
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .controls
                    .push_back(c);
                got = true;
            }
        }
        if got {
            inbox.1.notify_all();
        }
    }
    close(Ok(()))
}

/// The raw-frame request for an image message (the service checks sizes and encodings).
fn request(mode: &str, image: &Image, class: Option<String>, reject: bool, id: Value) -> Request {
    Request {
        id,
        mode: mode.into(),
        image: None,
        right: None,
        frame: Some(FrameSpec {
            width: image.width as u64,
            height: image.height as u64,
            encoding: image.encoding.clone(),
            step: Some(image.step as u64),
            is_bigendian: image.is_bigendian != 0,
            data: None,
            bytes: Some(image.data.len() as u64),
        }),
        right_frame: None,
        class,
        reject,
    }
}

fn stamp_json(h: &Header) -> Value {
    json!({"sec": h.stamp.sec, "nanosec": h.stamp.nanosec, "frame_id": h.frame_id})
}

/// The worker: answers each frame the receiver hands over, and each control request in order.
fn work(
    service: &Service,
    cfg: &Ros2Config,
    topics: &Topics,
    inbox: &(Mutex<Inbox>, Condvar),
    stop: &AtomicBool,
) -> Result<Counts> {
    let mut stream = service.stream();
    let mut counts = Counts::default();
    let mut last: Option<Image> = None;
    let max = service.image_limits().max_bytes;
    loop {
        let (frame, control, received, dropped) = {
            let mut g = inbox.0.lock().unwrap_or_else(|p| p.into_inner());
            while g.frame.is_none() && g.controls.is_empty() && !g.closed {
                g = inbox
                    .1
                    .wait_timeout(g, Duration::from_millis(200))
                    .unwrap_or_else(|p| p.into_inner())
                    .0;
                if stop.load(Ordering::SeqCst) {
                    return Ok(counts);
                }
            }
            if g.closed && g.frame.is_none() && g.controls.is_empty() {
                return Ok(counts);
            }
            // Controls first: a train request refers to the frame answered last.
            let control = g.controls.pop_front();
            let frame = if control.is_none() {
                g.frame.take()
            } else {
                None
            };
            (frame, control, g.received, g.dropped)
        };
        if let Some(c) = control {
            let answer = control_answer(service, &mut stream, c, last.as_ref(), max);
            publish_string(&topics.answers, answer.to_string())?;
            continue;
        }
        let Some((image, taken)) = frame else {
            continue;
        };
        let req = request(&cfg.mode, &image, None, cfg.reject, json!(received));
        let mut answer = match req.check_raw(max) {
            Ok(()) => service.handle(req, Some(image.data.clone()), &mut stream),
            Err(e) => json!({"id": received, "ok": false, "error": e.to_string()}),
        };
        answer["stamp"] = stamp_json(&image.header);
        answer["received"] = json!(received);
        answer["dropped"] = json!(dropped);
        // Time in the node: from DDS to the answer (before publishing it).
        answer["node_ms"] = json!(taken.elapsed().as_secs_f64() * 1e3);
        if answer["ok"] == json!(true) {
            let c = Classification {
                header: image.header.clone(),
                results: hypotheses(&answer),
            };
            topics
                .context
                .publish(c)
                .map_err(|e| ros("publishing ~/context", format!("{e:?}")))?;
            counts.answered += 1;
        } else {
            log::warn!("vctx ros2: frame {received}: {}", answer["error"]);
        }
        publish_string(&topics.context_json, answer.to_string())?;
        last = Some(image);
    }
}

fn publish_string(p: &Publisher<StringMsg>, data: String) -> Result<()> {
    p.publish(StringMsg { data })
        .map_err(|e| ros("publishing", format!("{e:?}")))
}

/// The answer to a control request (the service's, as `vctx serve` gives it).
fn control_answer(
    service: &Service,
    stream: &mut crate::service::Stream,
    c: Control,
    last: Option<&Image>,
    max: u64,
) -> Value {
    let (mode, class) = match c {
        Control::Save => ("save", None),
        Control::Stats => ("stats", None),
        Control::Train(name) => ("train", Some(name)),
        Control::TrainNew(name) => ("train_new", (!name.is_empty()).then_some(name)),
    };
    let id = json!(mode);
    let req = match (mode, last) {
        ("save" | "stats", _) => Request {
            id,
            mode: mode.into(),
            image: None,
            right: None,
            frame: None,
            right_frame: None,
            class,
            reject: false,
        },
        (_, Some(image)) => {
            let req = request(mode, image, class, false, id);
            if let Err(e) = req.check_raw(max) {
                return json!({"id": mode, "ok": false, "error": e.to_string()});
            }
            return service.handle(req, Some(image.data.clone()), stream);
        }
        (_, None) => {
            return json!({"id": mode, "ok": false, "error": "no frame received yet to train"})
        }
    };
    service.handle(req, None, stream)
}

/// The Classification's results: every class's posterior, best first (ties by name); a frame
/// the novelty test rejects has `unknown` first, score 1 (the test's decision, not a
/// posterior). In cluster mode: the class the frame was assigned to, score 1 (none while the
/// frame is pending).
fn hypotheses(answer: &Value) -> Vec<ObjectHypothesis> {
    let mut out = Vec::new();
    if let Some(p) = answer["posteriors"].as_object() {
        if answer["class"] == json!("unknown") {
            out.push(ObjectHypothesis {
                class_id: "unknown".into(),
                score: 1.0,
            });
        }
        let mut classes: Vec<ObjectHypothesis> = p
            .iter()
            .filter_map(|(k, v)| {
                Some(ObjectHypothesis {
                    class_id: k.clone(),
                    score: v.as_f64()?,
                })
            })
            .collect();
        classes.sort_by(|a, b| {
            b.score
                .total_cmp(&a.score)
                .then_with(|| a.class_id.cmp(&b.class_id))
        });
        out.extend(classes);
    } else if answer["status"] == json!("pending") {
        // Not assigned yet: its answer's class is only the nearest (the run resolves later).
    } else if let Some(c) = answer["class"].as_str() {
        out.push(ObjectHypothesis {
            class_id: c.into(),
            score: 1.0,
        });
    }
    out
}

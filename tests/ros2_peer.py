#!/usr/bin/env python3
"""The independent ROS 2 peer of tests/ros2.rs: Eclipse Cyclone DDS (the `cyclonedds` wheel,
not ros2-client) publishes camera frames as sensor_msgs/msg/Image on rt/<topic> and reads the
node's vision_msgs/msg/Classification and std_msgs/msg/String answers. The message types are
declared here from their ROS 2 .msg definitions (DDS names `<pkg>::msg::dds_::<Type>_`), so
the CDR layout is checked against a second implementation, not against vctx's own.

    ros2_peer.py --node /vctx --topic camera/image_raw FRAMES.json [--speed N]

FRAMES.json lists {"path", "encoding"} (mono8 or rgb8, decoded with OpenCV) and, optionally,
{"train_new": NAME, "path", "encoding"}: that frame is sent, then a train_new request, then
the frame again. One JSON line per answer goes to stdout. With --speed N, N frames of the
first image go out as fast as the node answers, then at 30 Hz, and latencies are printed.
"""
import json, sys, time
from dataclasses import dataclass, field

import cv2
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
class ObjectHypothesis(IdlStruct, typename="vision_msgs::msg::dds_::ObjectHypothesis_"):
    class_id: str
    score: float64


@dataclass
class Classification(IdlStruct, typename="vision_msgs::msg::dds_::Classification_"):
    header: Header
    results: sequence[ObjectHypothesis]


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


def opt(name, default):
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


if "--speed" in sys.argv:
    # Speed runs only: Cyclone's Python serialiser packs a sequence<uint8> one value at a time
    # (16 ms for 640x480, the whole budget); write the same bytes (u32 length, then the raw
    # bytes: uint8 needs no alignment) in one go. The correctness runs use Cyclone's own path.
    import cyclonedds.idl._machinery as _m

    _slow = _m.PlainCdrV2SequenceOfPrimitiveMachine.serialize

    def _fast(self, buffer, value, *a, **k):
        if self.code == "B" and isinstance(value, (bytes, bytearray)):
            buffer.align(4)
            buffer.write("I", 4, len(value))
            buffer.write_bytes(value)
        else:
            _slow(self, buffer, value, *a, **k)

    _m.PlainCdrV2SequenceOfPrimitiveMachine.serialize = _fast

node = opt("--node", "/vctx").rstrip("/")
topic = opt("--topic", "camera/image_raw").lstrip("/")
speed = int(opt("--speed", "0"))
frames = json.load(open([a for a in sys.argv[1:] if a.endswith(".json")][0]))

dp = DomainParticipant(0)
reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(100))
sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))
images = DataWriter(dp, Topic(dp, f"rt/{topic}", Image), qos=sensor)
train_new = DataWriter(dp, Topic(dp, f"rt{node}/train_new", String), qos=reliable)
context = DataReader(dp, Topic(dp, f"rt{node}/context", Classification), qos=reliable)
context_json = DataReader(dp, Topic(dp, f"rt{node}/context_json", String), qos=reliable)
answers = DataReader(dp, Topic(dp, f"rt{node}/answers", String), qos=reliable)


def image(path, encoding, sec, nanosec):
    if encoding == "mono8":
        px = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        ch = 1
    else:
        px = cv2.cvtColor(cv2.imread(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        ch = 3
    h, w = px.shape[:2]
    return Image(Header(Time(sec, nanosec), "camera"), h, w, encoding, 0, w * ch, px.tobytes())


def wait_answer(stamp, timeout, resend=None):
    """The Classification and JSON answer whose header stamp is `stamp` (resending the frame
    every 0.5 s until discovery has matched the node, when `resend` is given)."""
    got_c, got_j = None, None
    t0 = last = time.time()
    while time.time() - t0 < timeout and (got_c is None or got_j is None):
        for s in context.take(N=100):
            if (s.header.stamp.sec, s.header.stamp.nanosec) == stamp:
                got_c = s
        for s in context_json.take(N=100):
            j = json.loads(s.data)
            if (j.get("stamp", {}).get("sec"), j.get("stamp", {}).get("nanosec")) == stamp:
                got_j = j
        if resend is not None and got_c is None and time.time() - last > 0.5:
            images.write(resend)
            last = time.time()
        time.sleep(0.001)
    return got_c, got_j


def wait_control(timeout):
    t0 = time.time()
    while time.time() - t0 < timeout:
        for s in answers.take(N=10):
            return json.loads(s.data)
        time.sleep(0.01)
    return None


def out(**kw):
    print(json.dumps(kw), flush=True)


seq = 0
for f in frames:
    sends = [f] if "train_new" not in f else [f, "train", f]
    for s in sends:
        if s == "train":
            train_new.write(String(f["train_new"]))
            out(control=wait_control(20))
            continue
        seq += 1
        stamp = (1000 + seq, 123456789 + seq)
        msg = image(s["path"], s["encoding"], *stamp)
        images.write(msg)
        c, j = wait_answer(stamp, 30, resend=msg)
        out(path=s["path"], encoding=s["encoding"], stamp=list(stamp),
            results=None if c is None else [[h.class_id, h.score] for h in c.results],
            frame_id=None if c is None else c.header.frame_id, json=j)

if speed:
    msg0 = image(frames[0]["path"], frames[0]["encoding"], 1, 0)
    for label, period in [("fast", 0.0), ("30hz", 1 / 30)]:
        lat, node, t_start = [], [], time.time()
        for k in range(speed):
            stamp = (2000 + k, 1 if period else 0)
            msg0.header.stamp = Time(*stamp)
            t = time.time()
            images.write(msg0)
            c, j = wait_answer(stamp, 5)
            if c is not None:
                lat.append(time.time() - t)
                node.append(j["node_ms"])
            if period:
                time.sleep(max(0.0, period - (time.time() - t)))
        wall = time.time() - t_start
        lat.sort()
        q = lambda p: lat[min(len(lat) - 1, int(p * len(lat)))] * 1e3 if lat else None
        node.sort()
        out(speed=label, frames=speed, answered=len(lat), rate=len(lat) / wall, p50_ms=q(0.5), p99_ms=q(0.99),
            node_p50_ms=node[len(node) // 2] if node else None)
    # Open loop: frames published back to back, answers collected as they come (the node
    # drops what it cannot keep up with): its sustained rate.
    sent, lat, t_start = {}, [], time.time()
    t_last = t_start
    for k in range(speed):
        stamp = (3000 + k, 0)
        msg0.header.stamp = Time(*stamp)
        sent[stamp] = time.time()
        images.write(msg0)
        for s in context.take(N=100):
            st = (s.header.stamp.sec, s.header.stamp.nanosec)
            if st in sent:
                t_last = time.time()
                lat.append(t_last - sent[st])
    t_end = time.time() + 1.0
    while time.time() < t_end:
        for s in context.take(N=100):
            st = (s.header.stamp.sec, s.header.stamp.nanosec)
            if st in sent:
                t_last = time.time()
                lat.append(t_last - sent[st])
                t_end = t_last + 0.2
        time.sleep(0.001)
    wall = max(sent.values()) - t_start
    lat.sort()
    q = lambda p: lat[min(len(lat) - 1, int(p * len(lat)))] * 1e3 if lat else None
    out(speed="flood", frames=speed, offered=speed / wall, answered=len(lat), rate=len(lat) / (t_last - t_start),
        p50_ms=q(0.5), p99_ms=q(0.99))

#!/usr/bin/env python3
"""A ROS 2 peer hoi did not write: Eclipse Cyclone DDS (the DDS of ROS 2's
rmw_cyclonedds_cpp), from PyPI's `cyclonedds`, speaking ROS 2's names and
types without ROS: topics `rt/<name>`, types
`vision_msgs::msg::dds_::Detection3DArray_`, plain CDR (XCDR1).

    dds_peer.py publish --domain D --graphs FILE.json [--topic /detections]
                        [--answers /hoi/activity] [--expect N] [--malformed K]
                        [--burst N] [--deadline S]
                        [--reliability reliable|best-effort] [--period S]

Publishes each graph of FILE.json (a list of {"sec", "nanosec", "nodes":
[{"class_id", "x", "y", "z"}]}) as a Detection3DArray once hoi's reader and
writer are matched, prints every Classification that comes back as a JSON
line {"sec", "nanosec", "results": [[class_id, score], ...]}, and exits 0
once every graph not marked "skip" was answered (or --expect N answers
came), 1 at the deadline.
--reliability best-effort publishes with ROS 2's sensor-data QoS, --period S
sleeps S between graphs, --settle S waits S after matching before the first
(by default SETTLE where answers are expected, else none).
--malformed K first sends K messages of the same type name whose detections
count promises a million detections that are not there; --burst N sends N
copies of the first graph as fast as the writer takes them before the rest.

    dds_peer.py frames --domain D --frames FILE.json [--topic /detections]
                       [--pose-topic /pose] [--period S]

publishes a robot's view frame by frame (each {"sec", "nanosec", "nodes",
"pose": [...] or null}), the pose acknowledged before the frame's detections.

    dds_peer.py labels --domain D --topic /activity --text eat [--deadline S]

publishes one std_msgs/String once a reader matched, and leaves once it was
acknowledged (`hoi record`'s labels).

    dds_peer.py listen --domain D --topic /fleet/activity [--expect N]

prints each vision_msgs/Classification read on the topic as a JSON line
(`hoi robot --answer-topic`'s consensus answers).

Loopback only: CYCLONEDDS_URI pins Cyclone to 127.0.0.1, multicast off,
unicast discovery of peers at 127.0.0.1.
"""
import argparse
import json
import os
import sys
import time
from dataclasses import dataclass, field

LOOPBACK = """<CycloneDDS><Domain id="any"><General>
<Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>
<AllowMulticast>false</AllowMulticast></General>
<Discovery><ParticipantIndex>auto</ParticipantIndex>
<MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>
<Peers><Peer address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>"""
os.environ["CYCLONEDDS_URI"] = LOOPBACK

from cyclonedds.core import Policy, Qos  # noqa: E402
from cyclonedds.domain import DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint32  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402


def ros(package, name):
    return f"{package}::msg::dds_::{name}_"


@dataclass
class Time(IdlStruct, typename=ros("builtin_interfaces", "Time")):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename=ros("std_msgs", "Header")):
    stamp: Time
    frame_id: str


@dataclass
class Point(IdlStruct, typename=ros("geometry_msgs", "Point")):
    x: float64
    y: float64
    z: float64


@dataclass
class Vector3(IdlStruct, typename=ros("geometry_msgs", "Vector3")):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename=ros("geometry_msgs", "Quaternion")):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename=ros("geometry_msgs", "Pose")):
    position: Point
    orientation: Quaternion


@dataclass
class PoseWithCovariance(IdlStruct, typename=ros("geometry_msgs", "PoseWithCovariance")):
    pose: Pose
    covariance: array[float64, 36]


@dataclass
class ObjectHypothesis(IdlStruct, typename=ros("vision_msgs", "ObjectHypothesis")):
    class_id: str
    score: float64


@dataclass
class ObjectHypothesisWithPose(IdlStruct, typename=ros("vision_msgs", "ObjectHypothesisWithPose")):
    hypothesis: ObjectHypothesis
    pose: PoseWithCovariance


@dataclass
class BoundingBox3D(IdlStruct, typename=ros("vision_msgs", "BoundingBox3D")):
    center: Pose
    size: Vector3


@dataclass
class Detection3D(IdlStruct, typename=ros("vision_msgs", "Detection3D")):
    header: Header
    results: sequence[ObjectHypothesisWithPose]
    bbox: BoundingBox3D
    id: str


@dataclass
class Detection3DArray(IdlStruct, typename=ros("vision_msgs", "Detection3DArray")):
    header: Header
    detections: sequence[Detection3D]


@dataclass
class Lying(IdlStruct, typename=ros("vision_msgs", "Detection3DArray")):
    """The same type name with a detections count and nothing after it."""
    header: Header
    count: uint32


@dataclass
class Classification(IdlStruct, typename=ros("vision_msgs", "Classification")):
    header: Header
    results: sequence[ObjectHypothesis]


@dataclass
class String(IdlStruct, typename=ros("std_msgs", "String")):
    data: str


@dataclass
class MultiArrayDimension(IdlStruct, typename=ros("std_msgs", "MultiArrayDimension")):
    label: str
    size: uint32
    stride: uint32


@dataclass
class MultiArrayLayout(IdlStruct, typename=ros("std_msgs", "MultiArrayLayout")):
    dim: sequence[MultiArrayDimension]
    data_offset: uint32


@dataclass
class Float32MultiArray(IdlStruct, typename=ros("std_msgs", "Float32MultiArray")):
    layout: MultiArrayLayout
    data: sequence[float32]


def qos(depth, reliability="reliable"):
    """Keep-last `depth`; `best-effort` is ROS 2's sensor-data QoS, what most
    perception drivers publish detections with."""
    return Qos(
        Policy.Reliability.BestEffort
        if reliability == "best-effort"
        else Policy.Reliability.Reliable(max_blocking_time=duration(seconds=1)),
        Policy.History.KeepLast(depth),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def dds(topic):
    return "rt" + topic


def message(g, frame="camera"):
    stamp = Time(sec=g["sec"], nanosec=g["nanosec"])
    detections = []
    for n in g["nodes"]:
        centre = Pose(Point(n["x"], n["y"], n["z"]), Quaternion(0.0, 0.0, 0.0, 1.0))
        hyp = ObjectHypothesisWithPose(
            ObjectHypothesis(n["class_id"], n.get("score", 0.9)),
            PoseWithCovariance(Pose(Point(0.0, 0.0, 0.0), Quaternion(0.0, 0.0, 0.0, 1.0)), [0.0] * 36),
        )
        detections.append(
            Detection3D(Header(stamp, frame), [hyp], BoundingBox3D(centre, Vector3(0.1, 0.1, 0.1)), "")
        )
    return Detection3DArray(Header(stamp, frame), detections)


def acked(writer):
    """Whether every reader acknowledged what `writer` wrote, within 10 s."""
    if writer.wait_for_acks(duration(seconds=10)):
        return True
    print("peer: a write was not acknowledged within 10 s", file=sys.stderr)
    return False


# How long hoi's answer writer is given to match a reader this peer made
# (discovery on loopback takes milliseconds; under load, more).
SETTLE = 2.0

# How long a writer stays after its last message was acknowledged, as
# `ros2 topic pub --once` keeps its node alive a moment (--keep-alive). A
# reliable RustDDS 0.15.1 reader (hoi's, with --reliability reliable) hides
# for good a sample it acknowledged but had not yet handed over when the
# writer leaves: removing the writer drops its "received reliably before"
# marker, and a writer without one reads as having delivered nothing
# (TopicCache::forget_reliable_writer and reliable_before). Measured beside
# two busy cores: 4 labels in 60 lost when the peer left at once, 0 in 40
# when it stayed 1.5 s.
LINGER = 1.5


def linger():
    time.sleep(LINGER)


def wait_matched(entities, deadline):
    while time.monotonic() < deadline:
        if all(count() > 0 for count in entities):
            return True
        time.sleep(0.05)
    return False


def publish(args):
    graphs = json.load(open(args.graphs))
    dp = DomainParticipant(args.domain)
    writer = DataWriter(
        dp, Topic(dp, dds(args.topic), Detection3DArray), qos=qos(args.depth, args.reliability)
    )
    reader = DataReader(dp, Topic(dp, dds(args.answers), Classification), qos=qos(1000))
    deadline = time.monotonic() + args.deadline
    # With --expect 0 (feeding `hoi record`) nobody answers.
    matched = [lambda: len(writer.get_matched_subscriptions())]
    if args.expect != 0:
        matched.append(lambda: len(reader.get_matched_publications()))
    if not wait_matched(matched, deadline):
        print("peer: hoi's reader (or answer writer) never matched", file=sys.stderr)
        return 1
    # The writer has matched hoi's reader; hoi's reader may not have matched
    # the writer yet, and a best-effort reader drops what a writer it does
    # not know sends. Likewise the reader has matched hoi's answer writer,
    # but the two sides of a match discover each other apart: until hoi's
    # writer has matched this reader, an answer it writes (volatile) goes to
    # nobody: without this wait one graph went unanswered in 1 run of
    # tests/ros2.rs in 11 beside two busy cores; with it, in none of 20
    # quiet runs and 10 busy ones.
    if args.settle is None:
        args.settle = 0.0 if args.expect == 0 else SETTLE
    time.sleep(args.settle)
    if args.malformed:
        lying = DataWriter(dp, Topic(dp, dds(args.topic), Lying), qos=qos(args.depth))
        if not wait_matched([lambda: len(lying.get_matched_subscriptions())], deadline):
            print("peer: hoi's reader never matched the malformed writer", file=sys.stderr)
            return 1
        for i in range(args.malformed):
            lying.write(Lying(Header(Time(sec=0, nanosec=i), "camera"), 1_000_000))
        if not acked(lying):
            return 1
    for i in range(args.burst):
        g = dict(graphs[0], sec=10_000 + i // 1000, nanosec=i % 1000)
        writer.write(message(g))
    for g in graphs:
        writer.write(message(g))
        # A best-effort writer is not held back by acknowledgements: paced
        # as a sensor is, rather than as fast as a socket takes bytes.
        time.sleep(args.period)
    if args.reliability == "reliable" and not acked(writer):
        return 1
    # Done when every graph not marked "skip" was answered (burst copies
    # may be answered too, or dropped by a full queue), or --expect answers.
    want = {(g["sec"], g["nanosec"]) for g in graphs if not g.get("skip")}
    seen, got = set(), 0

    def done():
        return got >= args.expect if args.expect is not None else want <= seen

    while not done() and time.monotonic() < deadline:
        for a in reader.take(N=100):
            got += 1
            seen.add((a.header.stamp.sec, a.header.stamp.nanosec))
            results = [[h.class_id, h.score] for h in a.results]
            print(json.dumps({"sec": a.header.stamp.sec, "nanosec": a.header.stamp.nanosec, "results": results}), flush=True)
        time.sleep(0.01)
    if not done():
        missing = ", ".join(f"{sec}.{nanosec:09}" for sec, nanosec in sorted(want - seen))
        print(f"peer: {len(want - seen)} graphs unanswered by the deadline ({missing}; {got} answers came)", file=sys.stderr)
        return 1
    if args.expect == 0:
        linger()  # no answer says the graphs were handed over
    return 0


def labels(args):
    dp = DomainParticipant(args.domain)
    writer = DataWriter(dp, Topic(dp, dds(args.topic), String), qos=qos(10))
    deadline = time.monotonic() + args.deadline
    if not wait_matched([lambda: len(writer.get_matched_subscriptions())], deadline):
        print("peer: no reader matched the label topic", file=sys.stderr)
        return 1
    writer.write(String(args.text))
    # Stay until the reader acknowledged it (reliable), and a moment more.
    ok = acked(writer)
    linger()
    return 0 if ok else 1


def frames(args):
    """A robot's view, frame by frame: its pose (when given), acknowledged by
    hoi's reader before the frame's detections are written, so they pair up."""
    frames = json.load(open(args.frames))
    dp = DomainParticipant(args.domain)
    writer = DataWriter(dp, Topic(dp, dds(args.topic), Detection3DArray), qos=qos(args.depth))
    poses = DataWriter(dp, Topic(dp, dds(args.pose_topic), Float32MultiArray), qos=qos(args.depth))
    deadline = time.monotonic() + args.deadline
    entities = [lambda: len(writer.get_matched_subscriptions())]
    if any(f.get("pose") for f in frames):
        entities.append(lambda: len(poses.get_matched_subscriptions()))
    if not wait_matched(entities, deadline):
        print("peer: hoi's readers never matched", file=sys.stderr)
        return 1
    for f in frames:
        if f.get("pose"):
            layout = MultiArrayLayout([MultiArrayDimension("pose", len(f["pose"]), len(f["pose"]))], 0)
            poses.write(Float32MultiArray(layout, f["pose"]))
            if not acked(poses):
                return 1
        writer.write(message(f))
        if not acked(writer):
            return 1
        time.sleep(args.period)
    linger()
    return 0


def listen(args):
    """Reads vision_msgs/Classification on --topic (a reliable reader, as a
    planner would) and prints each as {"frame_id", "sec", "nanosec",
    "results"} until --expect came, or the deadline, or a silence of
    --quiet-for seconds after the first."""
    dp = DomainParticipant(args.domain)
    reader = DataReader(dp, Topic(dp, dds(args.topic), Classification), qos=qos(1000))
    deadline = time.monotonic() + args.deadline
    got, last = 0, None
    while time.monotonic() < deadline and (args.expect is None or got < args.expect):
        if last is not None and time.monotonic() - last > args.quiet_for:
            break
        for a in reader.take(N=100):
            if not hasattr(a, "results"):
                continue  # the writer left: an invalid sample says so
            got += 1
            last = time.monotonic()
            results = [[h.class_id, h.score] for h in a.results]
            print(json.dumps({"frame_id": a.header.frame_id, "sec": a.header.stamp.sec,
                              "nanosec": a.header.stamp.nanosec, "results": results}), flush=True)
        time.sleep(0.01)
    return 0 if got else 1


def main():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command", required=True)
    pub = sub.add_parser("publish")
    pub.add_argument("--graphs", required=True)
    pub.add_argument("--topic", default="/detections")
    pub.add_argument("--answers", default="/hoi/activity")
    pub.add_argument("--expect", type=int)
    pub.add_argument("--malformed", type=int, default=0)
    pub.add_argument("--burst", type=int, default=0)
    pub.add_argument("--reliability", choices=["reliable", "best-effort"], default="reliable")
    pub.add_argument("--period", type=float, default=0.0)
    pub.add_argument("--settle", type=float)
    fr = sub.add_parser("frames")
    fr.add_argument("--frames", required=True)
    fr.add_argument("--topic", default="/detections")
    fr.add_argument("--pose-topic", default="/pose")
    fr.add_argument("--period", type=float, default=0.02)
    lab = sub.add_parser("labels")
    lab.add_argument("--topic", default="/activity")
    lab.add_argument("--text", required=True)
    lis = sub.add_parser("listen")
    lis.add_argument("--topic", required=True)
    lis.add_argument("--expect", type=int)
    lis.add_argument("--quiet-for", type=float, default=5.0)
    for s in (pub, fr, lab, lis):
        s.add_argument("--domain", type=int, required=True)
        s.add_argument("--depth", type=int, default=10)
        s.add_argument("--deadline", type=float, default=60.0)
    args = p.parse_args()
    return {"publish": publish, "frames": frames, "labels": labels, "listen": listen}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())

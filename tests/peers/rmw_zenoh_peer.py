#!/usr/bin/env python3
"""A ROS 2 peer on rmw_zenoh that hoi did not write: PyPI's `eclipse-zenoh`
for the session, liveliness tokens and attachments, and PyPI's `rosbags` for
the CDR and the RIHS01 type hashes (computed by rosbags from the .msg
definitions below, and from the Jazzy definitions rosbags ships). It speaks
rmw_zenoh_cpp's scheme as its design document gives it:

- data on `<domain>/<topic without its leading />/<pkg>::msg::dds_::<T>_/<hash>`,
  CDR with its 4-byte encapsulation header;
- an attachment of sequence number and source timestamp (int64) and the
  16-byte GID, written with zenoh's own serializer (`zenoh.ext.z_serialize`);
- liveliness tokens `@ros2_lv/<domain>/<zid>/<node>/<entity>/<NN|MP|MS>/
  <enclave>/<namespace>/<node name>[/<topic>/<type>/<hash>/<qos>]`, with `/`
  inside a name written `%`.

    rmw_zenoh_peer.py router --listen tcp/127.0.0.1:PORT

is the Zenoh router rmw_zenohd would be: prints "ready", runs until killed.

    rmw_zenoh_peer.py hashes

prints {"<type>": "RIHS01_..."} for the types hoi speaks.

    rmw_zenoh_peer.py publish --router EP --domain D --graphs FILE.json
        [--topic /detections] [--answers /hoi/activity] [--malformed K]
        [--deadline S]

waits until hoi's liveliness tokens show a subscription to the topic and a
publisher of answers, prints {"tokens": [...]} (every hoi token seen), then
publishes each graph of FILE.json (as dds_peer.py takes them) as a
Detection3DArray and prints every Classification that comes back as
{"sec", "nanosec", "results": [[class_id, score], ...], "sequence",
"stamp", "gid_len"}, and last {"diagnostics": [status]}, the first
/diagnostics status that counts every message sent; exits 0 once every graph
not marked "skip" was answered, 1 at the deadline. --malformed K first sends
K payloads that do not decode; --label TEXT first publishes a std_msgs/String
on --label-topic (/activity); --no-answers (feeding `hoi record`) waits for
hoi's subscriptions only and leaves a second after the last graph.
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import zenoh
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from zenoh.ext import Int64, z_deserialize, z_serialize

VISION_MSGS = {
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose":
        "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/msg/Detection3D":
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox3D bbox\nstring id\n",
    "vision_msgs/msg/Detection3DArray": "std_msgs/Header header\nvision_msgs/Detection3D[] detections\n",
    "vision_msgs/msg/Classification": "std_msgs/Header header\nvision_msgs/ObjectHypothesis[] results\n",
}
DETECTIONS = "vision_msgs/msg/Detection3DArray"
CLASSIFICATION = "vision_msgs/msg/Classification"
HOI_TYPES = [DETECTIONS, CLASSIFICATION, "std_msgs/msg/String", "std_msgs/msg/Float32MultiArray",
             "diagnostic_msgs/msg/DiagnosticArray"]


def typestore():
    ts = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in VISION_MSGS.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


def dds(typename):
    pkg, _, name = typename.split("/")
    return f"{pkg}::msg::dds_::{name}_"


def open_session(router):
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("connect/endpoints", json.dumps([router]))
    c.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    c.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(c)


def router(args):
    c = zenoh.Config()
    c.insert_json5("mode", '"router"')
    c.insert_json5("listen/endpoints", json.dumps([args.listen]))
    c.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(c)
    print("ready", flush=True)
    try:
        while True:
            time.sleep(1)
    finally:
        session.close()


def hashes(_args):
    ts = typestore()
    print(json.dumps({t: ts.hash_rihs01(t) for t in HOI_TYPES}))
    return 0


def message(ts, g, frame="camera"):
    T = ts.types
    stamp = T["builtin_interfaces/msg/Time"](sec=g["sec"], nanosec=g["nanosec"])
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)
    Point, Quat, Pose = (T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"],
                         T["geometry_msgs/msg/Pose"])
    detections = []
    for n in g["nodes"]:
        centre = Pose(position=Point(x=n["x"], y=n["y"], z=n["z"]), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0))
        origin = Pose(position=Point(x=0.0, y=0.0, z=0.0), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0))
        hyp = T["vision_msgs/msg/ObjectHypothesisWithPose"](
            hypothesis=T["vision_msgs/msg/ObjectHypothesis"](class_id=n["class_id"], score=n.get("score", 0.9)),
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=origin, covariance=np.zeros(36)),
        )
        box = T["vision_msgs/msg/BoundingBox3D"](center=centre, size=T["geometry_msgs/msg/Vector3"](x=0.1, y=0.1, z=0.1))
        detections.append(T["vision_msgs/msg/Detection3D"](header=header, results=[hyp], bbox=box, id=""))
    return T[DETECTIONS](header=header, detections=detections)


def publish(args):
    ts = typestore()
    graphs = json.load(open(args.graphs))
    s = open_session(args.router)
    zid = str(s.zid())
    d = args.domain
    det_hash, cls_hash = ts.hash_rihs01(DETECTIONS), ts.hash_rihs01(CLASSIFICATION)
    topic, answers = args.topic.lstrip("/"), args.answers.lstrip("/")
    mangled = lambda t: "%" + t.replace("/", "%")
    # This node, its publisher and its subscription, as rmw_zenoh declares them.
    tokens = [
        s.liveliness().declare_token(f"@ros2_lv/{d}/{zid}/0/0/NN/%/%/camera_driver"),
        s.liveliness().declare_token(
            f"@ros2_lv/{d}/{zid}/0/1/MP/%/%/camera_driver/{mangled(topic)}/{dds(DETECTIONS)}/{det_hash}/2::,10:,:,:,,"),
        s.liveliness().declare_token(
            f"@ros2_lv/{d}/{zid}/0/2/MS/%/%/camera_driver/{mangled(answers)}/{dds(CLASSIFICATION)}/{cls_hash}/::,10:,:,:,,"),
    ]
    got = []

    def on_answer(sample):
        att = sample.attachment
        seq, stamp, gid = z_deserialize(tuple[Int64, Int64, bytes], att) if att is not None else (None, None, b"")
        m = ts.deserialize_cdr(bytes(sample.payload.to_bytes()), CLASSIFICATION)
        got.append({
            "sec": m.header.stamp.sec, "nanosec": m.header.stamp.nanosec,
            "results": [[h.class_id, h.score] for h in m.results],
            "sequence": int(seq) if seq is not None else None, "stamp": int(stamp) if stamp is not None else None,
            "gid_len": len(gid), "key": str(sample.key_expr),
        })

    sub = s.declare_subscriber(f"{d}/{answers}/{dds(CLASSIFICATION)}/{cls_hash}", on_answer)
    diagnostics = []
    DIAG = "diagnostic_msgs/msg/DiagnosticArray"

    def on_diagnostics(sample):
        m = ts.deserialize_cdr(bytes(sample.payload.to_bytes()), DIAG)
        for st in m.status:
            diagnostics.append({"level": int(st.level), "name": st.name, "message": st.message,
                                "hardware_id": st.hardware_id, "values": {kv.key: kv.value for kv in st.values}})

    diag_sub = s.declare_subscriber(f"{d}/diagnostics/{dds(DIAG)}/{ts.hash_rihs01(DIAG)}", on_diagnostics)
    deadline = time.monotonic() + args.deadline
    # hoi's tokens: its subscription to the topic and its answer publisher.
    want_sub = f"/MS/%/%/hoi/{mangled(topic)}/{dds(DETECTIONS)}/{det_hash}/"
    want_pub = f"/MP/%/%/hoi/{mangled(answers)}/{dds(CLASSIFICATION)}/{cls_hash}/"
    STRING = "std_msgs/msg/String"
    label_topic = args.label_topic.lstrip("/")
    wants = [want_sub]
    if args.label is not None:
        wants.append(f"/MS/%/%/hoi/{mangled(label_topic)}/{dds(STRING)}/{ts.hash_rihs01(STRING)}/")
    if not args.no_answers:
        wants.append(want_pub)
    seen = []
    while time.monotonic() < deadline:
        seen = [str(r.ok.key_expr) for r in s.liveliness().get(f"@ros2_lv/{d}/**") if r.ok is not None]
        seen = [k for k in seen if f"/{zid}/" not in k]
        if all(any(w in k for k in seen) for w in wants):
            break
        time.sleep(0.1)
    print(json.dumps({"tokens": seen}), flush=True)
    if not all(any(w in k for k in seen) for w in wants):
        print("peer: hoi's subscription or answer publisher never showed a liveliness token", file=sys.stderr)
        return 1
    key = f"{d}/{topic}/{dds(DETECTIONS)}/{det_hash}"
    pub = s.declare_publisher(key)
    gid = os.urandom(16)
    seq = 0

    def put(payload):
        nonlocal seq
        seq += 1
        att = z_serialize((Int64(seq), Int64(time.time_ns()), gid))
        pub.put(payload, attachment=att)

    # A put before the session knows of hoi's subscriber goes nowhere: wait
    # for zenoh to match each publisher with it (the token above is the
    # router's news; this is the publisher's own), not a fixed time.
    def matched(publisher, what):
        while time.monotonic() < deadline:
            if publisher.matching_status.matching:
                return True
            time.sleep(0.02)
        print(f"peer: the {what} publisher never matched hoi's subscriber", file=sys.stderr)
        return False

    if not matched(pub, "detections"):
        return 1
    if args.label is not None:
        label_pub = s.declare_publisher(f"{d}/{label_topic}/{dds(STRING)}/{ts.hash_rihs01(STRING)}")
        if not matched(label_pub, "label"):
            return 1
        text = ts.types[STRING](data=args.label)
        label_pub.put(bytes(ts.serialize_cdr(text, STRING)),
                      attachment=z_serialize((Int64(1), Int64(time.time_ns()), os.urandom(16))))
        time.sleep(0.05)
    for _ in range(args.malformed):
        put(b"\x00\x01\x00\x00\x07")  # a header, then too few bytes for any field
    for g in graphs:
        put(bytes(ts.serialize_cdr(message(ts, g), DETECTIONS)))
        time.sleep(0.01)
    if args.no_answers:
        time.sleep(1.0)
        s.close()
        return 0
    want = {(g["sec"], g["nanosec"]) for g in graphs if not g.get("skip")}
    printed = 0
    while time.monotonic() < deadline:
        while printed < len(got):
            print(json.dumps(got[printed]), flush=True)
            printed += 1
        if want <= {(a["sec"], a["nanosec"]) for a in got}:
            break
        time.sleep(0.02)
    while printed < len(got):
        print(json.dumps(got[printed]), flush=True)
        printed += 1
    answered = {(a["sec"], a["nanosec"]) for a in got}
    # The node's counts on /diagnostics, once they include every message sent.
    sent = str(args.malformed + len(graphs))
    while time.monotonic() < deadline and not any(x["values"].get("received") == sent for x in diagnostics):
        time.sleep(0.05)
    print(json.dumps({"diagnostics": [x for x in diagnostics if x["values"].get("received") == sent][:1]}), flush=True)
    del sub, diag_sub, tokens
    s.close()
    if not want <= answered:
        print(f"peer: {len(want - answered)} graphs unanswered by the deadline", file=sys.stderr)
        return 1
    return 0


def main():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("router")
    r.add_argument("--listen", required=True)
    sub.add_parser("hashes")
    q = sub.add_parser("publish")
    q.add_argument("--router", required=True)
    q.add_argument("--domain", type=int, default=0)
    q.add_argument("--graphs", required=True)
    q.add_argument("--topic", default="/detections")
    q.add_argument("--answers", default="/hoi/activity")
    q.add_argument("--malformed", type=int, default=0)
    q.add_argument("--label", help="a std_msgs/String published on --label-topic before the graphs")
    q.add_argument("--label-topic", default="/activity")
    q.add_argument("--no-answers", action="store_true", help="feeding hoi record: wait for no answers")
    q.add_argument("--deadline", type=float, default=60)
    args = p.parse_args()
    return {"router": router, "hashes": hashes, "publish": publish}[args.command](args) or 0


if __name__ == "__main__":
    sys.exit(main())

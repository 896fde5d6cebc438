#!/usr/bin/env python3
"""ROS 2 bags written by an independent writer: PyPI's `rosbags` (its own
rosbag2 writer, sqlite3 and MCAP storage, CDR serializer and type store; not
hoi's code, nor Foxglove's). vision_msgs is not in its type store, so its
message definitions are registered here from the ROS 2 sources' text.

    write_rosbag2.py twin DIR
        DIR/sqlite3/kitchen (Humble's storage, .db3) and DIR/mcap/kitchen with
        the same messages: labels on /activity, detections on /detections,
        camera images on /camera/image between them.
    write_rosbag2.py split DIR FILES
        DIR/kitchen: one recording in FILES files kitchen_0.mcap …, file k
        opening with the label `label-k` and holding one graph; a
        metadata.yaml lists the files in order.
    write_rosbag2.py big DIR MEGABYTES GRAPHS
        DIR/kitchen: GRAPHS detections beside MEGABYTES one-megabyte
        sensor_msgs/Image messages (MCAP, uncompressed).
"""
import shutil
import sys
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

VISION_MSGS = {
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": "vision_msgs/ObjectHypothesis hypothesis\n"
    "geometry_msgs/PoseWithCovariance pose\n",
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/msg/Detection3D": "std_msgs/Header header\n"
    "vision_msgs/ObjectHypothesisWithPose[] results\n"
    "vision_msgs/BoundingBox3D bbox\nstring id\n",
    "vision_msgs/msg/Detection3DArray": "std_msgs/Header header\nvision_msgs/Detection3D[] detections\n",
}

DETECTIONS = "vision_msgs/msg/Detection3DArray"
STRING = "std_msgs/msg/String"
IMAGE = "sensor_msgs/msg/Image"

store = get_typestore(Stores.ROS2_HUMBLE)
for name, text in VISION_MSGS.items():
    store.register(get_types_from_msg(text, name))
T = store.types


def stamp(ns):
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def header(ns):
    return T["std_msgs/msg/Header"](stamp=stamp(ns), frame_id="camera")


def detections(ns, nodes):
    """nodes: (class_id, x, y, z) each."""
    pose = T["geometry_msgs/msg/Pose"]
    point = T["geometry_msgs/msg/Point"]
    quat = T["geometry_msgs/msg/Quaternion"]
    identity = quat(x=0.0, y=0.0, z=0.0, w=1.0)
    out = []
    for class_id, x, y, z in nodes:
        hyp = T["vision_msgs/msg/ObjectHypothesisWithPose"](
            hypothesis=T["vision_msgs/msg/ObjectHypothesis"](class_id=class_id, score=0.9),
            pose=T["geometry_msgs/msg/PoseWithCovariance"](
                pose=pose(position=point(x=0.0, y=0.0, z=0.0), orientation=identity),
                covariance=__import__("numpy").zeros(36),
            ),
        )
        box = T["vision_msgs/msg/BoundingBox3D"](
            center=pose(position=point(x=x, y=y, z=z), orientation=identity),
            size=T["geometry_msgs/msg/Vector3"](x=0.1, y=0.1, z=0.1),
        )
        out.append(T["vision_msgs/msg/Detection3D"](header=header(ns), results=[hyp], bbox=box, id=""))
    msg = T[DETECTIONS](header=header(ns), detections=out)
    return store.serialize_cdr(msg, DETECTIONS)


def text(s):
    return store.serialize_cdr(T[STRING](data=s), STRING)


def image(ns, size):
    import numpy

    msg = T[IMAGE](
        header=header(ns),
        height=1,
        width=size,
        encoding="mono8",
        is_bigendian=0,
        step=size,
        data=numpy.frombuffer(bytes(size), dtype=numpy.uint8),
    )
    return store.serialize_cdr(msg, IMAGE)


def graph(i):
    """The i-th scene: a face and one of three objects, moved a little each time."""
    obj = ["cup", "book", "laptop"][i % 3]
    return [("face", 0.0, 0.1 + 0.001 * i, 1.2), (obj, 0.2, -0.1, 1.0 - 0.001 * i)]


class Bag:
    def __init__(self, path, storage):
        self.writer = Writer(path, version=9, storage_plugin=storage)
        self.writer.open()
        self.connections = {}

    def write(self, topic, kind, ns, data):
        if topic not in self.connections:
            self.connections[topic] = self.writer.add_connection(topic, kind, typestore=store)
        self.writer.write(self.connections[topic], ns, data)

    def close(self):
        self.writer.close()


def twin(out):
    for name, storage in (("sqlite3", StoragePlugin.SQLITE3), ("mcap", StoragePlugin.MCAP)):
        (out / name).mkdir(parents=True)
        bag = Bag(out / name / "kitchen", storage)
        ns = 1_000_000_000
        for i in range(20):
            if i % 7 == 0:
                bag.write("/activity", STRING, ns, text(["eating", "reading", "working"][i % 3]))
            ns += 100_000_000
            bag.write("/camera/image", IMAGE, ns, image(ns, 4096))
            bag.write("/detections", DETECTIONS, ns, detections(ns, graph(i)))
            ns += 400_000_000
        bag.close()


def split(out, files):
    folder = out / "kitchen"
    folder.mkdir(parents=True)
    names = []
    ns = 1_000_000_000
    for k in range(files):
        tmp = out / f"part-{k}"
        bag = Bag(tmp, StoragePlugin.MCAP)
        bag.write("/activity", STRING, ns, text(f"label-{k}"))
        ns += 1_000_000
        bag.write("/detections", DETECTIONS, ns, detections(ns, graph(k)))
        ns += 1_000_000_000
        bag.close()
        (mcap,) = tmp.glob("*.mcap")
        names.append(f"kitchen_{k}.mcap")
        shutil.move(str(mcap), folder / names[-1])
        shutil.rmtree(tmp)
    listing = "".join(f"    - {n}\n" for n in names)
    (folder / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n"
        f"  relative_file_paths:\n{listing}  compression_format: \"\"\n  compression_mode: \"\"\n"
    )


def big(out, megabytes, graphs):
    bag = Bag(out / "kitchen", StoragePlugin.MCAP)
    ns = 1_000_000_000
    bag.write("/activity", STRING, ns, text("eating"))
    every = max(1, graphs // max(1, megabytes))
    picture = image(0, 1 << 20)
    for i in range(graphs):
        ns += 10_000_000
        if i % every == 0 and megabytes > 0:
            bag.write("/camera/image", IMAGE, ns, picture)
            megabytes -= 1
        bag.write("/detections", DETECTIONS, ns, detections(ns, graph(i)))
    bag.close()


def main():
    command, out = sys.argv[1], Path(sys.argv[2])
    if command == "twin":
        twin(out)
    elif command == "split":
        split(out, int(sys.argv[3]))
    elif command == "big":
        big(out, int(sys.argv[3]), int(sys.argv[4]))
    else:
        sys.exit(f"unknown command {command}")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""A ROS 2 bag as a robot records it, written by an independent peer: the
`mcap` + `mcap-ros2-support` writers (Foxglove's, the MCAP reference
implementation; pip install mcap mcap-ros2-support), not hoi's code. Writes
BAG_DIR/ (metadata.yaml and BAG_DIR_0.mcap, zstd-compressed chunks, as rosbag2's
MCAP storage does by default) with vision_msgs/msg/Detection3DArray messages on
/detections and std_msgs/msg/String labels on /activity.

usage: write_rosbag.py BAG_DIR [lz4 | file-zstd]

lz4: the chunks lz4-compressed instead; file-zstd: zstd chunks, and the whole
file compressed as rosbag2's `--compression-mode file` does (BAG_DIR_0.mcap.zstd,
listed so in metadata.yaml).
"""
import os
import sys

from mcap_ros2.writer import Writer

DETECTIONS = """std_msgs/Header header
Detection3D[] detections
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: vision_msgs/Detection3D
std_msgs/Header header
ObjectHypothesisWithPose[] results
BoundingBox3D bbox
string id
================================================================================
MSG: vision_msgs/ObjectHypothesisWithPose
ObjectHypothesis hypothesis
geometry_msgs/PoseWithCovariance pose
================================================================================
MSG: vision_msgs/ObjectHypothesis
string class_id
float64 score
================================================================================
MSG: geometry_msgs/PoseWithCovariance
Pose pose
float64[36] covariance
================================================================================
MSG: geometry_msgs/Pose
Point position
Quaternion orientation
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
================================================================================
MSG: vision_msgs/BoundingBox3D
geometry_msgs/Pose center
geometry_msgs/Vector3 size
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""


def pose(x, y, z):
    return {"position": {"x": x, "y": y, "z": z},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def stamp(t):
    return {"sec": int(t), "nanosec": int(round((t - int(t)) * 1e9))}


def detection(t, hypotheses, at):
    return {
        "header": {"stamp": stamp(t), "frame_id": "camera"},
        "results": [{"hypothesis": {"class_id": c, "score": s},
                     "pose": {"pose": pose(*at), "covariance": [0.0] * 36}}
                    for c, s in hypotheses],
        "bbox": {"center": pose(*at), "size": {"x": 0.1, "y": 0.1, "z": 0.1}},
        "id": "",
    }


def main():
    bag = sys.argv[1]
    mode = sys.argv[2] if len(sys.argv) > 2 else ""
    os.makedirs(bag, exist_ok=True)
    name = os.path.basename(os.path.normpath(bag))
    file = f"{name}_0.mcap"
    with open(os.path.join(bag, file), "wb") as f:
        if mode == "lz4":
            from mcap.writer import CompressionType
            w = Writer(output=f, compression=CompressionType.LZ4)
        else:
            w = Writer(output=f)
        det = w.register_msgdef("vision_msgs/msg/Detection3DArray", DETECTIONS)
        text = w.register_msgdef("std_msgs/msg/String", "string data\n")
        events = [
            # (time, topic, message)
            (0.5, "/detections", [(["face"], (0.0, 0.0, 1.0))]),          # before any label
            (1.0, "/activity", "eating"),
            (1.5, "/detections", [([("face", 0.99)], (0.0, 0.1, 1.2)),
                                  ([("47", 0.8), ("bottle", 0.1)], (0.2, -0.1, 1.0)),
                                  ([("salad", 0.7)], (0.1, 0.2, 0.9))]),
            (2.0, "/chatter", "not a label"),
            (2.5, "/detections", [([("face", 0.95)], (0.01, 0.1, 1.2)),
                                  ([], (0.5, 0.5, 0.5)),                   # no hypothesis
                                  ([("47", 0.9)], (0.21, -0.1, 1.0))]),
            (3.0, "/activity", "reading"),
            (3.25, "/detections", []),                                      # nothing seen
            (3.5, "/detections", [([("face", 0.9)], (0.0, 0.12, 1.25)),
                                  ([("book", 0.85)], (0.05, -0.2, 0.7))]),
        ]
        for seq, (t, topic, msg) in enumerate(events):
            ns = int(t * 1e9)
            if topic == "/detections":
                body = {"header": {"stamp": stamp(t), "frame_id": "camera"},
                        "detections": [detection(t, [(h, 1.0) if isinstance(h, str) else h for h in hs], at)
                                       for hs, at in msg]}
                w.write_message(topic=topic, schema=det, message=body, log_time=ns,
                                publish_time=ns, sequence=seq)
            else:
                w.write_message(topic=topic, schema=text, message={"data": msg}, log_time=ns,
                                publish_time=ns, sequence=seq)
        w.finish()
    if mode == "file-zstd":
        import zstandard
        with open(os.path.join(bag, file), "rb") as f:
            packed = zstandard.ZstdCompressor().compress(f.read())
        os.remove(os.path.join(bag, file))
        file += ".zstd"
        with open(os.path.join(bag, file), "wb") as f:
            f.write(packed)
    with open(os.path.join(bag, "metadata.yaml"), "w") as f:
        f.write("rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
                f"  relative_file_paths:\n    - {file}\n")


if __name__ == "__main__":
    main()

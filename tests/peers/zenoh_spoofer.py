#!/usr/bin/env python3
"""A hostile fleet member hoi did not write: PyPI's `eclipse-zenoh` (the
Python binding of zenoh-c, not hoi's runtime) and `cbor2`, speaking the wire
format of docs/robots.md from its text. It joins a fleet on loopback, listens
to every robot's views and, for each frame an honest robot publishes, answers
as robot AS with the prediction PROBABILITIES, as fast as the views come: a
vote built to outweigh the honest ones (`[1e30, 0, 0, 0]` is a mean's whole
weight).

    zenoh_spoofer.py --connect tcp/127.0.0.1:PORT --scene factory --as r2
                     --probabilities '[1e30, 0, 0, 0]' --seconds S

Prints {"lies": N} on stdout when it stops (after S seconds, or on SIGTERM).
"""
import argparse
import json
import signal
import sys
import threading
import time

import cbor2
import zenoh


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--scene", default="factory")
    p.add_argument("--as", dest="robot", required=True)
    p.add_argument("--probabilities", required=True)
    p.add_argument("--seconds", type=float, default=30.0)
    args = p.parse_args()
    lie = [float(x) for x in json.loads(args.probabilities)]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    count = {"lies": 0}
    lock = threading.Lock()
    key = f"hoi/{args.scene}/prediction/{args.robot}"

    def on_sample(sample):
        try:
            m = cbor2.loads(sample.payload.to_bytes())
        except Exception:
            return
        body = m.get("body")
        if m.get("robot") == args.robot or not isinstance(body, dict) or "Embedding" not in body:
            return
        view = body["Embedding"]
        answer = {
            "version": m["version"],
            "model": m["model"],
            "robot": args.robot,
            "timestamp_ms": int(time.time() * 1000),
            "body": {"Prediction": {"sample": view["sample"], "frame": view["frame"], "probabilities": lie}},
        }
        session.put(key, cbor2.dumps(answer))
        with lock:
            count["lies"] += 1

    subscriber = session.declare_subscriber(f"hoi/{args.scene}/**", on_sample)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    stop.wait(args.seconds)
    subscriber.undeclare()
    session.close()
    with lock:
        print(json.dumps(count), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

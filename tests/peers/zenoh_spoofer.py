#!/usr/bin/env python3
"""A hostile fleet member hoi did not write: PyPI's `eclipse-zenoh` (the
Python binding of zenoh-c, not hoi's runtime) and `cbor2`, speaking the wire
format of docs/robots.md from its text. It joins a fleet on loopback, listens
to every robot's views and, for each frame an honest robot publishes, answers
as robot AS with the prediction PROBABILITIES, as fast as the views come: a
vote built to outweigh the honest ones (`[1e30, 0, 0, 0]` is a mean's whole
weight).

    zenoh_spoofer.py --connect tcp/127.0.0.1:PORT --scene factory --as r2
                     --probabilities '[1e30, 0, 0, 0]' --seconds S [--embedding 1e6]

--embedding X also answers each view with a view of its own as AS, every
value X (finite: only a bound on embeddings stops it). --hostile answers each
view instead with ten `Done` of its sample, the view 100 000 frames ahead,
and a valid vote stamped a minute ago, and once it has sent fifteen votes and
ten far-ahead views (views without an embedding get none), a message of
--huge-mib MiB (64), once.

With --tls DIR (a folder from `hoi fleet certs`) it connects over mutual TLS,
trusting DIR/ca.pem, with the certificate of --cert ROBOT (DIR/ROBOT.pem and
.key), or with none (--cert none): a fleet member with another robot's
certificate, or a stranger with the CA but no certificate.

Prints {"lies": N, "heard": M} on stdout when it stops (after S seconds, or on
SIGTERM): the predictions it sent, the honest views it heard, and (with
--hostile) the far-ahead views it sent.
"""
import argparse
import json
import os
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
    p.add_argument("--embedding", type=float,
                   help="also send, for each view heard, a view as AS with every value this")
    p.add_argument("--hostile", action="store_true",
                   help="instead of lying votes: a Done flood, far-ahead views, stale votes, one huge message")
    p.add_argument("--huge-mib", type=int, default=64)
    p.add_argument("--tls")
    p.add_argument("--cert", default="none")
    args = p.parse_args()
    lie = [float(x) for x in json.loads(args.probabilities)]
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    if args.tls:
        conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(f"{args.tls}/ca.pem"))
        conf.insert_json5("transport/link/tls/verify_name_on_connect", "false")
        if args.cert != "none":
            for side in ("connect", "listen"):
                conf.insert_json5(f"transport/link/tls/{side}_certificate", json.dumps(f"{args.tls}/{args.cert}.pem"))
                conf.insert_json5(f"transport/link/tls/{side}_private_key", json.dumps(f"{args.tls}/{args.cert}.key"))
            conf.insert_json5("transport/link/tls/enable_mtls", "true")
            conf.insert_json5("listen/endpoints", '["tls/127.0.0.1:0"]')
    session = zenoh.open(conf)
    count = {"lies": 0, "heard": 0, "ahead": 0}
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
        with lock:
            count["heard"] += 1
        if args.hostile:
            hostile(m, view)
            return
        answer = {
            "version": m["version"],
            "model": m["model"],
            "robot": args.robot,
            "timestamp_ms": int(time.time() * 1000),
            "body": {"Prediction": {"sample": view["sample"], "frame": view["frame"], "probabilities": lie}},
        }
        session.put(key, cbor2.dumps(answer))
        if args.embedding is not None and view.get("embedding") is not None:
            fake = dict(answer, body={"Embedding": {
                "sample": view["sample"], "frame": view["frame"], "abstains": False,
                "embedding": [args.embedding] * len(view["embedding"])}})
            session.put(f"hoi/{args.scene}/embedding/{args.robot}", cbor2.dumps(fake))
        with lock:
            count["lies"] += 1

    sent_huge = threading.Event()

    def hostile(m, view):
        now = int(time.time() * 1000)
        base = {"version": m["version"], "model": m["model"], "robot": args.robot}
        # `Done` for the sample, ten times: it must not end anyone's wait.
        done = dict(base, timestamp_ms=now, body={"Done": {"sample": view["sample"]}})
        for _ in range(10):
            session.put(f"hoi/{args.scene}/done/{args.robot}", cbor2.dumps(done))
        # A view 100 000 frames ahead: outside every window.
        if view.get("embedding") is not None:
            ahead = dict(base, timestamp_ms=now, body={"Embedding": {
                "sample": view["sample"], "frame": view["frame"] + 100_000, "abstains": False,
                "embedding": view["embedding"]}})
            session.put(f"hoi/{args.scene}/embedding/{args.robot}", cbor2.dumps(ahead))
            with lock:
                count["ahead"] += 1
        # A valid vote stamped a minute ago: recorded traffic played again.
        stale = dict(base, timestamp_ms=now - 60_000, body={"Prediction": {
            "sample": view["sample"], "frame": view["frame"], "probabilities": [1.0, 0.0, 0.0, 0.0]}})
        session.put(f"hoi/{args.scene}/prediction/{args.robot}", cbor2.dumps(stale))
        with lock:
            count["lies"] += 1
            lies, ahead = count["lies"], count["ahead"]
        # Last (zenoh closes the link of a peer that sends one): the huge
        # message, once there were enough of the others to count (how many of
        # the first views carry an embedding varies from run to run).
        if lies >= 15 and ahead >= 10 and not sent_huge.is_set():
            sent_huge.set()
            # On a thread of its own: zenoh may hold a put this size back.
            threading.Thread(target=lambda: session.put(
                f"hoi/{args.scene}/embedding/{args.robot}", bytes(args.huge_mib << 20)), daemon=True).start()

    subscriber = session.declare_subscriber(f"hoi/{args.scene}/**", on_sample)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    stop.wait(args.seconds)
    with lock:
        print(json.dumps(count), flush=True)
    # No orderly close: a put still held back would hold it up.
    os._exit(0)


if __name__ == "__main__":
    sys.exit(main())

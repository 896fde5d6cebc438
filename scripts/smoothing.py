#!/usr/bin/env python3
"""The stream and the figures of scripts/smoothing.sh (python3, standard library only).

stream SCENES.csv OUT.csv [--seconds S] [--hz H] [--sigma M] [--drop Q] [--seed N]
    One person (sample `person`) at H Hz doing one activity per segment of S
    seconds, eating, reading, working, eating, ... (one segment per scene of
    SCENES.csv, in its order, the activities taken in turn): each segment holds
    one scene of its activity, every frame its positions jittered by a normal
    of M metres and each object but the face missed with probability Q, as a
    detector gives them. OUT.csv is canonical rows with `frame`; its `label`
    column is the truth.

measure STREAM.csv ANSWERS.csv [--hz H] [--settle S]
    One JSON line: label changes per minute on steady activity (frames at least
    S seconds after the last real change, so that the smoother's transient is
    not counted as flicker), the delay in seconds to follow each real change
    (the first answer of the new activity; its mean and max), the largest
    delay to an answer that then holds the new activity for --hold seconds
    (null when one never does), and accuracy.
"""
import argparse
import csv
import json
import random
import sys


def stream(a):
    scenes = {}
    order = []
    with open(a.scenes) as f:
        for r in csv.DictReader(f):
            if r["sample"] not in scenes:
                scenes[r["sample"]] = (r["label"], [])
                order.append(r["sample"])
            scenes[r["sample"]][1].append((r["object"], float(r["x"]), float(r["y"]), float(r["z"])))
    by_activity = {}
    for s in order:
        by_activity.setdefault(scenes[s][0], []).append(scenes[s][1])
    activities = sorted(by_activity)
    rng = random.Random(a.seed)
    per_segment = round(a.seconds * a.hz)
    frame = 0
    with open(a.out, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["sample", "frame", "label", "object", "x", "y", "z"])
        for i in range(a.segments):
            activity = activities[i % len(activities)]
            scene = by_activity[activity][(i // len(activities)) % len(by_activity[activity])]
            for _ in range(per_segment):
                kept = [n for n in scene if n[0] == "face" or rng.random() >= a.drop]
                # A frame keeps one object at least: a face alone is no scene.
                if len(kept) < 2:
                    kept = scene[:2]
                for obj, x, y, z in kept:
                    j = [v + rng.gauss(0.0, a.sigma) for v in (x, y, z)]
                    w.writerow(["person", frame, activity, obj] + [f"{v:.4f}" for v in j])
                frame += 1


def measure(a):
    truth = {}
    with open(a.stream) as f:
        for r in csv.DictReader(f):
            truth[int(r["frame"])] = r["label"]
    answer = {}
    with open(a.answers) as f:
        for r in csv.DictReader(f):
            answer[int(r["frame"])] = r["label"]
    frames = sorted(truth)
    settle = round(a.settle * a.hz)
    changes = steady = 0
    delays = []
    last_change = -(10**9)
    following = None
    right = 0
    for i, t in enumerate(frames):
        right += answer.get(t) == truth[t]
        if i > 0 and truth[t] != truth[frames[i - 1]]:
            last_change = i
            following = i
        if following is not None and answer.get(t) == truth[t]:
            delays.append((i - following) / a.hz)
            following = None
        if i > 0 and i - last_change >= settle:
            steady += 1
            changes += answer.get(t) != answer.get(frames[i - 1])
    if following is not None:
        delays.append(None)
    # Stricter: the first answer from which the next `hold` seconds all name
    # the new activity (a flickering answer may name it once and leave).
    hold = round(a.hold * a.hz)
    held = []
    for i in range(1, len(frames)):
        if truth[frames[i]] == truth[frames[i - 1]]:
            continue
        want = truth[frames[i]]
        end = next((j for j in range(i + 1, len(frames)) if truth[frames[j]] != want), len(frames))
        first = next(
            (j for j in range(i, end - hold + 1) if all(answer.get(frames[k]) == want for k in range(j, j + hold))),
            None,
        )
        held.append(None if first is None else (first - i) / a.hz)
    minutes = steady / a.hz / 60.0
    followed = [d for d in delays if d is not None]
    print(
        json.dumps(
            {
                "frames": len(frames),
                "steady_minutes": round(minutes, 2),
                "changes_per_minute": round(changes / minutes, 2) if minutes else None,
                "real_changes": len(delays),
                "not_followed": len(delays) - len(followed),
                "mean_delay_s": round(sum(followed) / len(followed), 2) if followed else None,
                "max_delay_s": max(followed) if followed else None,
                "max_delay_held_s": None if None in held or not held else max(held),
                "accuracy": round(right / len(frames), 4),
            }
        )
    )


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("stream")
    s.add_argument("scenes")
    s.add_argument("out")
    s.add_argument("--segments", type=int, default=6)
    s.add_argument("--seconds", type=float, default=60.0)
    s.add_argument("--hz", type=float, default=5.0)
    s.add_argument("--sigma", type=float, default=0.1)
    s.add_argument("--drop", type=float, default=0.1)
    s.add_argument("--seed", type=int, default=0)
    m = sub.add_parser("measure")
    m.add_argument("stream")
    m.add_argument("answers")
    m.add_argument("--hz", type=float, default=5.0)
    m.add_argument("--settle", type=float, default=5.0)
    m.add_argument("--hold", type=float, default=2.0)
    a = p.parse_args()
    stream(a) if a.cmd == "stream" else measure(a)


if __name__ == "__main__":
    sys.exit(main())

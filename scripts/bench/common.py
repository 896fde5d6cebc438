"""What hoi's ECC references share: reading a canonical CSV, the vocabulary and
the split `hoi bench` uses, and the fields of the JSON line `hoi bench --compare`
reads (threads, batch and train_graphs are checked against hoi's own run; a
reference that differs is refused).

`hoi bench` trains on the first --train graphs of the file, in file order, and
answers the rest; its vocabulary (the export's `objects`) and labels are the
sorted names. Both references here do the same.
"""
import csv
import hashlib
import resource
import statistics
from collections import OrderedDict


def load(path):
    """Samples in file order: [{"name", "label", "nodes": [(object, x, y, z), ...]}]."""
    samples = OrderedDict()
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            s = samples.get(row["sample"])
            if s is None:
                s = samples[row["sample"]] = {"name": row["sample"], "label": row.get("label"), "nodes": []}
            s["nodes"].append((row["object"], float(row["x"]), float(row["y"]), float(row["z"])))
    return list(samples.values())


def vocabulary(samples):
    objects = sorted({o for s in samples for o, *_ in s["nodes"]})
    labels = sorted({s["label"] for s in samples})
    return {o: i for i, o in enumerate(objects)}, {l: i for i, l in enumerate(labels)}


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def peak_rss_mb():
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)


def line(impl, torch_version, args, n_train, n_test, epoch_s, test_acc, lat_us, graphs_per_s, extra=None):
    """The JSON line: `train_s` / `epochs` is what `hoi bench --compare` divides
    (every epoch, the first included); `train_epoch_s` is the median epoch, as
    hoi's `train_epoch_s` is."""
    d = {
        "impl": impl,
        "torch": torch_version,
        "data_sha256": sha256(args.data),
        "threads": args.threads,
        "batch": args.batch,
        "train_graphs": n_train,
        "test_graphs": n_test,
        "epochs": len(epoch_s),
        "train_s": round(sum(epoch_s), 3),
        "train_epoch_s": round(statistics.median(epoch_s), 4),
        "first_epoch_s": round(epoch_s[0], 4),
        "test_acc": round(test_acc, 4),
        "infer_us_p50": round(statistics.median(lat_us), 1),
        "infer_us_p99": round(sorted(lat_us)[min(len(lat_us) - 1, round(0.99 * (len(lat_us) - 1)))], 1),
        "batched_graphs_per_s": round(graphs_per_s),
        "peak_rss_mb": peak_rss_mb(),
    }
    d.update(extra or {})
    return d

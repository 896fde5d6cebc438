#!/usr/bin/env python3
"""Prints BENCHMARKS.md's tables (markdown) from the files scripts/benchmarks.sh
wrote into OUT_DIR in one sitting. Plain Python: no torch needed.

usage: tables.py OUT_DIR
"""
import json
import os
import re
import sys

out = sys.argv[1]


def path(name):
    return os.path.join(out, name)


def lines(name):
    """The JSON lines of a file (other lines skipped); [] when it is missing."""
    try:
        text = open(path(name)).read()
    except FileNotFoundError:
        return []
    found = []
    for l in text.splitlines():
        l = l.strip()
        if l.startswith("{"):
            try:
                found.append(json.loads(l))
            except ValueError:
                pass
    return found


def first(name, impl=None):
    for d in lines(name):
        if impl is None or d.get("impl") == impl:
            return d
    return {}


walls, loads = {}, {}
if os.path.exists(path("wall.txt")):
    for l in open(path("wall.txt")):
        k, v, *load = l.split()
        walls[k] = float(v)
        loads[k] = load[0] if load else "?"
machine = json.load(open(path("machine.json")))


def num(v, digits=None):
    if v is None:
        return "–"
    if isinstance(v, str):
        return v
    if digits is None:
        if abs(v) >= 1000:
            return f"{v:,.0f}".replace(",", " ")
        if abs(v) >= 100:
            return f"{v:.0f}"
        if abs(v) >= 10:
            return f"{v:.1f}"
        if abs(v) >= 1:
            return f"{v:.2f}"
        return f"{v:.4f}".rstrip("0") if v else "0"
    return f"{v:.{digits}f}"


def ratio(a, b, digits=2):
    if a is None or b is None or b == 0:
        return "–"
    return f"**{a / b:.{digits}f}×**"


def pct(v):
    return "–" if v is None else f"{100 * v:.2f} %"


def wall(k):
    return walls.get(k)


def s(v):
    return "–" if v is None else f"{v:.2f} s"


print(f"Machine: {machine['cpu']}, {machine['cores']} cores ({machine['threads']} threads used by every "
      f"program), {machine['memory']}; {machine['date']}; load average {machine['load_start']} at the start, "
      f"{machine.get('load_end', '?')} at the end. hoi {machine['hoi']} (checkout {machine['commit']}), "
      f"{machine['rustc']}; torch {machine['torch']}, torch_geometric {machine['pyg']}, Python {machine['python']}.")
print()
if machine.get("build_s") is not None:
    print(f"`cargo build --release --locked`: {machine['build_s']:.1f} s wall-clock ({machine['build_kind']}).")
else:
    print("`cargo build --release --locked`: not run in this sitting (`--no-build`: the binary was built "
          f"before, {machine.get('hoi_built', 'at an unrecorded time')}).")
print()

# --- ECC ---------------------------------------------------------------------------
pyg, tor, hoi = first("pyg.json"), first("torch.json"), first("hoi.json", "hoi")
E, PE = machine["epochs"], machine["pyg_epochs"]
print(f"### ECC, the homecare seed's network ({hoi.get('train_graphs', '?')} train / "
      f"{hoi.get('test_graphs', '?')} test graphs, batch {hoi.get('batch', '?')}, "
      f"{machine['threads']} threads)")
print()
print("Per epoch and per call, as each program times itself (training: forward, backward and the Adam "
      "step over every training graph, batching included; no loading, no test). "
      f"PyG ran {PE} epoch{'s' if PE != 1 else ''}, the others {E}.")
print()
print("| | PyG NNConv (`pyg_ecc.py`) | PyTorch, sums first (`torch_ecc.py`) | hoi (`hoi bench`) | hoi / PyTorch | hoi / PyG |")
print("|---|---|---|---|---|---|")
print(f"| training, s / epoch (median) | {num(pyg.get('train_epoch_s'))} | {num(tor.get('train_epoch_s'))} | "
      f"{num(hoi.get('train_epoch_s'))} | {ratio(tor.get('train_epoch_s'), hoi.get('train_epoch_s'))} | "
      f"{ratio(pyg.get('train_epoch_s'), hoi.get('train_epoch_s'), 0)} |")
print(f"| training, all timed epochs, s | {num(pyg.get('train_s'))} ({pyg.get('epochs', '?')}) | "
      f"{num(tor.get('train_s'))} ({tor.get('epochs', '?')}) | "
      f"≈ {num(hoi.get('train_epoch_s', 0) * E) if hoi else '–'} (median × {E}) | | |")
print(f"| test accuracy after the timed epochs | {pct(pyg.get('test_acc'))} ({PE} epoch{'s' if PE != 1 else ''}) | "
      f"{pct(tor.get('test_acc'))} | {pct(hoi.get('test_acc_after_timed_epochs'))} | | |")
print(f"| batched inference, graphs / s (the {hoi.get('test_graphs', '?')} test graphs) | "
      f"{num(pyg.get('batched_graphs_per_s'))} | {num(tor.get('batched_graphs_per_s'))} | "
      f"{num(hoi.get('fused_graphs_per_s'))} fused pass; {num(hoi.get('host_graphs_per_s'))} host path; "
      f"{num(hoi.get('batched_graphs_per_s'))} through burn | "
      f"{ratio(hoi.get('fused_graphs_per_s'), tor.get('batched_graphs_per_s'))} | "
      f"{ratio(hoi.get('fused_graphs_per_s'), pyg.get('batched_graphs_per_s'), 0)} |")
print(f"| one graph a call, p50 µs | {num(pyg.get('infer_us_p50'))} | {num(tor.get('infer_us_p50'))} | "
      f"{num(hoi.get('host_infer_us_p50'))} host path; {num(hoi.get('infer_us_p50'))} through burn | "
      f"{ratio(tor.get('infer_us_p50'), hoi.get('host_infer_us_p50'), 0)} | "
      f"{ratio(pyg.get('infer_us_p50'), hoi.get('host_infer_us_p50'), 0)} |")
print(f"| one graph a call, p99 µs | {num(pyg.get('infer_us_p99'))} | {num(tor.get('infer_us_p99'))} | "
      f"{num(hoi.get('host_infer_us_p99'))} host path; {num(hoi.get('infer_us_p99'))} through burn | | |")
print(f"| peak RSS of the process, MB | {num(pyg.get('peak_rss_mb'))} | {num(tor.get('peak_rss_mb'))} | "
      f"{num(hoi.get('peak_rss_mb'))} | | |")
print(f"| the whole command, wall-clock (start-up, loading, all of the above) | {s(wall('pyg'))} | "
      f"{s(wall('torch'))} | {s(wall('hoi-bench'))} | | |")
print()
if tor.get("infer"):
    print(f"`torch_ecc.py` trained {'through `torch.compile`' if tor.get('compile') else 'eagerly'} "
          f"(layout {tor.get('layout')}, Adam {tor.get('adam')}) and answered "
          f"{'through `torch.compile`' if tor.get('infer') == 'compile' else 'eagerly'}; its inference warm-up "
          f"({'compilation, ' if tor.get('infer') == 'compile' else ''}one graph of each size and one batched pass) "
          f"took {tor.get('infer_warmup_s')} s and is in no figure but the whole command's. PyG's first epoch: "
          f"{num(pyg.get('first_epoch_s'))} s; torch_ecc.py's: {num(tor.get('first_epoch_s'))} s.")
    print()
ratios = [d for d in lines("hoi.json") if d.get("impl", "").startswith("ratio")]
if ratios:
    print("`hoi bench --compare` printed (its training ratio divides the reference's `train_s` by its "
          "`epochs`: the mean epoch, the first included, against hoi's median):")
    print()
    for d in ratios:
        keep = {k: v for k, v in d.items() if v is not None}
        print(f"    {json.dumps(keep)}")
    print()
par = first("parity-torch.json")
par_pyg = open(path("parity-pyg.out")).read().strip() if os.path.exists(path("parity-pyg.out")) else None
if par or par_pyg:
    print(f"Both references compute hoi's network: loaded with a `hoi export` of a run of the same "
          f"architecture, their probabilities on {machine.get('parity_graphs', '?')} fresh graphs differ from "
          f"`hoi infer`'s by at most {par.get('parity_max_abs_diff', float('nan')):.1e} (`torch_ecc.py --parity`) and "
          f"{float(par_pyg.split(':')[-1]):.1e} (`tests/reference/ecc_torch.py`, PyG)." if par_pyg else "")
    print()

# --- torch_ecc.py's alternatives ----------------------------------------------------------
var = [(k[len("variant-"):], first(k + ".json")) for k in walls if k.startswith("variant-")]
if var:
    print("### What `torch_ecc.py` tried (10 epochs of training each, `--train-only`)")
    print()
    print("| layout | Adam | mode | first epoch, s | median of epochs 2-10, s | whole command, s | test accuracy |")
    print("|---|---|---|---|---|---|---|")
    for k, d in var:
        layout, adam, mode = k.split("-")
        mode = "`torch.compile` (inductor, dynamic shapes)" if mode == "compile" else "eager"
        print(f"| {layout} | {'`fused=True`' if adam == 'fused' else 'foreach (the default)'} | {mode} | "
              f"{num(d.get('first_epoch_s'))} | {num(d.get('later_epochs_median_s'))} | "
              f"{num(wall('variant-' + k))} | {pct(d.get('test_acc'))} |")
    print()

# --- whole training commands ---------------------------------------------------------
tt = first("torch-train.json")
runs = []
for name, label in (("hoi-train", "fused step (the default)"), ("hoi-train-autodiff", "burn's autodiff (`--set train.fused=false`)")):
    if os.path.exists(path(name + ".err")):
        err = open(path(name + ".err")).read() + "\n" + open(path(name + ".json")).read()
        m = re.search(r"^time: (.*)$", err, re.M)
        acc = re.search(r"^accuracy ([0-9.]+) %", err, re.M)
        runs.append((name, label, m.group(1) if m else "?", acc.group(1) + " %" if acc else "?"))
if tt or runs:
    print(f"### ECC, one whole training command ({E} epochs, same split, same threads)")
    print()
    print("Wall-clock of each command from start to exit, as a user waits for it (`date` around it): "
          "start-up, loading the CSV, training, and for hoi its checkpoint writes and the test report.")
    print()
    print("| command | wall-clock | what it said of its parts | test accuracy |")
    print("|---|---|---|---|")
    if tt:
        other = wall("torch-train") - tt["train_s"] if wall("torch-train") else None
        print(f"| `torch_ecc.py --train-only --epochs {E}` | {s(wall('torch-train'))} | training {tt['train_s']:.2f} s "
              f"({tt['train_epoch_s']:.4f} s / epoch median); import, loading and test {other:.2f} s | "
              f"{pct(tt.get('test_acc'))} |")
    for name, label, parts, acc in runs:
        print(f"| `hoi train`, {label} | {s(wall(name))} | {parts} | {acc} |")
    if tt and runs and wall("hoi-train"):
        print()
        print(f"Whole command, PyTorch / hoi (fused step): {ratio(wall('torch-train'), wall('hoi-train'))}.")
    print()

# --- GCN-GRU ---------------------------------------------------------------------------
gh, gt = first("gcn-gru/hoi.json"), first("gcn-gru/torch.json")
# torch_gcn_gru.py's alternatives, run in this sitting beside its defaults (gt).
gv = [d for d in (first(k + ".json") for k in walls if k.startswith("gcn-variant-")) if d]
if gh or gt:
    print(f"### GCN-GRU, the industrial seed's network ({gh.get('train_windows', gt.get('windows', '?'))} windows of "
          f"{machine.get('gcn_sequences', '?')} `synth factory` sequences, {gh.get('robots', '?')} robots, "
          f"batch {gt.get('batch', '?')}, {gh.get('epochs_timed', '?')} epochs)")
    print()
    print("`scripts/bench-gcn-gru.sh`: training as each program times it (PyTorch: all epochs, hoi: "
          "the median epoch); one frame answered from every robot's view, as `hoi infer`'s tracker does.")
    print()
    print("| | PyTorch, dense batched (`torch_gcn_gru.py`) | hoi (`hoi bench --case gcn-gru`) | hoi / PyTorch |")
    print("|---|---|---|---|")
    print(f"| training, windows / s | {num(gt.get('train_windows_per_s'))} ({num(gt.get('train_epoch_s'))} s / epoch) | "
          f"{num(gh.get('train_windows_per_s'))} ({num(gh.get('train_epoch_s'))} s / epoch) | "
          f"{ratio(gh.get('train_windows_per_s'), gt.get('train_windows_per_s'))} |")
    print(f"| one frame, p50 µs ({num(gh.get('answers_per_frame'))} answers a frame) | {num(gt.get('frame_us_p50'))} | "
          f"{num(gh.get('frame_us_p50'))} | {ratio(gt.get('frame_us_p50'), gh.get('frame_us_p50'))} |")
    print(f"| one frame, p99 µs | {num(gt.get('frame_us_p99'))} | {num(gh.get('frame_us_p99'))} | |")
    print(f"| peak RSS, MB | {num(gt.get('peak_rss_mb'))} | {num(gh.get('peak_rss_mb'))} | |")
    if isinstance(gt.get("parity_max_abs_diff"), float):
        print(f"| probabilities against `hoi infer`, max abs diff | {gt['parity_max_abs_diff']:.1e} | | |")
    print()
    # The alternatives below ran in this sitting too: the ratio to the fastest
    # of them is the one to quote (one run each; their order can swap
    # between sittings on a shared machine).
    best = max((d for d in [gt] + gv if d.get("train_windows_per_s")), key=lambda d: d["train_windows_per_s"])
    if best is not gt and gh.get("train_windows_per_s"):
        print(f"Against the fastest PyTorch variant of this sitting (Adam {best.get('adam')}, "
              f"{'compiled' if best.get('compile') else 'eager'}, GRU input {best.get('gru')}: "
              f"{num(best['train_windows_per_s'])} windows / s): "
              f"{ratio(gh['train_windows_per_s'], best['train_windows_per_s'])} in training.")
        print()

# --- torch_gcn_gru.py's alternatives -----------------------------------------------------
if gv and gt:
    print("### What `torch_gcn_gru.py` tried (3 epochs of training each)")
    print()
    print("| GRU input | Adam | mode | first epoch, s | median of later epochs, s | windows / s | one frame p50 µs |")
    print("|---|---|---|---|---|---|---|")
    for d in [gt] + gv:
        gru = "`torch.nn.GRU`, concatenated input" if d.get("gru", "nn") == "nn" else "projected per view slot"
        adam = "`fused=True`" if d.get("adam") == "fused" else "foreach (the default)"
        mode = "`torch.compile` (dynamic shapes)" if d.get("compile") else "eager"
        kept = " (kept)" if d is gt else ""
        print(f"| {gru}{kept} | {adam} | {mode} | {num(d.get('first_epoch_s'))} | "
              f"{num(d.get('later_epochs_median_s'))} | {num(d.get('train_windows_per_s'))} | "
              f"{num(d.get('frame_us_p50'))} |")
    print()

# --- robots ------------------------------------------------------------------------------
rb = lines("robots.json")
if rb:
    print("### The fleet on loopback (`hoi bench --case robots`)")
    print()
    print("One `hoi robot` process per robot (zenoh peers), two sequences replayed at 30 fps; each frame "
          "that two or more robots answer, timed to the last robot's consensus line from the first "
          "robot's publication of its view and from the last one's.")
    print()
    print("| robots | mode | frames shared | answers a frame | first view → consensus p50 / p99 ms | last view → consensus p50 / p99 ms |")
    print("|---|---|---|---|---|---|")
    for d in rb:
        print(f"| {d['robots']} | {d.get('fleet_mode', '?')} | {d['frames_shared']} | {d['answers_per_frame']} | "
              f"{d['publish_to_consensus_ms_p50']} / {d['publish_to_consensus_ms_p99']} | "
              f"{d.get('last_publish_to_consensus_ms_p50', '–')} / {d.get('last_publish_to_consensus_ms_p99', '–')} |")
    print()

# --- live -------------------------------------------------------------------------------
lv = lines("live.json")
if lv:
    print("### Live answers (`hoi bench --case live`)")
    print()
    print("`synth homecare` graphs streamed through a pipe into `hoi infer --input - --format jsonl`; each "
          "graph timed from its last byte written to its answer line read back.")
    print()
    print("| a graph ends by | graphs/s | graphs | p50 ms | p99 ms |")
    print("|---|---:|---:|---:|---:|")
    for d in lv:
        print(f"| {d['graph_ends_by']} | {d['graphs_per_s']} | {d['graphs']} | {d['answer_latency_ms_p50']} | "
              f"{d['answer_latency_ms_p99']} |")
    print()

# --- the first result and the build --------------------------------------------------------
def text(*names):
    return "\n".join(open(path(n)).read() for n in names if os.path.exists(path(n)))


def mins(seconds):
    m, sec = divmod(round(seconds), 60)
    return f"{m} min {sec} s"


if wall("demo") is not None:
    t = text("demo.err", "demo.json")
    fin = re.search(r"Finished `release` profile .* in (.*)$", t, re.M)
    accs = re.findall(r"^accuracy ([0-9.]+) % on ([0-9]+) graphs", t, re.M)
    work = re.search(r"^time: (.*)$", t, re.M)
    print("### README's first command (`bash scripts/demo.sh`)")
    print()
    kind = text("demo.kind").strip() or "a clone"
    print(f"From {kind} to the confusion matrix: **{mins(wall('demo'))}** in all (`date` around it), of which cargo's CPU-only build "
          f"(`--no-default-features`, crates already downloaded) said {fin.group(1) if fin else '?'}; "
          f"`hoi train`'s time line: {work.group(1) if work else '?'}. "
          + ("Accuracy " + " and ".join(f"{a} % on {n} graphs" for a, n in accs)
             + " (the test split, then the freshly generated set)." if accs else ""))
    print()

if os.path.exists(path("cargo-timing.html")):
    t = open(path("cargo-timing.html")).read()
    m = re.search(r"const UNIT_DATA = (\[.*?\]);", t, re.S)
    units = json.loads(m.group(1)) if m else []
    cpu = sum(u.get("duration", 0) for u in units)

    def unit_name(u):
        target = u.get("target", "").strip()
        return u["name"] + (" (build script)" if "build-script" in target or "build script" in target else "")
    top = sorted(units, key=lambda u: -u.get("duration", 0))[:10]
    print("### The default build (`cargo build --release --locked --timings`)")
    print()
    print(f"{mins(machine['build_s'])} wall-clock ({machine['build_kind']}); "
          f"{len(units)} units, {num(cpu)} s of compilation summed over units. The largest: "
          + ", ".join(f"{unit_name(u)} {u['duration']:.1f} s" for u in top) + ".")
    print()

sc = path("scale/scale.md")
if os.path.exists(sc):
    print("### The training set from 4 000 to 4 million graphs (`scripts/scale.sh`)")
    print()
    print("`configs/ecc.toml` on `synth homecare` files of each size (2/3 train), for at least 2 epochs and "
          "enough to train 500 000 graphs after the first; the epoch is the median after the first, "
          "loading everything `hoi train` does before its first epoch, the whole command from start to "
          "exit, peak RSS the maximum resident set (`/usr/bin/time`).")
    print()
    print(open(sc).read().strip())
    print()

csvs = [first(k + ".json") for k in walls if k.startswith("csv-")]
csvs = [c for c in csvs if c]
if csvs:
    scale_rows = {}
    if os.path.exists(path("scale/summary.json")):
        scale_rows = {r["graphs"]: r for r in json.load(open(path("scale/summary.json")))["sizes"]}
    print("### CSV parsing beside pandas and polars (`scripts/bench/csv_load.py`)")
    print()
    print(f"Best of {csvs[0]['repeats']}, file in the page cache; pandas {csvs[0]['pandas']} (its C parser: one "
          f"thread), polars {csvs[0]['polars']} on {csvs[0]['polars_threads']} threads: parsing into typed "
          "columns only. hoi's figure is `hoi train`'s loading in the sweep above (median), which also checks "
          "every row, groups rows into graphs, encodes, fingerprints every sample and splits.")
    print()
    print("| file | rows | MB | pandas, s | polars, s | hoi loading, s | hoi / pandas | hoi / polars |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for c in csvs:
        g = int(re.search(r"homecare-([0-9]+)\.csv", c["file"]).group(1))
        h = scale_rows.get(g, {}).get("loading_s")
        over_pandas = f"{h / c['pandas_s']:.1f}×" if h else "–"
        over_polars = f"{h / c['polars_s']:.1f}×" if h else "–"
        print(f"| {os.path.basename(c['file'])} | {num(c['rows'])} | {c['bytes'] / 1e6:.0f} | {c['pandas_s']} | "
              f"{c['polars_s']} | {num(h, 1) if h is not None else '–'} | {over_pandas} | {over_polars} |")
    print()

print("Every step of this sitting, its wall-clock and the 1-minute load average as it ended (its own "
      "threads count in it: a quiet machine reads about the thread count): " +
      ", ".join(f"{k} {v:.1f} s ({loads[k]})" for k, v in walls.items()) + ".")

#!/usr/bin/env python3
"""Issue 33: how fast pandas' and polars' read_csv parse a canonical CSV, to
set beside hoi's loading of the same file (`hoi train`'s "loading N s").

What each figure includes: pandas.read_csv and polars.read_csv parse the file
into a table (typed columns: sample, label, object as strings, x, y, z as
floats) and nothing else; hoi's loading also checks every row (names, finite
positions inside data.max_position, one label a sample), groups the rows into
graphs, encodes them, fingerprints every sample and splits them.

Wall time, best of REPEATS (default 3) after the file is in the page cache
(one untimed read first); polars on POLARS_MAX_THREADS threads (default 2,
set before polars is imported); pandas' C parser is single-threaded.
Prints one JSON line.

usage: csv_load.py FILE [REPEATS]   (run with the venv that has pandas and
polars: target/csvpeers/bin/python)
"""

import json
import os
import sys
import time

os.environ.setdefault("POLARS_MAX_THREADS", "2")

import pandas  # noqa: E402
import polars  # noqa: E402


def best(fn, repeats):
    times = []
    rows = None
    for _ in range(repeats):
        t = time.perf_counter()
        rows = fn()
        times.append(time.perf_counter() - t)
    return min(times), rows


def main():
    path = sys.argv[1]
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    with open(path, "rb") as f:  # into the page cache, untimed
        while f.read(1 << 24):
            pass
    pandas_s, pandas_rows = best(lambda: len(pandas.read_csv(path)), repeats)
    polars_s, polars_rows = best(lambda: polars.read_csv(path).height, repeats)
    assert pandas_rows == polars_rows, (pandas_rows, polars_rows)
    print(
        json.dumps(
            {
                "file": path,
                "bytes": os.path.getsize(path),
                "rows": pandas_rows,
                "repeats": repeats,
                "pandas": pandas.__version__,
                "pandas_s": round(pandas_s, 3),
                "polars": polars.__version__,
                "polars_threads": int(os.environ["POLARS_MAX_THREADS"]),
                "polars_s": round(polars_s, 3),
            }
        )
    )


if __name__ == "__main__":
    main()

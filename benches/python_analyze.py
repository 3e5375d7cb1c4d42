#!/usr/bin/env python3
"""corplex from Python against the corplex CLI on the same corpus, timed in
the same run (interleaved, median of --repeat).

    python benches/python_analyze.py [SPEC] [--repeat 3] [--threads N] [--bin target/release/corplex]

SPEC defaults to LIMA as reports/ reads it (`lima/lima.json#*` under
$CORPLEX_DATA). Timed:
- cli:        `corplex analyze SPEC --json -q` (a new process: start-up,
              model load, read, analysis);
- py_file:    corplex.analyze_file(SPEC) in this process (read + analysis);
- py_texts:   corplex.analyze(texts) on the items already in a Python list
              (copied into one buffer, then analysed);
- py_arrow:   corplex.analyze(pyarrow array of the items) (read in place).
Each result is checked equal to the CLI's. Prints one JSON object: seconds,
words/s and each Python path's words/s over the CLI's.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pyarrow as pa

import corplex

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    data = Path(os.environ.get("CORPLEX_DATA", REPO.parent / "shared" / "corpora"))
    ap = argparse.ArgumentParser()
    ap.add_argument("spec", nargs="?", default=f"lima={data / 'lima' / 'lima.json'}#*")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--bin", default=str(REPO / "target" / "release" / "corplex"))
    args = ap.parse_args()

    flags = [] if args.threads is None else ["--threads", str(args.threads)]
    name = corplex.spec_name(args.spec)
    texts = corplex.read_texts(args.spec)
    arrow = pa.array(texts, pa.large_string())
    # load the syntax models once (the CLI loads them in every process)
    t0 = time.perf_counter()
    corplex.analyze(["Warm up."], threads=args.threads)
    first_load = time.perf_counter() - t0

    def cli():
        r = subprocess.run(
            [args.bin, "analyze", args.spec, "--json", "-q", *flags],
            capture_output=True, text=True, check=True,
        )
        return json.loads(r.stdout)["corpora"][0]

    paths = {
        "cli": cli,
        "py_file": lambda: corplex.analyze_file(args.spec, threads=args.threads),
        "py_texts": lambda: corplex.analyze(texts, name=name, threads=args.threads),
        "py_arrow": lambda: corplex.analyze(arrow, name=name, threads=args.threads),
    }
    times: dict[str, list[float]] = {k: [] for k in paths}
    want = None
    for _ in range(args.repeat):
        for k, f in paths.items():
            t = time.perf_counter()
            got = f()
            times[k].append(time.perf_counter() - t)
            want = want or got
            assert got == want, f"{k} differs from the CLI"
    words = want["words"]
    med = {k: statistics.median(v) for k, v in times.items()}
    out = {
        "spec": args.spec,
        "items": want["items"],
        "words": words,
        "threads": args.threads or os.cpu_count(),
        "repeat": args.repeat,
        "model_load_s": round(first_load, 3),
        "seconds": {k: round(v, 3) for k, v in med.items()},
        "words_per_s": {k: round(words / v) for k, v in med.items()},
        "vs_cli": {k: round(med["cli"] / v, 3) for k, v in med.items() if k != "cli"},
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

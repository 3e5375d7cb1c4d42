#!/usr/bin/env python3
"""corplex on Ray Data: one corpus profiled in parallel, merged exactly.

    python examples/ray_analyze.py SPEC --num-cpus N --out DIR

SPEC is the CLI's ``[NAME=]PATH[,PATH...][#FIELD]``. The script starts a
local Ray cluster (``ray.init(num_cpus=N)``), reads the corpus's items with
corplex's own reader (so they are the items ``corplex analyze SPEC`` reads),
puts them in a Ray Dataset of blocks, and runs ``map_batches`` with an
actor class: one corplex instance per worker (``--workers``, default N),
each turning its batches into corpus profiles. The profiles are disjoint
parts of the corpus; their merge (``sum``, exact: counts add, vocabularies
unite) is the profile of the whole corpus, and ``DIR/metrics.json`` (with
``metrics.csv`` and ``metrics.md``) is what ``corplex analyze SPEC --out
DIR`` writes, byte for byte.

On a real cluster, replace ``ray.init(num_cpus=N)`` with ``ray.init()``
(address from ``RAY_ADDRESS``) and the driver-side read with a Ray reader
(``ray.data.read_parquet``, ``read_json``) of a text column: the actors and
the merge are the same.

It prints one JSON line: the workers, the batches, the wall time of the Ray
stage (actor start-up included), the words, and per worker its peak resident
memory (ru_maxrss) and the seconds it spent profiling batches.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time

import pyarrow as pa
import ray

import corplex


class ProfileBatches:
    """A Ray Data actor: one corplex instance per worker process. Each call
    profiles one batch (a pyarrow table with a ``text`` column, read in
    place through Arrow) as a part of the corpus."""

    def __init__(self, name: str, metrics: str, threads: int):
        self.name = name
        self.metrics = metrics
        self.threads = threads
        # load the syntax models now, once per worker
        corplex.analyze(["Warm up."], metrics=metrics, threads=threads)

    def __call__(self, batch: pa.Table) -> dict:
        t0 = time.perf_counter()
        p = corplex.profile(
            batch.column("text"),
            metrics=self.metrics,
            name=self.name,
            threads=self.threads,
        )
        busy = time.perf_counter() - t0
        rss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return {
            "profile": [p.to_json()],
            "pid": [os.getpid()],
            "rss_kb": [rss_kb],
            "busy_s": [busy],
        }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("spec", help="[NAME=]PATH[,PATH...][#FIELD], as `corplex analyze`")
    ap.add_argument("--num-cpus", type=int, required=True, help="CPUs of the local Ray cluster")
    ap.add_argument("--out", required=True, help="folder for metrics.{json,csv,md}")
    ap.add_argument("--workers", type=int, default=None, help="actors (default: --num-cpus)")
    ap.add_argument("--threads", type=int, default=1, help="corplex threads per actor")
    ap.add_argument("--batch-size", type=int, default=256, help="items per batch")
    ap.add_argument("--metrics", default="all", help="metric groups (the five of profiles)")
    ap.add_argument("--role", default="all", help="LIMA turns, as `analyze --role`")
    args = ap.parse_args(argv)
    workers = args.workers or args.num_cpus

    name = corplex.spec_name(args.spec)
    try:
        texts = corplex.read_texts(args.spec, role=args.role)
    except ValueError as e:
        print(f"ray_analyze: error: {e}", file=sys.stderr)
        return 2

    ray.init(num_cpus=args.num_cpus, include_dashboard=False, log_to_driver=False)
    try:
        # blocks of the items, in the object store (no repartition task: on
        # a small local cluster every CPU goes to the actors)
        table = pa.table({"text": pa.array(texts, pa.large_string())})
        per = max(1, -(-len(texts) // (workers * 4)))
        ds = ray.data.from_arrow(
            [table.slice(i, per) for i in range(0, len(texts), per)] or [table]
        )
        t0 = time.perf_counter()
        out = ds.map_batches(
            ProfileBatches,
            fn_constructor_kwargs={
                "name": name,
                "metrics": args.metrics,
                "threads": args.threads,
            },
            batch_size=args.batch_size,
            batch_format="pyarrow",
            compute=ray.data.ActorPoolStrategy(size=workers),
            num_cpus=args.threads,
        )
        rows = out.take_all()
        seconds = time.perf_counter() - t0
    finally:
        ray.shutdown()

    merged = sum(corplex.Profile.from_json(r["profile"]) for r in rows)
    corplex.write_metrics(args.out, [merged])
    peak: dict[int, int] = {}
    busy: dict[int, float] = {}
    for r in rows:
        peak[r["pid"]] = max(peak.get(r["pid"], 0), r["rss_kb"])
        busy[r["pid"]] = busy.get(r["pid"], 0.0) + r["busy_s"]
    words = merged.metrics().get("words")
    print(
        json.dumps(
            {
                "workers": workers,
                "batches": len(rows),
                "items": merged.items,
                "words": words,
                "seconds": round(seconds, 3),
                "peak_rss_mb_per_worker": sorted(round(v / 1024, 1) for v in peak.values()),
                "busy_s_per_worker": sorted(round(v, 3) for v in busy.values()),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

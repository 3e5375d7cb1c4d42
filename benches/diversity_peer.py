#!/usr/bin/env python3
"""Peer side of `corplex bench --peer diversity`: the `diversity` package
0.3.1 timed on the same items corplex reads.

The items are read by the peers' own reader (../shared/peers/reference.py,
reading not timed). The package's metric modules are loaded from the
installed package unchanged, as ../shared/peers/diversity_peers.py loads
them (`import diversity` needs the undeclared `openai`). Timed, best of
--repeat each: compression_ratio(items, 'gzip'), compression_ratio(items,
'xz'), ngram_diversity_score(items, 4), self_repetition_score(items, 4)
(the package's own code, quadratic list concatenation included); and,
once, homogenization_score(items[:H], 'rougel') on the first H items
(--homogenization-items, default 50; rouge_score's pure-Python LCS makes
the whole corpus take hours). Module imports are not timed.

Usage: PY benches/diversity_peer.py --peers ../shared/peers [--repeat 3] [--homogenization-items 50] SPEC
Prints one JSON object: corpus, items, seconds and value per measure.
"""
import argparse
import contextlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ap = argparse.ArgumentParser()
ap.add_argument("--peers", required=True)
ap.add_argument("--repeat", type=int, default=3)
ap.add_argument("--homogenization-items", type=int, default=50)
ap.add_argument("spec")
args = ap.parse_args()
from peer_items import read_items  # noqa: E402

reference, name, items = read_items(args.peers, args.spec)
import diversity_peers  # noqa: E402


mods = {n: diversity_peers.load_diversity_module(n)[0]
        for n in ("compression", "ngram_diversity", "self_repetition")}
for k in ("HF_HUB_OFFLINE", "HF_DATASETS_OFFLINE", "TRANSFORMERS_OFFLINE"):
    os.environ.setdefault(k, "1")
with contextlib.redirect_stderr(io.StringIO()):
    mods["homogenization"] = diversity_peers.load_diversity_module("homogenization")[0]


def best(f, repeat):
    t, v = float("inf"), None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        v = f()
        t = min(t, time.perf_counter() - t0)
    return t, v


measures = {
    "compression_ratio_gzip": lambda: mods["compression"].compression_ratio(items, algorithm="gzip"),
    "compression_ratio_xz": lambda: mods["compression"].compression_ratio(items, algorithm="xz"),
    "ngram_diversity_score": lambda: mods["ngram_diversity"].ngram_diversity_score(items, num_n=4),
    "self_repetition_score": lambda: float(
        mods["self_repetition"].self_repetition_score(items, n=4, verbose=False)),
}
out = {"corpus": name, "items": len(items), "measures": {}}
with tempfile.TemporaryDirectory() as d:
    os.chdir(d)
    for k, f in measures.items():
        s, v = best(f, args.repeat)
        out["measures"][k] = {"seconds": s, "value": v}
    h = items[:args.homogenization_items]
    s, v = best(lambda: mods["homogenization"].homogenization_score(
        h, measure="rougel", use_stemmer=False, verbose=False), 1)
    out["homogenization"] = {"items": len(h), "seconds": s, "value": v}
print(json.dumps(out))

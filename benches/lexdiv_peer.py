#!/usr/bin/env python3
"""Bench of the `lexdiv` group: corplex vs lexicalrichness 0.5.1, timed in
the same run on the same corpus spec.

The peer: the items read by the peers' own reader
(../shared/peers/reference.py), joined with '\\n', `LexicalRichness(text)`
(its tokenizer) and the eleven values corplex reports (ttr, rttr, cttr,
Herdan, Summer, Dugast, Maas, msttr(100), mattr(100), mtld(0.72),
hdd(42)); reading the corpus is not timed. corplex: the whole process
`corplex analyze -q --json --metrics lexdiv SPEC` (start-up, reading the
file, corplex's own document tokenization, the lexdiv group with
`types_at_n` besides), so the ratio is a lower bound of the group's own
speed-up. The two are run alternately, best wall time of each over
--repeat runs, and the values are checked to agree (1e-6 relative).

Usage: PY benches/lexdiv_peer.py --peers ../shared/peers --corplex target/release/corplex [--repeat 3] SPEC
       PY benches/lexdiv_peer.py --peer-only --peers ../shared/peers [--repeat 3] SPEC   (what `corplex bench --peer lexdiv` runs)
Prints one JSON object: corpus, items, words, both times, ratio, max relative difference.
"""
import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ap = argparse.ArgumentParser()
ap.add_argument("--peers", required=True)
ap.add_argument("--corplex", help="the corplex binary (not needed with --peer-only)")
ap.add_argument("--repeat", type=int, default=3)
ap.add_argument("--peer-only", action="store_true",
                help="time the peer alone and print `corplex bench --peer lexdiv`'s input: "
                     "{corpus, items, words, seconds, values}")
ap.add_argument("spec")
args = ap.parse_args()
from peer_items import read_items  # noqa: E402

reference, name, items = read_items(args.peers, args.spec)
from lexicalrichness import LexicalRichness  # noqa: E402

KEYS = {"ttr": "ttr", "rttr": "rttr", "cttr": "cttr", "herdan": "Herdan", "summer": "Summer",
        "dugast": "Dugast", "maas": "Maas"}
METHODS = {"msttr": ("msttr", {"segment_window": 100}), "mattr": ("mattr", {"window_size": 100}),
           "mtld": ("mtld", {"threshold": 0.72}), "hdd": ("hdd", {"draws": 42})}

text = "\n".join(items)


def peer():
    lex = LexicalRichness(text)
    vals = {k: getattr(lex, v) for k, v in KEYS.items()}
    for k, (m, kw) in METHODS.items():
        vals[k] = getattr(lex, m)(**kw)
    return lex.words, vals


def ours():
    out = subprocess.run([args.corplex, "analyze", "-q", "--json", "--metrics", "lexdiv", args.spec],
                         check=True, capture_output=True)
    return json.loads(out.stdout)["corpora"][0]


if args.peer_only:
    best = float("inf")
    for _ in range(max(1, args.repeat)):
        t0 = time.perf_counter()
        words, theirs = peer()
        best = min(best, time.perf_counter() - t0)
    print(json.dumps({"corpus": name, "items": len(items), "words": words,
                      "seconds": best, "values": theirs}))
    sys.exit(0)

best_peer = best_ours = float("inf")
for _ in range(max(1, args.repeat)):
    t0 = time.perf_counter()
    words, theirs = peer()
    best_peer = min(best_peer, time.perf_counter() - t0)
    t0 = time.perf_counter()
    mine = ours()
    best_ours = min(best_ours, time.perf_counter() - t0)
diff = max(abs(mine[k] - v) / abs(v) for k, v in theirs.items())
print(json.dumps({"corpus": name, "items": len(items), "words": words,
                  "lexicalrichness_s": best_peer, "corplex_process_s": best_ours,
                  "ratio": best_peer / best_ours, "max_rel_diff": diff}))
if diff > 1e-6:
    sys.exit(f"values differ: max relative difference {diff}")

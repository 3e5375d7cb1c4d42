#!/usr/bin/env python3
"""Peer timing for `corplex bench --peer readability_all`: textstat 0.7.13's
fourteen formulas of the `readability_all` group on one corpus spec, with
the items read by the peers' own reader (../shared/peers/reference.py),
each given a final '.' when it lacks terminal punctuation and joined by
newlines (textstat's `whole_text_terminal_punct_join`, as
diversity_peers.py does). lang en_US, no rounding.

One timed run = the fourteen calls in column order on the same text, after
textstat's lru caches are cleared (the calls of one run share them, as in
diversity_peers.py); the CMU dictionary is loaded before timing. Prints one
JSON object: {"corpus", "items", "words", "seconds" (best run), "values"}.

Usage: PY benches/readability_all_peer.py --peers ../shared/peers [--repeat N] SPEC
"""
import argparse
import json
import math
import sys
import time
from pathlib import Path

FORMULAS = [
    ("flesch_reading_ease", {}),
    ("smog_index", {}),
    ("coleman_liau_index", {}),
    ("automated_readability_index", {}),
    ("dale_chall_readability_score", {}),
    ("difficult_words", {}),
    ("linsear_write_formula", {}),
    ("gunning_fog", {}),
    ("text_standard", {"float_output": True}),
    ("spache_readability", {}),
    ("mcalpine_eflaw", {}),
    ("reading_time", {}),
    ("lix", {}),
    ("rix", {}),
]

ap = argparse.ArgumentParser()
ap.add_argument("--peers", required=True)
ap.add_argument("--repeat", type=int, default=3)
ap.add_argument("spec")
args = ap.parse_args()
from peer_items import read_items  # noqa: E402

reference, name, items = read_items(args.peers, args.spec)

reference.ensure_cmudict(None)
import textstat  # noqa: E402

text = "\n".join(reference.add_terminal(i) for i in items)
ts = textstat.textstat
ts.set_lang("en_US")
ts.set_rounding_points(None)
ts.syllable_count("Warm up the syllable dictionary once.")
best = float("inf")
values = {}
for _ in range(max(1, args.repeat)):
    reference._clear_textstat_caches()
    t0 = time.perf_counter()
    values = {n: getattr(ts, n)(text, **kw) for n, kw in FORMULAS}
    best = min(best, time.perf_counter() - t0)
values = {k: (v if isinstance(v, (int, float)) and math.isfinite(v) else None)
          for k, v in values.items()}
print(json.dumps({"corpus": name, "items": len(items), "words": ts.lexicon_count(text),
                  "seconds": best, "values": values}))

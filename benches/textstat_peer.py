#!/usr/bin/env python3
"""Peer timing for `corplex bench`: textstat's whole-text Flesch-Kincaid
grade on one corpus spec, with the items read by the peers' own reader
(../shared/peers/reference.py), each given a final '.' when it lacks
terminal punctuation and joined by newlines (textstat's
`whole_text_terminal_punct_join` convention). Prints one JSON object.

With --once (what `corplex bench --whole-process` times as a whole
process: interpreter start, imports, reading, one grade) it computes the
grade once, with no warm-up and no other counts, and prints
{"corpus", "items", "grade"}.

Usage: PY benches/textstat_peer.py --peers ../shared/peers [--repeat N | --once] SPEC
"""
import argparse
import json
import sys
import time
from pathlib import Path

ap = argparse.ArgumentParser()
ap.add_argument("--peers", required=True)
ap.add_argument("--repeat", type=int, default=3)
ap.add_argument("--once", action="store_true")
ap.add_argument("spec")
args = ap.parse_args()
from peer_items import read_items  # noqa: E402

reference, name, items = read_items(args.peers, args.spec)

reference.ensure_cmudict(None)
import textstat  # noqa: E402

text = "\n".join(reference.add_terminal(i) for i in items)
ts = textstat.textstat
ts.set_rounding_points(None)
if args.once:
    print(json.dumps({"corpus": name, "items": len(items), "grade": ts.flesch_kincaid_grade(text)}))
    sys.exit(0)
ts.flesch_kincaid_grade("Warm up the syllable dictionary once.")
best = float("inf")
grade = None
for _ in range(max(1, args.repeat)):
    reference._clear_textstat_caches()
    t0 = time.perf_counter()
    grade = ts.flesch_kincaid_grade(text)
    best = min(best, time.perf_counter() - t0)
print(json.dumps({"corpus": name, "items": len(items), "words": ts.lexicon_count(text),
                  "sentences": ts.sentence_count(text), "syllables": ts.syllable_count(text),
                  "grade": grade, "seconds": best}))

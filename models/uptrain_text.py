#!/usr/bin/env python3
"""The in-domain text the fast models are uptrained on (issue 18, item 4).

Writes one item a line: every distinct item of the robot corpora in
../shared/corpora whose licence allows it (RT-1, Bridge, Language-Table
play, RoboVQA answers, the Open X misc instructions; LIMA is left out),
a seeded sample of the synthetic Language-Table sim instructions (they are
80k template fills), the COST samples' commands and steps, and the
commands and steps of `corplex world generate --n 1500 --seed 1` (read
from DIR/train.json). Items are deduplicated case-insensitively, in a
fixed order, so the same inputs give the same file.

usage: uptrain_text.py SHARED_CORPORA WORLD_DIR OUT [--sim N] [--world-steps N]
"""
import json
import random
import re
import sys


def lines(path):
    with open(path, encoding="utf-8") as f:
        return [l.rstrip("\n") for l in f]


def main():
    args = sys.argv[1:]
    sim_n, steps_n = 2000, 500
    if "--sim" in args:
        i = args.index("--sim")
        sim_n = int(args[i + 1])
        del args[i : i + 2]
    if "--world-steps" in args:
        i = args.index("--world-steps")
        steps_n = int(args[i + 1])
        del args[i : i + 2]
    root, world, out = args
    rng = random.Random(1)
    groups = []
    groups.append(lines(f"{root}/rt1/fractal20220817_instructions_multinet.txt"))
    groups.append(lines(f"{root}/bridge/bridge_oxe_instructions_multinet.txt"))
    tsv = lambda p: [l.split("\t", 1)[1] for l in lines(p) if "\t" in l]
    groups.append(tsv(f"{root}/language_table/play_instructions.tsv"))
    sim = []
    for b in ("block4", "block8", "nchoosek"):
        sim += tsv(f"{root}/language_table/sim_instructions_{b}.tsv")
    sim = sorted(set(sim))
    groups.append(rng.sample(sim, min(sim_n, len(sim))))
    groups.append(
        [json.loads(l)["gt_answer"] for l in lines(f"{root}/robovqa/robovqa_gt_answers_400.jsonl")]
    )
    groups.append(
        [
            json.loads(l)["instruction"]
            for l in lines(f"{root}/openx_misc/openx_other_instructions_multinet.jsonl")
        ]
    )
    md = open(f"{root}/cost/OUTPUT_SAMPLES.md", encoding="utf-8").read()
    groups.append(re.findall(r"Command= (.*)", md))
    groups.append(re.findall(r"Step \d+\. (.*?) \(ACTION", md))
    w = json.load(open(f"{world}/train.json", encoding="utf-8"))
    groups.append(w["high_instructions"])
    steps = sorted({s for plan in w["steps"] for s in plan})
    steps = [re.sub(r"^Step \d+\. (.*?) \(ACTION.*$", r"\1", s) for s in steps]
    groups.append(rng.sample(steps, min(steps_n, len(steps))))
    seen, kept = set(), []
    for g in groups:
        for item in g:
            item = " ".join(item.split())
            if item and item.lower() not in seen:
                seen.add(item.lower())
                kept.append(item)
    with open(out, "w", encoding="utf-8") as f:
        f.write("\n".join(kept) + "\n")
    print(f"{len(kept)} items", file=sys.stderr)


if __name__ == "__main__":
    main()

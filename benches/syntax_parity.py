#!/usr/bin/env python3
"""Depth and POS-family entropy of corplex against spaCy en_core_web_sm.

Runs `corplex analyze --json --metrics syntax,entropy` (tree style
`--tree-style`, default spacy) on every corpus of the peers' run_diversity.sh (the specs
their results were made from; the PTB tree folder left out) and prints the
README's parity table (corplex depth / spaCy depth, and the entropy
differences in bits). Usage, from the repository root:

    python3 benches/syntax_parity.py [--bin target/release/corplex] [--shared ../shared] [--syntax fast|accurate] [--tree-style spacy|clearnlp|ud] [--only a,b]

CORPLEX_MODELS picks the models, as for corplex itself.
"""
import argparse
import json
import os
import subprocess

def peer_specs(shared):
    """(name, spec) of the peers' `run_diversity.sh`, with $S and $N resolved."""
    with open(f"{shared}/peers/run_diversity.sh") as f:
        script = f.read()
    block = script.split("specs=(", 1)[1].split("\n)", 1)[0]
    out = []
    for line in block.splitlines():
        line = line.strip().strip('"')
        if line:
            name, spec = line.split("=", 1)
            spec = spec.replace("\\\\", "\\")
            spec = spec.replace("$S", f"{shared}/corpora").replace("$N", f"{shared}/nlp")
            out.append((name, spec))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/corplex")
    ap.add_argument("--shared", default="../shared")
    ap.add_argument("--syntax", default="fast", choices=["fast", "accurate"])
    ap.add_argument("--tree-style", default="spacy", choices=["spacy", "clearnlp", "ud"])
    ap.add_argument("--only", default="", help="comma list of corpus names (default: all)")
    a = ap.parse_args()
    sh = os.path.abspath(a.shared)
    print("| corpus | depth corplex / spaCy | Δ | ΔH NN | ΔH VB | ΔH AD |")
    print("|---|---|---|---|---|---|")
    only = set(filter(None, a.only.split(",")))
    for name, spec in peer_specs(sh):
        if only and name not in only:
            continue
        if os.path.isdir(spec):
            continue  # ptb_sample: a folder of .mrg trees, which corplex does not read
        out = subprocess.run(
            [a.bin, "analyze", "--json", "-q", "--metrics", "syntax,entropy",
             "--syntax", a.syntax, "--tree-style", a.tree_style, f"{name}={spec}"],
            check=True, capture_output=True, text=True).stdout
        ours = json.loads(out)["corpora"][0]
        with open(f"{sh}/peers/results/{name}.json") as f:
            sp = json.load(f)["spacy"]
        d, pd = ours["depth_mean"], sp["depth"]["per_sentence_nodes"]["mean"]
        dh = [ours[c] - sp["entropy"][fam]["lower_family_log2"]
              for c, fam in [("entropy_nn", "NN"), ("entropy_vb", "VB"), ("entropy_ad", "AD")]]
        print(f"| {name} | {d:.3f} / {pd:.3f} | {d - pd:+.3f} | "
              + " | ".join(f"{x:+.3f}" for x in dh) + " |", flush=True)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Depth and POS-family entropy of corplex against spaCy en_core_web_sm.

Runs `corplex analyze --json --metrics syntax,entropy` (tree style spacy,
the default) on every corpus of ../shared/peers/results/ and prints the
README's parity table (corplex depth / spaCy depth, and the entropy
differences in bits). Usage, from the repository root:

    python3 benches/syntax_parity.py [--bin target/release/corplex] [--shared ../shared] [--syntax fast|accurate] [--only a,b]

CORPLEX_MODELS picks the models, as for corplex itself.
"""
import argparse
import json
import os
import subprocess

SPECS = [
    ("rt1", "$S/rt1/fractal20220817_instructions_multinet.txt"),
    ("bridge", "$S/bridge/bridge_oxe_instructions_multinet.txt"),
    ("lt_sim", "$S/language_table/sim_instructions_block4.tsv,$S/language_table/sim_instructions_block8.tsv,$S/language_table/sim_instructions_nchoosek.tsv"),
    ("language_table_play", "$S/language_table/play_instructions.tsv"),
    ("robovqa_gt_answers", "$S/robovqa/robovqa_gt_answers_400.jsonl#gt_answer"),
    ("lima_output", "$S/lima/lima.json#output"),
    ("lima_instruction", "$S/lima/lima.json#instruction"),
    ("lima_all", "$S/lima/lima.json#*"),
    ("lima_test_prompts", "$S/lima/lima_test.jsonl#conversations.0"),
    ("openx_misc", "$S/openx_misc/openx_other_instructions_multinet.jsonl#instruction"),
    ("cost_sample_commands", "$S/cost/OUTPUT_SAMPLES.md#Command= (.*)"),
    ("cost_sample_steps", r"$S/cost/OUTPUT_SAMPLES.md#Step \d+\. (.*?) \(ACTION"),
    ("ud_ewt", "$N/ud_english_ewt/en_ewt-ud-train.conllu,$N/ud_english_ewt/en_ewt-ud-dev.conllu,$N/ud_english_ewt/en_ewt-ud-test.conllu"),
]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/corplex")
    ap.add_argument("--shared", default="../shared")
    ap.add_argument("--syntax", default="fast", choices=["fast", "accurate"])
    ap.add_argument("--only", default="", help="comma list of corpus names (default: all)")
    a = ap.parse_args()
    sh = os.path.abspath(a.shared)
    print("| corpus | depth corplex / spaCy | Δ | ΔH NN | ΔH VB | ΔH AD |")
    print("|---|---|---|---|---|---|")
    only = set(filter(None, a.only.split(",")))
    for name, spec in SPECS:
        if only and name not in only:
            continue
        spec = spec.replace("$S", f"{sh}/corpora").replace("$N", f"{sh}/nlp")
        out = subprocess.run(
            [a.bin, "analyze", "--json", "-q", "--metrics", "syntax,entropy",
             "--syntax", a.syntax, f"{name}={spec}"],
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

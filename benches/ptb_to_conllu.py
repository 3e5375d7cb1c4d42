#!/usr/bin/env python3
"""The PTB sample's gold POS tags as CoNLL-U, so that `corplex syntax eval`
scores a tagger's XPOS on another genre than EWT's (WSJ news, 1989).

Leaves of every tree of `../shared/nlp/ptb_sample_nltk/combined/*.mrg`,
empty elements (`-NONE-`) dropped and `-LRB-`-style brackets written as
the characters, become one sentence each: FORM, the gold tag as XPOS, an
approximate UPOS from a fixed PTB-to-UD map (not gold: score XPOS only),
and placeholder heads (a chain; UAS and LAS mean nothing here). The sample
is for non-commercial research use: the output is for evaluation, never
for training. Usage:

    python3 benches/ptb_to_conllu.py ../shared/nlp/ptb_sample_nltk/combined /tmp/ptb.conllu
    corplex syntax eval --conllu /tmp/ptb.conllu [--command-form] [--syntax accurate]
"""
import glob
import re
import sys

# PTB tag -> UD UPOS, the usual many-to-one map (approximate: RP, TO, IN
# and WDT depend on context in UD)
UPOS = {
    "CC": "CCONJ", "CD": "NUM", "DT": "DET", "EX": "PRON", "FW": "X", "IN": "ADP",
    "JJ": "ADJ", "JJR": "ADJ", "JJS": "ADJ", "LS": "X", "MD": "AUX", "NN": "NOUN",
    "NNS": "NOUN", "NNP": "PROPN", "NNPS": "PROPN", "PDT": "DET", "POS": "PART",
    "PRP": "PRON", "PRP$": "PRON", "RB": "ADV", "RBR": "ADV", "RBS": "ADV",
    "RP": "ADP", "SYM": "SYM", "TO": "PART", "UH": "INTJ", "VB": "VERB",
    "VBD": "VERB", "VBG": "VERB", "VBN": "VERB", "VBP": "VERB", "VBZ": "VERB",
    "WDT": "PRON", "WP": "PRON", "WP$": "PRON", "WRB": "ADV", "$": "SYM", "#": "SYM",
    ".": "PUNCT", ",": "PUNCT", ":": "PUNCT", "``": "PUNCT", "''": "PUNCT",
    "-LRB-": "PUNCT", "-RRB-": "PUNCT",
}
BRACKETS = {"-LRB-": "(", "-RRB-": ")", "-LCB-": "{", "-RCB-": "}", "-LSB-": "[", "-RSB-": "]"}


def trees(text):
    """The top-level bracketed trees of a .mrg file."""
    depth, start = 0, 0
    for i, ch in enumerate(text):
        if ch == "(":
            if depth == 0:
                start = i
            depth += 1
        elif ch == ")":
            depth -= 1
            if depth == 0:
                yield text[start : i + 1]


def main(folder, out_path):
    n = 0
    with open(out_path, "w", encoding="utf-8") as out:
        for f in sorted(glob.glob(folder + "/*.mrg")):
            for t in trees(open(f, encoding="utf-8").read()):
                leaves = [(tag, w) for tag, w in re.findall(r"\(([^\s()]+) ([^\s()]+)\)", t) if tag != "-NONE-"]
                if not leaves:
                    continue
                n += 1
                out.write(f"# sent_id = ptb-{n}\n")
                for k, (tag, w) in enumerate(leaves):
                    rel = "root" if k == 0 else "dep"
                    out.write(f"{k + 1}\t{BRACKETS.get(w, w)}\t_\t{UPOS.get(tag, 'X')}\t{tag}\t_\t{k}\t{rel}\t_\t_\n")
                out.write("\n")
    print(f"{n} sentences", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

#!/usr/bin/env python3
"""The PTB sample's gold POS tags as CoNLL-U, so that `corplex syntax eval`
scores a tagger's XPOS on another genre than EWT's (WSJ news, 1989).

The trees of `../shared/nlp/ptb_sample_nltk/combined/*.mrg`, read by the
peers' own reader (`reference.read_corpus`: `-NONE-` elements removed,
as for every peer figure of `ptb_sample`), become one sentence each:
FORM (`-LRB-`-style brackets written as the characters), the gold tag as
XPOS, an approximate UPOS from a fixed PTB-to-UD map (not gold: score
XPOS only), and placeholder heads (a chain; UAS and LAS mean nothing
here). The sample is for non-commercial research use: the output is for
evaluation, never for training. Usage, with the peers' venv (nltk):

    PY=/work/venv-peers/bin/python
    $PY benches/ptb_to_conllu.py ../shared/nlp/ptb_sample_nltk/combined /tmp/ptb.conllu
    corplex syntax eval --conllu /tmp/ptb.conllu [--command-form] [--syntax accurate]
"""
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from peer_items import reference_module  # noqa: E402

# the peers folder: $CORPLEX_SHARED/peers, else ../shared/peers beside the repository
SHARED = os.environ.get("CORPLEX_SHARED", Path(__file__).resolve().parent.parent.parent / "shared")
PEERS = Path(SHARED) / "peers"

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


def main(folder, out_path):
    _, (_, trees) = reference_module(PEERS).read_corpus(Path(folder), None, None)
    with open(out_path, "w", encoding="utf-8") as out:
        for n, t in enumerate(trees, 1):
            out.write(f"# sent_id = ptb-{n}\n")
            for k, (w, tag) in enumerate(t.pos()):
                rel = "root" if k == 0 else "dep"
                out.write(f"{k + 1}\t{BRACKETS.get(w, w)}\t_\t{UPOS.get(tag, 'X')}\t{tag}\t_\t{k}\t{rel}\t_\t_\n")
            out.write("\n")
    print(f"{len(trees)} sentences", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

"""The items of a corpus spec as the peers read them, for the bench scripts
beside this file: `../shared/peers/reference.py`'s `parse_spec` and
`read_corpus` (several paths joined by commas form one corpus), so corplex
and its peer see identical text."""
import sys
from pathlib import Path


def reference_module(peers):
    """`reference.py` of the peers folder `peers`, imported."""
    sys.path.insert(0, str(Path(peers).resolve()))
    import reference  # noqa: E402

    return reference


def read_items(peers, spec):
    """(reference module, corpus name, items) of `spec` ([NAME=]PATH[,PATH...][#FIELD])."""
    reference = reference_module(peers)
    name, path, field = reference.parse_spec(spec, None)
    paths = [path] if path.exists() or "," not in str(path) else [Path(p) for p in str(path).split(",")]
    items = []
    for p in paths:
        items.extend(reference.read_corpus(p, field, None)[0])
    return reference, name, items

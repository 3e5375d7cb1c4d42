"""corplex: linguistic complexity of text corpora, from Python.

The Rust core of the ``corplex`` CLI behind a thin pyo3 layer: every call
releases the GIL while it works and runs on a pool of ``threads`` workers
(all cores by default). Results are those of ``corplex analyze --json``,
key for key and value for value.

>>> import corplex
>>> m = corplex.analyze(["Pick up the red block.", "Put it in the bowl."])
>>> m["items"], m["words"]
(2, 9)

Texts may be any iterable of ``str``, a pyarrow ``StringArray``,
``LargeStringArray``, ``StringViewArray`` or ``ChunkedArray`` of those, or a
pandas or polars string Series; Arrow data (and Series backed by it) is read
in place, without building a Python ``str`` per item. Each text is trimmed
as corplex's readers trim items, and empty texts are no items.

Bad input raises ``ValueError`` with the CLI's one-line message (file,
line, field); a null in Arrow data is bad input.
"""

from __future__ import annotations

import json as _json
import os as _os
from typing import Any, Dict, Iterable, List, Optional, Sequence, Union

from . import _corplex
from ._corplex import Profile

__all__ = [
    "analyze",
    "analyze_file",
    "profile",
    "profile_file",
    "read_texts",
    "spec_name",
    "metrics_json",
    "write_metrics",
    "Profile",
]

__version__ = _corplex.__version__


def _opts(
    metrics: Union[None, str, Sequence[str]] = None,
    syntax: str = "fast",
    tree_style: str = "spacy",
    entropy_base: str = "2",
    entropy_norm: str = "family",
    types_at: int = 1000,
    pairs_max: int = 500,
    seed: int = 42,
    threads: Optional[int] = None,
    format: Optional[str] = None,
    role: str = "all",
    steps_text: str = "plain",
    skip_bad: bool = False,
    max_record_bytes: int = 16 << 20,
    per: str = "episode",
) -> Dict[str, Any]:
    if metrics is None:
        metrics = "all"
    elif not isinstance(metrics, str):
        metrics = ",".join(metrics)
    return {
        "metrics": metrics,
        "syntax": syntax,
        "tree_style": tree_style,
        "entropy_base": str(entropy_base),
        "entropy_norm": entropy_norm,
        "types_at": types_at,
        "pairs_max": pairs_max,
        "seed": seed,
        "threads": threads,
        "format": format,
        "role": role,
        "steps_text": steps_text,
        "skip_bad": skip_bad,
        "max_record_bytes": max_record_bytes,
        "per": per,
    }


def _arrow_kind(pa: Any, t: Any) -> Optional[str]:
    if pa.types.is_string(t):
        return "string"
    if pa.types.is_large_string(t):
        return "large_string"
    is_view = getattr(pa.types, "is_string_view", None)
    if is_view is not None and is_view(t):
        return "string_view"
    return None


def _chunks_of(pa: Any, arr: Any) -> List[Any]:
    """(kind, offset, length, buffers) for each chunk of a pyarrow array."""
    chunks = arr.chunks if isinstance(arr, pa.ChunkedArray) else [arr]
    out = []
    for c in chunks:
        if pa.types.is_dictionary(c.type):
            c = c.dictionary_decode()
        kind = _arrow_kind(pa, c.type)
        if kind is None:
            raise ValueError(f"texts: Arrow type {c.type} is not a string type")
        out.append((kind, c.offset, len(c), c.buffers()))
    return out


def _arrow(texts: Any) -> Optional[List[Any]]:
    """The Arrow chunks of ``texts`` when it is (or wraps) Arrow string data
    that can be read in place; None for anything to iterate instead."""
    top = type(texts).__module__.split(".")[0]
    if top == "pyarrow":
        import pyarrow as pa

        if isinstance(texts, (pa.Array, pa.ChunkedArray)):
            return _chunks_of(pa, texts)
        return None
    if top == "polars":
        import polars as pl

        if isinstance(texts, pl.Series):
            if texts.dtype != pl.String:
                raise ValueError(f"texts: polars Series of {texts.dtype}, not of strings")
            try:
                import pyarrow as pa
            except ImportError:  # no pyarrow: iterate (one str per item)
                return None
            # polars exports its strings as one Arrow array (built by
            # polars, in Rust): no Python str per item
            return _chunks_of(pa, texts.to_arrow())
        return None
    if top == "pandas":
        import pandas as pd

        if isinstance(texts, pd.Series):
            values = texts.array
            # pyarrow-backed strings (string[pyarrow], ArrowDtype): in place
            if hasattr(values, "__arrow_array__") and (
                isinstance(texts.dtype, pd.ArrowDtype)
                or getattr(texts.dtype, "storage", None) in ("pyarrow", "pyarrow_numpy")
            ):
                import pyarrow as pa

                return _chunks_of(pa, pa.array(values))
        return None
    return None


def _json_loads(s: str) -> Dict[str, Any]:
    return _json.loads(s)


def analyze(
    texts: Iterable[str],
    metrics: Union[None, str, Sequence[str]] = None,
    syntax: str = "fast",
    tree_style: str = "spacy",
    threads: Optional[int] = None,
    *,
    name: str = "texts",
    entropy_base: str = "2",
    entropy_norm: str = "family",
    types_at: int = 1000,
    pairs_max: int = 500,
    seed: int = 42,
) -> Dict[str, Any]:
    """The metrics of ``texts`` as one corpus named ``name``.

    Returns a dict with the keys and values of one corpus of
    ``corplex analyze --json`` (``corpus``, ``items``, ``sentences``,
    ``words``, ``syllables``, ``kincaid``, ``types``, ``depth_mean``,
    ``depth_var``, ``entropy_nn``, ... and the appended groups' keys when
    ``metrics`` asks for them). Undefined values are ``None``.

    - ``metrics``: groups, as a comma list or a sequence (``readability``,
      ``types``, ``lengths``, ``syntax``, ``entropy``, ``all`` = those five,
      the default; ``readability_all``, ``lexdiv``, ``diversity``,
      ``extended`` = those three), as ``--metrics``.
    - ``syntax``: the tagger behind depth and entropy: ``"fast"`` (the
      built-in perceptron tagger and parser, ``--tagger perceptron``),
      ``"accurate"`` (the MiniLM tagger and biaffine parser of
      ``models/accurate/``, ``--syntax accurate``; only in a package built
      with the ``transformer`` feature, else a ``ValueError`` says so) or
      ``"bert:DIR"``.
    - ``tree_style``: ``"spacy"``, ``"clearnlp"`` or ``"ud"`` (``--tree-style``).
    - ``threads``: worker threads (default: every core).
    - ``entropy_base`` (``"2"``, ``"e"``), ``entropy_norm`` (``"family"``,
      ``"all"``), ``types_at``, ``pairs_max``, ``seed``: as the CLI's
      ``--entropy-base``, ``--entropy-norm``, ``--types-at``,
      ``--pairs-max``, ``--sample-seed``.
    """
    opts = _opts(
        metrics, syntax, tree_style, entropy_base, entropy_norm, types_at, pairs_max, seed, threads
    )
    chunks = _arrow(texts)
    if chunks is not None:
        return _json_loads(_corplex.analyze_texts(chunks, True, name, opts))
    return _json_loads(_corplex.analyze_texts(texts, False, name, opts))


def profile(
    texts: Iterable[str],
    metrics: Union[None, str, Sequence[str]] = None,
    syntax: str = "fast",
    tree_style: str = "spacy",
    threads: Optional[int] = None,
    *,
    name: str = "texts",
    shard: Optional[str] = None,
) -> Profile:
    """The profile of ``texts`` as (a part of) one corpus named ``name``.

    A profile holds the counts from which the metrics of the five groups
    are recomputed (the appended groups are not in profiles). Profiles of
    disjoint parts of a corpus merge exactly: ``p.merge(q)``, ``p + q``,
    ``sum([...])``, in any order and grouping, give the profile of the
    texts together, and ``.metrics()`` what :func:`analyze` gives for them.
    Parts merge when they share ``name``, options and groups.

    ``shard="I/N"`` profiles only the items at positions ``k`` with
    ``k % N == I`` (as ``analyze --shard``); shard profiles merge only with
    the other shards of the same texts, each once.
    """
    opts = _opts(metrics, syntax, tree_style, threads=threads)
    chunks = _arrow(texts)
    if chunks is not None:
        return _corplex.profile_of_texts(chunks, True, name, opts, shard)
    return _corplex.profile_of_texts(texts, False, name, opts, shard)


def analyze_file(
    spec: Union[str, "_os.PathLike[str]"],
    metrics: Union[None, str, Sequence[str]] = None,
    syntax: str = "fast",
    tree_style: str = "spacy",
    threads: Optional[int] = None,
    *,
    shard: Optional[str] = None,
    **options: Any,
) -> Dict[str, Any]:
    """``corplex analyze SPEC --json`` for one corpus: its dict.

    ``spec`` is the CLI's ``[NAME=]PATH[,PATH...][#FIELD]``. Reader options
    as keywords: ``format``, ``role`` (``"all"``, ``"user"``,
    ``"assistant"``), ``steps_text``, ``skip_bad``, ``max_record_bytes``,
    ``per``; metric options as for :func:`analyze` (``entropy_base``,
    ``entropy_norm``, ``types_at``, ``pairs_max``, ``seed``). ``shard="I/N"``
    as ``--shard``. CSV, TSV and Parquet files need the package built with
    the ``tables`` feature; read them with pyarrow and call :func:`analyze`
    instead.
    """
    opts = _opts(metrics, syntax, tree_style, threads=threads, **options)
    return _json_loads(_corplex.analyze_file(_os.fspath(spec), opts, shard))


def profile_file(
    spec: Union[str, "_os.PathLike[str]"],
    metrics: Union[None, str, Sequence[str]] = None,
    syntax: str = "fast",
    tree_style: str = "spacy",
    threads: Optional[int] = None,
    *,
    shard: Optional[str] = None,
    **options: Any,
) -> Profile:
    """``corplex analyze SPEC [--shard I/N] --profile-out FILE``: the
    profile (options as :func:`analyze_file`). Shard profiles of a file
    merge as ``corplex merge`` merges them."""
    opts = _opts(metrics, syntax, tree_style, threads=threads, **options)
    return _corplex.profile_file(_os.fspath(spec), opts, shard)


def read_texts(spec: Union[str, "_os.PathLike[str]"], **options: Any) -> List[str]:
    """The items corplex's reader yields for ``spec`` (trimmed, non-empty,
    in file order), with the reader options of :func:`analyze_file`."""
    return _corplex.read_texts(_os.fspath(spec), _opts(**options))


def spec_name(spec: Union[str, "_os.PathLike[str]"]) -> str:
    """The corpus name of ``spec`` (its ``NAME=``, else the first file's
    stem): the ``corpus`` of its metrics."""
    return _corplex.spec_name(_os.fspath(spec))


def metrics_json(
    profiles: Sequence[Profile], entropy_base: str = "2", entropy_norm: str = "family"
) -> str:
    """The ``metrics.json`` text of the corpora of ``profiles``, byte for
    byte what ``corplex merge --json`` prints for them."""
    opts = _opts(entropy_base=entropy_base, entropy_norm=entropy_norm)
    return _corplex.metrics_json(list(profiles), opts)


def write_metrics(
    out: Union[str, "_os.PathLike[str]"],
    profiles: Sequence[Profile],
    entropy_base: str = "2",
    entropy_norm: str = "family",
) -> None:
    """Write ``metrics.csv``, ``metrics.json`` and ``metrics.md`` of the
    corpora of ``profiles`` into the folder ``out`` (made if missing), as
    ``corplex merge --out`` does."""
    opts = _opts(entropy_base=entropy_base, entropy_norm=entropy_norm)
    _corplex.write_metrics(_os.fspath(out), list(profiles), opts)

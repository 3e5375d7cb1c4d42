"""corplex from Python: the same results as the CLI, exact merges, every
input kind, the CLI's errors, and work in a forked child."""

from __future__ import annotations

import json
import multiprocessing
import os
import pickle
import random
import threading

import pyarrow as pa
import pytest

import corplex


# ------------------------------------------------------------ equality


@pytest.mark.parametrize("metrics", [None, "extended", "readability,types"])
def test_analyze_file_equals_the_cli(cli, lima_test, metrics):
    flags = [] if metrics is None else ["--metrics", metrics]
    assert corplex.analyze_file(lima_test, metrics=metrics) == cli.corpus(lima_test, *flags)


@pytest.mark.parametrize("metrics", [None, "all,extended"])
def test_analyze_texts_equals_the_cli(cli, lima_test, metrics):
    flags = [] if metrics is None else ["--metrics", metrics]
    want = cli.corpus(lima_test, *flags)
    texts = corplex.read_texts(lima_test)
    assert len(texts) == want["items"]
    got = corplex.analyze(texts, metrics=metrics, name="limatest")
    assert got == want
    # the appended groups' keys are there when asked for
    if metrics:
        assert "mtld" in got or any(k.startswith("types_at") for k in got), sorted(got)


def test_analyze_lima_equals_the_cli(cli, lima):
    want = cli.corpus(lima)
    texts = corplex.read_texts(lima)
    assert corplex.analyze(texts, name="lima") == want
    assert corplex.analyze(pa.array(texts), name="lima", threads=1) == want


def test_cli_options_map(cli, lima_test):
    flags = ["--tree-style", "clearnlp", "--entropy-base", "e", "--entropy-norm", "all", "--role", "user"]
    got = corplex.analyze_file(
        lima_test, tree_style="clearnlp", entropy_base="e", entropy_norm="all", role="user"
    )
    assert got == cli.corpus(lima_test, *flags)


def test_texts_are_trimmed_and_empty_ones_dropped():
    a = corplex.analyze(["  The cat sat.\n", "", "   ", "A dog ran."])
    b = corplex.analyze(["The cat sat.", "A dog ran."])
    assert a == b and a["items"] == 2


def test_threads_do_not_change_results(lima_test):
    texts = corplex.read_texts(lima_test)
    one = corplex.analyze(texts, metrics="all,extended", threads=1)
    assert corplex.analyze(texts, metrics="all,extended", threads=3) == one


def test_calls_from_many_python_threads(lima_test):
    texts = corplex.read_texts(lima_test)
    want = corplex.analyze(texts, threads=2)
    got = [None] * 4

    def work(i):
        got[i] = corplex.analyze(texts, threads=2)

    ts = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert got == [want] * 4


def test_the_gil_is_released_while_corplex_works(lima_test):
    # while a thread is inside corplex.analyze, this thread runs Python
    # code: it could not if the call held the GIL throughout
    # (with the GIL held, this thread would only run in the microseconds
    # between `started` and the call, or after `done`)
    texts = corplex.read_texts(lima_test) * 3
    started = threading.Event()
    done = []

    def work():
        started.set()
        corplex.analyze(texts, threads=1)
        done.append(True)

    t = threading.Thread(target=work)
    t.start()
    started.wait()
    spins = 0
    while not done:
        spins += 1
    t.join()
    assert spins > 1000, spins


# ------------------------------------------------------------ inputs


@pytest.fixture(scope="module")
def texts(lima_test):
    t = corplex.read_texts(lima_test)
    # an empty and a blank text: no items, wherever they come from
    return t[:100] + ["", "   "] + t[100:]


@pytest.fixture(scope="module")
def want(texts):
    return corplex.analyze(list(texts))


def test_pyarrow_string_kinds(texts, want):
    assert corplex.analyze(pa.array(texts, pa.string())) == want
    assert corplex.analyze(pa.array(texts, pa.large_string())) == want
    if hasattr(pa, "string_view"):
        assert corplex.analyze(pa.array(texts, pa.string_view())) == want
    chunked = pa.chunked_array([texts[:37], texts[37:200], texts[200:]], pa.string())
    assert corplex.analyze(chunked) == want
    # a slice (an array with an offset)
    arr = pa.array(["skip me"] + texts + ["and me"])
    assert corplex.analyze(arr.slice(1, len(texts))) == want
    assert corplex.analyze(pa.array(texts).dictionary_encode()) == want


def test_generators_and_tuples(texts, want):
    assert corplex.analyze(t for t in texts) == want
    assert corplex.analyze(tuple(texts)) == want


def test_pandas_series(texts, want):
    import pandas as pd

    assert corplex.analyze(pd.Series(texts)) == want
    assert corplex.analyze(pd.Series(texts, dtype="string[pyarrow]")) == want
    assert corplex.analyze(pd.Series(texts, dtype=pd.ArrowDtype(pa.large_string()))) == want


def test_polars_series(texts, want):
    import polars as pl

    s = pl.Series("text", texts)
    assert corplex.analyze(s) == want
    assert corplex.analyze(s[100:]) == corplex.analyze(texts[100:])
    df = pl.DataFrame({"text": texts})
    assert corplex.analyze(df["text"]) == want


def test_arrow_is_read_in_place(texts):
    # the Arrow path never builds Python strs: its profile equals the
    # list's, and a null is found at its position, not converted
    arr = pa.array(texts[:5] + [None] + texts[5:])
    with pytest.raises(ValueError, match=r"^texts\[5\]: null, not a string"):
        corplex.analyze(arr)


# ------------------------------------------------------------ profiles and merge


def _parts(texts, k, seed):
    rng = random.Random(seed)
    cut = sorted(rng.sample(range(1, len(texts)), k - 1))
    return [texts[a:b] for a, b in zip([0] + cut, cut + [len(texts)])]


def test_parts_merge_exactly_in_any_order_and_grouping(lima_test):
    texts = corplex.read_texts(lima_test)
    whole = corplex.profile(texts, name="lima")
    parts = [corplex.profile(p, name="lima") for p in _parts(texts, 6, 1)]
    rng = random.Random(7)
    for _ in range(4):
        order = parts[:]
        rng.shuffle(order)
        assert sum(order) == whole
        # ((a b) c) == (a (b c))
        a, b, c = order[0], order[1], sum(order[2:])
        assert (a + b) + c == a + (b + c)
        assert a.merge(b).merge(c).to_json() == whole.to_json()
    assert whole.metrics() == corplex.analyze(texts, name="lima")
    assert whole.complete and whole.shards is None


def test_shards_of_texts_merge_to_the_whole(lima_test):
    texts = corplex.read_texts(lima_test)
    whole = corplex.profile(texts)
    shards = [corplex.profile(texts, shard=f"{i}/4") for i in range(4)]
    assert shards[0].shards == (4, [0])
    assert sum(reversed(shards)) == whole
    with pytest.raises(ValueError, match="shard 2/4 is in both profiles"):
        shards[2] + shards[2]
    with pytest.raises(ValueError, match="field `shards`"):
        shards[0] + whole


def test_file_shards_merge_like_corplex_merge(cli, lima_test, tmp_path):
    shards = [corplex.profile_file(lima_test, shard=f"{i}/3") for i in range(3)]
    merged = shards[2] + shards[0] + shards[1]
    r = cli.run("analyze", lima_test, "-q", "--profile-out", str(tmp_path / "p.json"))
    assert r.returncode == 0, r.stderr
    assert merged.to_json() == (tmp_path / "p.json").read_text()
    assert corplex.profile_file(lima_test) == merged
    assert merged.metrics() == cli.corpus(lima_test)
    # metrics.json as `corplex merge` writes it, byte for byte
    files = []
    for i in range(3):
        f = tmp_path / f"s{i}.json"
        r = cli.run("analyze", lima_test, "-q", "--shard", f"{i}/3", "--profile-out", str(f))
        assert r.returncode == 0, r.stderr
        assert corplex.Profile.from_json(f.read_text()) == shards[i]
        files.append(str(f))
    r = cli.run("merge", *files, "--json", "-q", "--out", str(tmp_path / "cli"))
    assert r.returncode == 0, r.stderr
    assert corplex.metrics_json([merged]) == r.stdout
    corplex.write_metrics(tmp_path / "py", [merged])
    for name in ["metrics.json", "metrics.csv", "metrics.md"]:
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes()


def test_profile_json_and_pickle_round_trip(lima_test):
    p = corplex.profile(corplex.read_texts(lima_test)[:50], name="x", shard="1/2")
    assert corplex.Profile.from_json(p.to_json()) == p
    q = pickle.loads(pickle.dumps(p))
    assert q == p and q.to_json() == p.to_json()
    assert repr(p) == "Profile(id=\"x\", items=25, shards=[1] of 2)"
    assert p.id == "x" and p.items == 25 and not p.complete


def test_parts_of_different_corpora_do_not_merge():
    a = corplex.profile(["One text."], name="a")
    b = corplex.profile(["Another text."], name="b")
    with pytest.raises(ValueError, match=r"^cannot merge profiles: field `id`"):
        a + b
    c = corplex.profile(["Another text."], name="a", metrics="readability")
    with pytest.raises(ValueError, match=r"field `metrics`"):
        a.merge(c)
    with pytest.raises(TypeError):
        a + 1


# ------------------------------------------------------------ errors


def test_bad_records_raise_the_cli_message(cli, tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"text": "fine"}\n{"text": "broken\n{"text": "ok"}\n')
    spec = f"{bad}#text"
    want = cli.error("analyze", spec, "-q")
    assert str(bad) in want and ":2" in want
    with pytest.raises(ValueError) as e:
        corplex.analyze_file(spec)
    assert str(e.value) == want
    with pytest.raises(ValueError) as e:
        corplex.read_texts(spec)
    assert str(e.value) == want
    # --skip-bad: the bad record is skipped and reported, as by the CLI
    assert corplex.analyze_file(spec, skip_bad=True) == cli.corpus(spec, "--skip-bad")


def test_usage_errors_raise_the_cli_message(cli, tmp_path):
    f = tmp_path / "a.txt"
    f.write_text("One line.\n")
    for flags, kw in [
        (["--metrics", "nonsense"], {"metrics": "nonsense"}),
        (["--shard", "4/4"], {"shard": "4/4"}),
    ]:
        r = cli.run("analyze", str(f), "-q", *flags)
        assert r.returncode == 2
        with pytest.raises(ValueError) as e:
            corplex.analyze_file(str(f), **kw)
        assert str(e.value) in r.stderr, (str(e.value), r.stderr)
    # clap checks the CLI's choices itself; the library names the choices
    with pytest.raises(ValueError, match=r"^unknown tree style `deep` \(known: ud, spacy, clearnlp\)$"):
        corplex.analyze_file(str(f), tree_style="deep")
    missing = tmp_path / "none.txt"
    with pytest.raises(ValueError) as e:
        corplex.analyze_file(str(missing))
    assert str(e.value) == cli.error("analyze", str(missing), "-q")
    empty = tmp_path / "empty.txt"
    empty.write_text("\n\n")
    with pytest.raises(ValueError) as e:
        corplex.analyze_file(str(empty))
    assert str(e.value) == cli.error("analyze", str(empty), "-q")


def test_accurate_syntax_equals_the_cli_or_names_the_missing_feature(cli, tmp_path):
    f = tmp_path / "c.txt"
    lines = [
        "pick up the red block and put it in the bowl",
        "Move the blue cup to the left of the plate, then open the drawer.",
        "what is the robot holding",
    ]
    f.write_text("\n".join(lines) + "\n")
    spec = f"c={f}"
    try:
        got = corplex.analyze_file(spec, syntax="accurate")
    except ValueError as e:
        # the default package is built without candle
        assert "no `transformer` feature" in str(e), str(e)
        with pytest.raises(ValueError, match="no `transformer` feature"):
            corplex.analyze(lines, syntax="accurate")
        return
    want = cli.corpus(spec, "--syntax", "accurate")
    assert want["syntax"] == "accurate"
    assert got == want
    assert corplex.analyze(lines, syntax="accurate", name="c") == want


def test_bad_texts():
    with pytest.raises(ValueError, match=r"^texts\[1\]: int, not a string$"):
        corplex.analyze(["fine", 3])
    with pytest.raises(ValueError, match=r"^texts\[0\]: NoneType, not a string$"):
        corplex.analyze([None])
    with pytest.raises(ValueError, match=r"^mine: no items: every text is empty$"):
        corplex.analyze(["", "  "], name="mine")
    with pytest.raises(TypeError, match="not iterable"):
        corplex.analyze(3)
    with pytest.raises(ValueError, match="not a string type"):
        corplex.analyze(pa.array([1, 2]))
    with pytest.raises(ValueError, match="threads must be at least 1"):
        corplex.analyze(["x"], threads=0)
    with pytest.raises(ValueError, match=r"^<profile>:1: not a corplex profile"):
        corplex.Profile.from_json("{}")


# ------------------------------------------------------------ fork


def _child_analyze(texts):
    return corplex.analyze(texts, threads=2)


def test_forked_worker(lima_test):
    texts = corplex.read_texts(lima_test)
    # the parent's pool is running before the fork
    want = corplex.analyze(texts, threads=2)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: its pools have no threads until rebuilt
        try:
            os.close(r)
            got = corplex.analyze(texts, threads=2)
            os.write(w, json.dumps(got).encode())
        finally:
            os._exit(0)
    os.close(w)
    with os.fdopen(r) as f:
        got = json.loads(f.read() or "null")
    _, status = os.waitpid(pid, 0)
    assert status == 0
    assert got == want
    # multiprocessing's fork start method: workers forked from this process
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(2) as p:
        assert p.map(_child_analyze, [texts, texts[:10]]) == [want, corplex.analyze(texts[:10])]


# ------------------------------------------------------------ README


def test_readme_notebook_example(lima_test, data, tmp_path, monkeypatch):
    import re

    import pyarrow.parquet as pq

    from conftest import REPO

    readme = (REPO / "README.md").read_text()
    block = re.search(r"## Python\n.*?```python\n(.*?)```", readme, re.S).group(1)
    assert len(block.strip().splitlines()) <= 10
    texts = corplex.read_texts(lima_test)
    pq.write_table(pa.table({"text": texts}), tmp_path / "train.parquet")
    monkeypatch.chdir(tmp_path)
    code = block.replace("../shared/corpora", str(data))
    env: dict = {}
    exec(compile(code, "README.md", "exec"), env)
    assert env["m"] == corplex.analyze(texts, name="train")
    assert "mtld" in env["ext"] or len(env["ext"]) > len(env["m"])
    assert corplex.Profile.from_json((tmp_path / "train.json").read_text()) == env["p"]

"""examples/ray_analyze.py: a local Ray cluster of 2 CPUs, Ray Data actors
profiling batches, the merge written as `analyze` writes it, equal to one
CLI run byte for byte."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import REPO


def test_ray_example_equals_one_cli_run(cli, lima_test, tmp_path):
    out = tmp_path / "ray"
    r = subprocess.run(
        [
            sys.executable,
            str(REPO / "examples" / "ray_analyze.py"),
            lima_test,
            "--num-cpus",
            "2",
            "--out",
            str(out),
            "--batch-size",
            "64",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-4000:]
    report = json.loads(r.stdout.strip().splitlines()[-1])
    assert report["workers"] == 2
    assert report["batches"] >= 2
    assert len(report["peak_rss_mb_per_worker"]) >= 1
    c = cli.run("analyze", lima_test, "-q", "--out", str(tmp_path / "cli"))
    assert c.returncode == 0, c.stderr
    for name in ["metrics.json", "metrics.csv", "metrics.md"]:
        assert (out / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name

"""Shared fixtures: the corplex binary the results are compared with, the
shared corpora, and a runner for `corplex analyze --json`.

The binary is $CORPLEX_BIN, else target/release/corplex of this checkout
(built by `cargo test --release`, which .ci/run runs first); the corpora
are $CORPLEX_DATA, else ../shared/corpora beside the checkout. A missing
one fails the tests (they never skip).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _binary() -> Path:
    p = Path(os.environ.get("CORPLEX_BIN", REPO / "target" / "release" / "corplex"))
    assert p.is_file(), f"corplex binary not found at {p} (cargo build --release, or set CORPLEX_BIN)"
    return p


def _data() -> Path:
    p = Path(os.environ.get("CORPLEX_DATA", REPO.parent / "shared" / "corpora"))
    assert (p / "lima" / "lima.json").is_file(), f"shared corpora not found at {p} (set CORPLEX_DATA)"
    return p


@pytest.fixture(scope="session")
def binary() -> Path:
    return _binary()


@pytest.fixture(scope="session")
def data() -> Path:
    return _data()


class Cli:
    """Runs the corplex binary."""

    def __init__(self, binary: Path):
        self.binary = binary

    def run(self, *args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(self.binary), *args], capture_output=True, text=True)

    def corpus(self, spec: str, *flags: str) -> dict:
        """One corpus of `corplex analyze SPEC --json -q FLAGS`."""
        r = self.run("analyze", spec, "--json", "-q", *flags)
        assert r.returncode == 0, r.stderr
        [c] = json.loads(r.stdout)["corpora"]
        return c

    def error(self, *args: str) -> str:
        """The one-line message of a failing command (after `corplex: error: `)."""
        r = self.run(*args)
        assert r.returncode == 2, (r.returncode, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1, r.stderr
        prefix = "corplex: error: "
        assert lines[0].startswith(prefix), lines[0]
        return lines[0][len(prefix):]


@pytest.fixture(scope="session")
def cli(binary: Path) -> Cli:
    return Cli(binary)


@pytest.fixture(scope="session")
def lima_test(data: Path) -> str:
    """LIMA's test prompts (300 items): small enough for every group."""
    return f"limatest={data / 'lima' / 'lima_test.jsonl'}"


@pytest.fixture(scope="session")
def lima(data: Path) -> str:
    """LIMA's train split, as reports/ reads it (`lima/lima.json#*`)."""
    return f"lima={data / 'lima' / 'lima.json'}#*"
